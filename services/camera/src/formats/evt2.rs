//! Prophesee EVT 2.0 RAW: an ASCII `%` header, then little-endian 32-bit words.
//!
//! Word layout (type in bits 31..28): CD_OFF 0x0 / CD_ON 0x1 carry timestamp bits 5..0 (27..22),
//! x (21..11) and y (10..0); EVT_TIME_HIGH 0x8 carries timestamp bits 33..6 (27..0);
//! EXT_TRIGGER 0xA, OTHERS 0xE and CONTINUED 0xF are skipped; other types are reserved and
//! reported as corrupt. Source: docs.prophesee.ai "EVT 2.0 Format" and OpenEB `evt2_decoder.h`.

use super::evt_header::{self, BlockInput, BlockOutput, Declared};
use super::{
    EventReader, EventWriter, Format, FormatError, FormatErrorKind, ReadReport, SensorSize,
};
use ipc_schema::Event;
use std::io::{Read, Write};

const CD_OFF: u32 = 0x0;
const CD_ON: u32 = 0x1;
const TIME_HIGH: u32 = 0x8;
const EXT_TRIGGER: u32 = 0xA;
const OTHERS: u32 = 0xE;
const CONTINUED: u32 = 0xF;

/// The 34-bit timestamp range: the sensor counter wraps after 2^34 µs (4 h 46 min).
const TIME_RANGE: i64 = 1 << 34;
/// OpenEB counts a loop when TIME_HIGH falls back by more than the range minus this margin (µs),
/// so ordinary out-of-order words are never mistaken for a wrap.
const LOOP_THRESHOLD_US: i64 = 10_000;

/// A streaming EVT 2.0 reader over `input`; the header is read here.
pub fn reader(input: Box<dyn Read>) -> Result<Box<dyn EventReader>, FormatError> {
    let (input, header) = evt_header::open(input, Declared::Evt2)?;
    Ok(Box::new(Evt2Reader {
        input,
        sensor: header.sensor,
        time_high: 0,
        loops: 0,
        other_words: 0,
        failed: None,
    }))
}

/// A streaming EVT 2.0 writer for a sensor of `sensor` pixels (at most 2048×2048).
pub fn writer(
    output: Box<dyn Write>,
    sensor: SensorSize,
) -> Result<Box<dyn EventWriter>, FormatError> {
    evt_header::check_sensor(sensor)?;
    let mut out = BlockOutput::new(output);
    evt_header::write_header(&mut out.buf, "2.0", "EVT2", sensor);
    Ok(Box::new(Evt2Writer {
        out,
        sensor,
        last_t: 0,
        time_high: None,
    }))
}

struct Evt2Reader {
    input: BlockInput,
    sensor: Option<SensorSize>,
    /// Timestamp bits 33..6 of the last TIME_HIGH, already shifted; 0 before the first one.
    time_high: i64,
    /// Sum of the 2^34 µs loops seen, so output time stays monotonic past 4 h 46 min.
    loops: i64,
    /// Trigger, OTHERS and CONTINUED words read past, for `report`.
    other_words: u64,
    /// Errors are sticky: a corrupt stream is not decoded further.
    failed: Option<FormatError>,
}

impl Evt2Reader {
    /// Decodes whole words from the buffered block, at most one event per word so the room
    /// check is needed once per block instead of once per word.
    fn decode_block(&mut self, out: &mut Vec<Event>, room: usize) -> Result<(), FormatError> {
        let avail = self.input.available();
        let n_words = (avail.len() / 4).min(room);
        let words = avail.get(..n_words * 4).unwrap_or(&[]);
        out.reserve(n_words);
        let mut time = self.time_high + self.loops;
        let mut done = 0;
        let mut error = None;
        for chunk in words.chunks_exact(4) {
            let w = u32::from_le_bytes([chunk[0], chunk[1], chunk[2], chunk[3]]);
            match w >> 28 {
                ty @ (CD_OFF | CD_ON) => out.push(Event {
                    t_us: time | ((w >> 22) & 0x3f) as i64,
                    x: ((w >> 11) & 0x7ff) as u16,
                    y: (w & 0x7ff) as u16,
                    polarity: ty as u8,
                    _pad: [0; 3],
                }),
                TIME_HIGH => {
                    let high = ((w & 0x0fff_ffff) as i64) << 6;
                    if high < self.time_high
                        && self.time_high - high >= TIME_RANGE - 64 - LOOP_THRESHOLD_US
                    {
                        self.loops += TIME_RANGE;
                    }
                    self.time_high = high;
                    time = high + self.loops;
                }
                EXT_TRIGGER | OTHERS | CONTINUED => self.other_words += 1,
                ty => {
                    error = Some(ty);
                    break;
                }
            }
            done += 1;
        }
        self.input.consume(done * 4);
        match error {
            Some(ty) => Err(FormatError::new(
                FormatErrorKind::Corrupt,
                self.input.offset(),
                &format!("reserved EVT 2.0 word type {ty:#x}"),
            )),
            None => Ok(()),
        }
    }

    fn read_inner(&mut self, out: &mut Vec<Event>, max: usize) -> Result<usize, FormatError> {
        let start = out.len();
        loop {
            let produced = out.len() - start;
            if produced >= max {
                return Ok(produced);
            }
            if self.input.available().len() < 4 {
                // Hand over what we have rather than block a live stream waiting for more.
                if produced > 0 {
                    return Ok(produced);
                }
                if self.input.fill()? == 0 {
                    self.input.check_clean_end()?;
                    return Ok(0);
                }
                continue;
            }
            self.decode_block(out, max - produced)?;
        }
    }
}

impl EventReader for Evt2Reader {
    fn format(&self) -> Format {
        Format::Evt2
    }

    fn sensor(&self) -> Option<SensorSize> {
        self.sensor
    }

    fn read_events(&mut self, out: &mut Vec<Event>, max: usize) -> Result<usize, FormatError> {
        if let Some(e) = &self.failed {
            return Err(e.clone());
        }
        let start = out.len();
        let result = self.read_inner(out, max);
        evt_header::deliver_then_fail(&mut self.failed, out.len() - start, result)
    }

    fn bytes_read(&self) -> u64 {
        self.input.offset()
    }

    fn report(&self) -> ReadReport {
        let mut r = ReadReport::default();
        r.skip("trigger, OTHERS and CONTINUED words", self.other_words);
        r
    }
}

struct Evt2Writer {
    out: BlockOutput,
    sensor: SensorSize,
    last_t: i64,
    /// Timestamp bits 33..6 of the last TIME_HIGH written.
    time_high: Option<u32>,
}

impl EventWriter for Evt2Writer {
    fn write_events(&mut self, events: &[Event]) -> Result<(), FormatError> {
        evt_header::check_batch(
            events,
            self.sensor,
            self.last_t,
            TIME_RANGE,
            self.out.offset(),
        )?;
        for e in events {
            let high = (e.t_us >> 6) as u32;
            if self.time_high != Some(high) {
                self.out
                    .buf
                    .extend_from_slice(&((TIME_HIGH << 28) | high).to_le_bytes());
                self.time_high = Some(high);
            }
            let w = (u32::from(e.polarity) << 28)
                | (((e.t_us & 0x3f) as u32) << 22)
                | (u32::from(e.x) << 11)
                | u32::from(e.y);
            self.out.buf.extend_from_slice(&w.to_le_bytes());
            self.out.flush_if_full()?;
        }
        if let Some(e) = events.last() {
            self.last_t = e.t_us;
        }
        Ok(())
    }

    fn finish(mut self: Box<Self>) -> Result<(), FormatError> {
        self.out.finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use std::io::Cursor;
    use std::sync::{Arc, Mutex};

    const HEADER: &[u8] = b"% evt 2.0\n% format EVT2;height=480;width=640\n% end\n";

    fn ev(t_us: i64, x: u16, y: u16, polarity: u8) -> Event {
        Event {
            t_us,
            x,
            y,
            polarity,
            _pad: [0; 3],
        }
    }

    fn cd(p: u32, t_low: u32, x: u32, y: u32) -> u32 {
        (p << 28) | (t_low << 22) | (x << 11) | y
    }

    fn file(words: &[u32]) -> Vec<u8> {
        let mut v = HEADER.to_vec();
        for w in words {
            v.extend_from_slice(&w.to_le_bytes());
        }
        v
    }

    fn open(bytes: Vec<u8>) -> Box<dyn EventReader> {
        reader(Box::new(Cursor::new(bytes))).expect("reader")
    }

    /// Reads everything with batches of `max`; returns the events and the final result.
    fn read_all(r: &mut dyn EventReader, max: usize) -> (Vec<Event>, Result<(), FormatError>) {
        let mut out = Vec::new();
        for _ in 0..1_000_000 {
            match r.read_events(&mut out, max) {
                Ok(0) => return (out, Ok(())),
                Ok(n) => assert!(n <= max),
                Err(e) => return (out, Err(e)),
            }
        }
        panic!("reader did not finish");
    }

    /// A `Write` the test can look into after the writer is consumed by `finish`.
    #[derive(Clone, Default)]
    struct Shared(Arc<Mutex<Vec<u8>>>);
    impl Write for Shared {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0
                .lock()
                .map_err(|_| std::io::Error::other("poisoned"))?
                .extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    fn encode(sensor: SensorSize, batches: &[&[Event]]) -> Vec<u8> {
        let sink = Shared::default();
        let mut w = writer(Box::new(sink.clone()), sensor).expect("writer");
        for b in batches {
            w.write_events(b).expect("write");
        }
        w.finish().expect("finish");
        sink.0.lock().expect("lock").clone()
    }

    #[test]
    fn decodes_every_word_type() {
        let words = [
            (TIME_HIGH << 28) | 5,           // time high = 5 << 6 = 320
            cd(CD_ON, 3, 100, 200),          // ON at 323
            cd(CD_OFF, 63, 2047, 2047),      // OFF at 383, largest address
            (EXT_TRIGGER << 28) | (1 << 8),  // skipped
            (OTHERS << 28) | 0x123,          // skipped
            (CONTINUED << 28) | 0xfff_ffff,  // skipped
            (TIME_HIGH << 28) | 0x0fff_ffff, // largest time high
            cd(CD_ON, 1, 0, 0),
        ];
        let mut r = open(file(&words));
        assert_eq!(
            r.sensor(),
            Some(SensorSize {
                width: 640,
                height: 480
            })
        );
        assert_eq!(r.format(), Format::Evt2);
        let (events, end) = read_all(r.as_mut(), 100);
        end.expect("clean");
        let top = ((1i64 << 28) - 1) << 6;
        assert_eq!(
            events,
            vec![
                ev(323, 100, 200, 1),
                ev(383, 2047, 2047, 0),
                ev(top + 1, 0, 0, 1)
            ]
        );
        assert_eq!(r.bytes_read(), (HEADER.len() + 4 * words.len()) as u64);
    }

    #[test]
    fn events_before_the_first_time_high_use_high_zero() {
        let mut r = open(file(&[
            cd(CD_ON, 7, 1, 2),
            (TIME_HIGH << 28) | 1,
            cd(CD_OFF, 0, 3, 4),
        ]));
        let (events, end) = read_all(r.as_mut(), 10);
        end.expect("clean");
        assert_eq!(events, vec![ev(7, 1, 2, 1), ev(64, 3, 4, 0)]);
    }

    #[test]
    fn time_loop_after_2_pow_34_stays_monotonic() {
        let words = [
            (TIME_HIGH << 28) | 0x0fff_ffff,
            cd(CD_ON, 60, 1, 1),
            TIME_HIGH << 28,
            cd(CD_ON, 2, 1, 1),
        ];
        let (events, _) = read_all(open(file(&words)).as_mut(), 10);
        assert_eq!(events[1].t_us, TIME_RANGE + 2);
        assert!(events[1].t_us > events[0].t_us);
        // A small step back is not a loop.
        let words = [
            (TIME_HIGH << 28) | 100,
            cd(CD_ON, 0, 1, 1),
            (TIME_HIGH << 28) | 99,
            cd(CD_ON, 0, 1, 1),
        ];
        let (events, _) = read_all(open(file(&words)).as_mut(), 10);
        assert_eq!(events[1].t_us, 99 << 6);
    }

    #[test]
    fn reserved_word_types_are_corrupt_at_their_offset() {
        for ty in [2u32, 3, 4, 5, 6, 7, 9, 0xB, 0xC, 0xD] {
            let mut r = open(file(&[cd(CD_ON, 0, 1, 1), ty << 28, cd(CD_ON, 0, 1, 1)]));
            let mut out = Vec::new();
            assert_eq!(
                r.read_events(&mut out, 10),
                Ok(1),
                "the event before the bad word comes first"
            );
            let err = r.read_events(&mut out, 10).expect_err("corrupt");
            assert_eq!(err.kind, FormatErrorKind::Corrupt, "type {ty:#x}");
            assert_eq!(err.offset, HEADER.len() as u64 + 4);
            assert_eq!(
                r.read_events(&mut out, 10).expect_err("sticky").offset,
                err.offset
            );
        }
    }

    #[test]
    fn truncated_word_is_reported_with_its_offset() {
        let mut bytes = file(&[cd(CD_ON, 0, 1, 1)]);
        bytes.extend_from_slice(&[1, 2, 3]);
        let (events, end) = read_all(open(bytes).as_mut(), 10);
        assert_eq!(events.len(), 1);
        let err = end.expect_err("truncated");
        assert_eq!(
            (err.kind, err.offset),
            (FormatErrorKind::Truncated, HEADER.len() as u64 + 4)
        );
    }

    #[test]
    fn small_max_and_byte_by_byte_input_lose_nothing() {
        struct Trickle(Cursor<Vec<u8>>);
        impl Read for Trickle {
            fn read(&mut self, b: &mut [u8]) -> std::io::Result<usize> {
                let n = b.len().min(1);
                self.0.read(&mut b[..n])
            }
        }
        let words: Vec<u32> = (0..50).map(|i| cd(i & 1, i, i, 2 * i)).collect();
        let bytes = file(&words);
        let (expected, _) = read_all(open(bytes.clone()).as_mut(), 1000);
        assert_eq!(expected.len(), 50);
        let (one, _) = read_all(open(bytes.clone()).as_mut(), 1);
        assert_eq!(one, expected);
        let mut r = reader(Box::new(Trickle(Cursor::new(bytes)))).expect("reader");
        let (trickled, end) = read_all(r.as_mut(), 7);
        end.expect("clean");
        assert_eq!(trickled, expected);
    }

    #[test]
    fn header_declaring_another_encoding_is_refused() {
        let err = reader(Box::new(Cursor::new(b"% evt 3.0\n".to_vec())))
            .err()
            .expect("refused");
        assert_eq!(err.kind, FormatErrorKind::BadHeader);
    }

    #[test]
    fn missing_header_size_gives_no_sensor() {
        let mut bytes = b"% evt 2.0\n".to_vec();
        bytes.extend_from_slice(&cd(CD_ON, 0, 1, 1).to_le_bytes());
        let mut r = open(bytes);
        assert_eq!(r.sensor(), None);
        assert_eq!(read_all(r.as_mut(), 10).0.len(), 1);
    }

    fn random_events(
        rng: &mut rand_pcg::Pcg64,
        n: usize,
        sensor: SensorSize,
        t_step: i64,
    ) -> Vec<Event> {
        let mut t = rng.random_range(0..1000);
        (0..n)
            .map(|_| {
                t += rng.random_range(0..=t_step);
                ev(
                    t,
                    rng.random_range(0..sensor.width),
                    rng.random_range(0..sensor.height),
                    rng.random_range(0..=1),
                )
            })
            .collect()
    }

    #[test]
    fn write_read_round_trip() {
        let sensor = SensorSize {
            width: 1280,
            height: 720,
        };
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        let mut events = random_events(&mut rng, 3000, sensor, 200);
        // Jump close to the end of the 34-bit range.
        let jump = TIME_RANGE - 10_000 - events[2999].t_us;
        events.extend(
            random_events(&mut rng, 1000, sensor, 5)
                .into_iter()
                .map(|e| Event {
                    t_us: e.t_us + jump,
                    ..e
                }),
        );
        let (a, b) = events.split_at(1234);
        let bytes = encode(sensor, &[a, b, &[]]);
        assert_eq!(super::super::detect(&bytes), Some(Format::Evt2));
        let mut r = open(bytes);
        assert_eq!(r.sensor(), Some(sensor));
        let (decoded, end) = read_all(r.as_mut(), 333);
        end.expect("clean");
        assert_eq!(decoded, events);
    }

    #[test]
    fn writer_refuses_bad_events_and_stays_usable() {
        let sensor = SensorSize {
            width: 10,
            height: 5,
        };
        let sink = Shared::default();
        let mut w = writer(Box::new(sink.clone()), sensor).expect("writer");
        w.write_events(&[ev(100, 1, 1, 1)]).expect("ok");
        for bad in [
            ev(100, 10, 0, 1),
            ev(100, 0, 5, 1),
            ev(100, 0, 0, 2),
            ev(99, 0, 0, 1),
            ev(TIME_RANGE, 0, 0, 1),
        ] {
            let err = w
                .write_events(&[ev(100, 2, 2, 0), bad])
                .expect_err("refused");
            assert_eq!(err.kind, FormatErrorKind::Corrupt, "{bad:?}");
        }
        w.write_events(&[ev(101, 9, 4, 0)]).expect("still usable");
        w.finish().expect("finish");
        let bytes = sink.0.lock().expect("lock").clone();
        let (decoded, _) = read_all(open(bytes).as_mut(), 10);
        assert_eq!(
            decoded,
            vec![ev(100, 1, 1, 1), ev(101, 9, 4, 0)],
            "refused batches wrote nothing"
        );
        assert!(
            writer(
                Box::new(Shared::default()),
                SensorSize {
                    width: 4096,
                    height: 10
                }
            )
            .is_err()
        );
    }

    #[test]
    fn random_bytes_never_panic_or_hang() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(11);
        for _ in 0..200 {
            let len = rng.random_range(0..=4096);
            let noise: Vec<u8> = (0..len).map(|_| rng.random::<u8>()).collect();
            let max = rng.random_range(1..64);
            for bytes in [[HEADER, &noise].concat(), noise.clone()] {
                let Ok(mut r) = reader(Box::new(Cursor::new(bytes.clone()))) else {
                    continue;
                };
                let mut out = Vec::new();
                let mut calls = 0;
                while let Ok(n) = r.read_events(&mut out, max) {
                    calls += 1;
                    // At most one event per 4-byte word, at least one event per call.
                    assert!(calls <= bytes.len() + 2, "too many calls");
                    if n == 0 {
                        break;
                    }
                }
                assert!(r.bytes_read() <= bytes.len() as u64);
            }
        }
    }

    /// ~20 M events with a mostly increasing time and small moves, like a real scene.
    #[test]
    #[ignore = "throughput check: run with --release --ignored --nocapture"]
    fn throughput_evt2() {
        let sensor = SensorSize {
            width: 1280,
            height: 720,
        };
        let n = 20_000_000;
        let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
        let sink = Shared::default();
        let mut w = writer(Box::new(sink.clone()), sensor).expect("writer");
        let (mut t, mut x, mut y) = (0i64, 640i32, 360i32);
        let mut batch = Vec::with_capacity(1 << 16);
        let mut sum = 0i64;
        for i in 0..n {
            t += i64::from(rng.random_range(0..3u8) == 0);
            x = (x + rng.random_range(-3..=3)).clamp(0, 1279);
            y = (y + rng.random_range(-2..=2)).clamp(0, 719);
            let e = ev(t, x as u16, y as u16, rng.random_range(0..=1));
            sum = sum.wrapping_add(e.t_us ^ i64::from(e.x) << 20 ^ i64::from(e.y) << 40);
            batch.push(e);
            if batch.len() == batch.capacity() || i == n - 1 {
                w.write_events(&batch).expect("write");
                batch.clear();
            }
        }
        w.finish().expect("finish");
        let bytes = std::mem::take(&mut *sink.0.lock().expect("lock"));
        let mb = bytes.len() as f64 / 1e6;
        let mut best = f64::MAX;
        for _ in 0..3 {
            let mut r = open(bytes.clone());
            let mut out = Vec::with_capacity(1 << 16);
            let (mut count, mut check) = (0usize, 0i64);
            let start = std::time::Instant::now();
            loop {
                out.clear();
                match r.read_events(&mut out, 1 << 16).expect("decode") {
                    0 => break,
                    k => count += k,
                }
                for e in &out {
                    check =
                        check.wrapping_add(e.t_us ^ i64::from(e.x) << 20 ^ i64::from(e.y) << 40);
                }
            }
            best = best.min(start.elapsed().as_secs_f64());
            assert_eq!((count, check), (n, sum));
        }
        println!(
            "EVT2 decode: {:.1} Mev/s, best of 3 ({mb:.0} MB in {best:.3} s)",
            n as f64 / best / 1e6
        );
    }
}
