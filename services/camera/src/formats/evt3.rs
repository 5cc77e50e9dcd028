//! Prophesee EVT 3.0 RAW: an ASCII `%` header, then little-endian 16-bit words that update a
//! decoder state (row, vector base, time) and emit events relative to it.
//!
//! Word types (bits 15..12): EVT_ADDR_Y 0x0, EVT_ADDR_X 0x2, VECT_BASE_X 0x3, VECT_12 0x4,
//! VECT_8 0x5, EVT_TIME_LOW 0x6, CONTINUED_4 0x7, EVT_TIME_HIGH 0x8, EXT_TRIGGER 0xA,
//! OTHERS 0xE, CONTINUED_12 0xF (docs.prophesee.ai "EVT 3.0 Format"). Behaviour details follow
//! OpenEB's `evt3_decoder.h`: the 24-bit time wraps when TIME_HIGH falls back by at least 2048
//! (half its range); a TIME_HIGH that changes the high part clears the low part; CD events before
//! the first EVT_ADDR_Y are dropped (their row is unknown); 0xB, 0xC and 0xD (OpenEB: unused,
//! unused, IMU) are skipped. Types 0x1 and 0x9 are in neither list and are reported as corrupt.

use super::evt_header::{self, BlockInput, BlockOutput, Declared};
use super::{
    EventReader, EventWriter, Format, FormatError, FormatErrorKind, ReadReport, SensorSize,
};
use ipc_schema::Event;
use std::io::{Read, Write};

const ADDR_Y: u16 = 0x0;
const ADDR_X: u16 = 0x2;
const VECT_BASE_X: u16 = 0x3;
const VECT_12: u16 = 0x4;
const VECT_8: u16 = 0x5;
const TIME_LOW: u16 = 0x6;
const CONTINUED_4: u16 = 0x7;
const TIME_HIGH: u16 = 0x8;
const EXT_TRIGGER: u16 = 0xA;
const UNUSED_1: u16 = 0xB;
const UNUSED_2: u16 = 0xC;
const IMU: u16 = 0xD;
const OTHERS: u16 = 0xE;
const CONTINUED_12: u16 = 0xF;

/// Span of the 24-bit sensor clock (≈ 16.8 s).
const WRAP: i64 = 1 << 24;
/// A TIME_HIGH this far (in 4096 µs units) below the previous one is a wrap, not jitter.
const WRAP_THRESHOLD: u16 = 2048;
/// Latest time the writer accepts (2^40 µs ≈ 12.7 days): every 2^24 µs of silence costs two
/// TIME_HIGH words, so an unbounded time would mean unbounded output for one event.
const WRITE_TIME_LIMIT: i64 = 1 << 40;

/// A streaming EVT 3.0 reader over `input`; the header is read here.
pub fn reader(input: Box<dyn Read>) -> Result<Box<dyn EventReader>, FormatError> {
    let (input, header) = evt_header::open(input, Declared::Evt3)?;
    Ok(Box::new(Evt3Reader {
        input,
        sensor: header.sensor,
        s: State::default(),
        failed: None,
    }))
}

/// A streaming EVT 3.0 writer for a sensor of `sensor` pixels (at most 2048×2048), for times
/// below 2^40 µs.
pub fn writer(
    output: Box<dyn Write>,
    sensor: SensorSize,
) -> Result<Box<dyn EventWriter>, FormatError> {
    evt_header::check_sensor(sensor)?;
    let mut out = BlockOutput::new(output);
    evt_header::write_header(&mut out.buf, "3.0", "EVT3", sensor);
    Ok(Box::new(Evt3Writer {
        out,
        sensor,
        last_t: 0,
        high: 0,
        high_sent: false,
        low: 0,
        y: None,
        base: None,
    }))
}

/// The decoder state the words update; copied into a local for the hot loop.
#[derive(Debug, Clone, Copy, Default)]
struct State {
    y: u16,
    /// Whether an EVT_ADDR_Y was seen: before that the row of an event is unknown.
    y_valid: bool,
    /// Next x a VECT word's bit 0 stands for.
    base: u16,
    base_pol: u8,
    high: u16,
    low: u16,
    /// Multiple of 2^24 µs: wraps seen so far.
    epoch: i64,
    /// Current time, µs (epoch + high·4096 + low), kept up to date for the event words.
    t: i64,
    /// Events of a VECT word that did not fit in the caller's `max`: bits left, and their base.
    pending_mask: u16,
    pending_base: u16,
    /// Event words before the first EVT_ADDR_Y (their row is unknown), for `report`.
    no_row: u64,
    /// Trigger, IMU, continuation and unused words read past, for `report`.
    other_words: u64,
}

impl State {
    /// Emits the events of `mask` at `base`…; what does not fit before `limit` stays pending.
    #[inline(always)]
    fn emit_vector(&mut self, out: &mut Vec<Event>, limit: usize, mut mask: u16, base: u16) {
        let mut room = limit.saturating_sub(out.len());
        while mask != 0 && room > 0 {
            let i = mask.trailing_zeros() as u16;
            mask &= mask - 1;
            room -= 1;
            out.push(Event {
                t_us: self.t,
                x: base.wrapping_add(i),
                y: self.y,
                polarity: self.base_pol,
                _pad: [0; 3],
            });
        }
        self.pending_mask = mask;
        self.pending_base = base;
    }
}

struct Evt3Reader {
    input: BlockInput,
    sensor: Option<SensorSize>,
    s: State,
    /// Errors are sticky: a corrupt stream is not decoded further.
    failed: Option<FormatError>,
}

impl Evt3Reader {
    /// Decodes whole words from the buffered block until `out` reaches `limit` events.
    fn decode_block(&mut self, out: &mut Vec<Event>, limit: usize) -> Result<(), FormatError> {
        let avail = self.input.available();
        let words = avail.get(..avail.len() & !1).unwrap_or(&[]);
        out.reserve((words.len() / 2).min(limit.saturating_sub(out.len())));
        let mut s = self.s;
        let mut done = 0;
        let mut bad = None;
        for c in words.chunks_exact(2) {
            if out.len() >= limit {
                break;
            }
            let w = u16::from_le_bytes([c[0], c[1]]);
            match w >> 12 {
                ADDR_Y => {
                    s.y = w & 0x7ff;
                    s.y_valid = true;
                }
                ADDR_X => {
                    if s.y_valid {
                        let polarity = ((w >> 11) & 1) as u8;
                        out.push(Event {
                            t_us: s.t,
                            x: w & 0x7ff,
                            y: s.y,
                            polarity,
                            _pad: [0; 3],
                        });
                    } else {
                        s.no_row += 1;
                    }
                }
                VECT_BASE_X => {
                    s.base = w & 0x7ff;
                    s.base_pol = ((w >> 11) & 1) as u8;
                }
                VECT_12 => {
                    let base = s.base;
                    s.base = base.wrapping_add(12);
                    if s.y_valid {
                        s.emit_vector(out, limit, w & 0xfff, base);
                    } else {
                        s.no_row += u64::from((w & 0xfff).count_ones());
                    }
                }
                VECT_8 => {
                    let base = s.base;
                    s.base = base.wrapping_add(8);
                    if s.y_valid {
                        s.emit_vector(out, limit, w & 0xff, base);
                    } else {
                        s.no_row += u64::from((w & 0xff).count_ones());
                    }
                }
                TIME_LOW => {
                    s.low = w & 0xfff;
                    s.t = s.epoch + (i64::from(s.high) << 12 | i64::from(s.low));
                }
                TIME_HIGH => {
                    let high = w & 0xfff;
                    if s.high >= high + WRAP_THRESHOLD {
                        s.epoch += WRAP;
                    }
                    if high != s.high {
                        // TIME_LOW follows; until then the old low would put events in the future.
                        s.low = 0;
                    }
                    s.high = high;
                    s.t = s.epoch + (i64::from(s.high) << 12 | i64::from(s.low));
                }
                CONTINUED_4 | EXT_TRIGGER | UNUSED_1 | UNUSED_2 | IMU | OTHERS | CONTINUED_12 => {
                    s.other_words += 1;
                }
                ty => {
                    bad = Some(ty);
                    break;
                }
            }
            done += 1;
        }
        self.s = s;
        self.input.consume(done * 2);
        match bad {
            Some(ty) => Err(FormatError::new(
                FormatErrorKind::Corrupt,
                self.input.offset(),
                &format!("reserved EVT 3.0 word type {ty:#x}"),
            )),
            None => Ok(()),
        }
    }

    fn read_inner(&mut self, out: &mut Vec<Event>, max: usize) -> Result<usize, FormatError> {
        let start = out.len();
        let limit = start.saturating_add(max);
        if self.s.pending_mask != 0 {
            let (mask, base) = (self.s.pending_mask, self.s.pending_base);
            self.s.emit_vector(out, limit, mask, base);
        }
        loop {
            let produced = out.len() - start;
            if out.len() >= limit {
                return Ok(produced);
            }
            if self.input.available().len() < 2 {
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
            self.decode_block(out, limit)?;
        }
    }
}

impl EventReader for Evt3Reader {
    fn format(&self) -> Format {
        Format::Evt3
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
        r.skip(
            "events before the first row word (EVT_ADDR_Y), their row unknown",
            self.s.no_row,
        );
        r.skip(
            "trigger, IMU, continuation and unused words",
            self.s.other_words,
        );
        r
    }
}

/// Encodes events; mirrors the reader's state so it only writes what changes.
struct Evt3Writer {
    out: BlockOutput,
    sensor: SensorSize,
    last_t: i64,
    /// Time in 4096 µs units (t >> 12, wraps included) the reader holds; it starts at 0.
    high: i64,
    high_sent: bool,
    /// The reader's TIME_LOW.
    low: u16,
    y: Option<u16>,
    /// The reader's vector base and its polarity, once a VECT_BASE_X was written.
    base: Option<(u16, u8)>,
}

impl Evt3Writer {
    #[inline]
    fn word(&mut self, ty: u16, payload: u16) {
        self.out
            .buf
            .extend_from_slice(&((ty << 12) | payload).to_le_bytes());
    }

    fn put_time_high(&mut self, high: i64) {
        let bits = (high & 0xfff) as u16;
        self.word(TIME_HIGH, bits);
        if bits != (self.high & 0xfff) as u16 {
            self.low = 0; // the reader clears TIME_LOW on a new high part
        }
        self.high = high;
        self.high_sent = true;
    }

    /// Brings the reader to time `t`. The reader sees a wrap only when TIME_HIGH falls back by
    /// ≥ 2048, so a step across a 2^24 µs boundary must be ≤ 2048 units: longer gaps are walked
    /// in 2048-unit steps (one word per 8.4 s of silence).
    fn set_time(&mut self, t: i64) {
        let target = t >> 12;
        while target >> 12 != self.high >> 12 {
            self.put_time_high((self.high + i64::from(WRAP_THRESHOLD)).min(target));
        }
        if target != self.high || !self.high_sent {
            self.put_time_high(target);
        }
        let low = (t & 0xfff) as u16;
        if low != self.low {
            self.word(TIME_LOW, low);
            self.low = low;
        }
    }

    /// Writes a run of events sharing time, row and polarity with strictly increasing x, using
    /// VECT words where at least two events fall in one 12-pixel window (as cameras do).
    fn put_run(&mut self, run: &[Event]) {
        let Some(first) = run.first() else { return };
        let p = first.polarity;
        let mut k = 0;
        while let Some(e) = run.get(k) {
            let x = e.x;
            let base = match self.base {
                Some((b, bp)) if bp == p && b <= x && x < b + 12 => b,
                _ => {
                    let near = run
                        .get(k..)
                        .unwrap_or(&[])
                        .iter()
                        .take_while(|e| e.x < x + 12)
                        .count();
                    if near < 2 {
                        self.word(ADDR_X, u16::from(p) << 11 | x);
                        k += 1;
                        continue;
                    }
                    self.word(VECT_BASE_X, u16::from(p) << 11 | x);
                    x
                }
            };
            let mut mask = 0u16;
            while let Some(e) = run.get(k).filter(|e| e.x < base + 12) {
                mask |= 1 << (e.x - base);
                k += 1;
            }
            let (ty, span) = if mask < 0x100 {
                (VECT_8, 8)
            } else {
                (VECT_12, 12)
            };
            self.word(ty, mask);
            self.base = Some((base + span, p));
        }
    }
}

impl EventWriter for Evt3Writer {
    fn write_events(&mut self, events: &[Event]) -> Result<(), FormatError> {
        evt_header::check_batch(
            events,
            self.sensor,
            self.last_t,
            WRITE_TIME_LIMIT,
            self.out.offset(),
        )?;
        let mut rest = events;
        while let Some(first) = rest.first() {
            let same = |a: &Event, b: &Event| {
                a.t_us == b.t_us && a.y == b.y && a.polarity == b.polarity && b.x > a.x
            };
            let len = 1 + rest.windows(2).take_while(|w| same(&w[0], &w[1])).count();
            let (run, tail) = rest.split_at(len.min(rest.len()));
            self.set_time(first.t_us);
            if self.y != Some(first.y) {
                self.word(ADDR_Y, first.y);
                self.y = Some(first.y);
            }
            self.put_run(run);
            self.out.flush_if_full()?;
            rest = tail;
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

    const HEADER: &[u8] =
        b"% evt 3.0\n% format EVT3;height=720;width=1280\n% geometry 1280x720\n% end\n";

    fn ev(t_us: i64, x: u16, y: u16, polarity: u8) -> Event {
        Event {
            t_us,
            x,
            y,
            polarity,
            _pad: [0; 3],
        }
    }

    fn w(ty: u16, payload: u16) -> u16 {
        (ty << 12) | payload
    }

    fn file(words: &[u16]) -> Vec<u8> {
        let mut v = HEADER.to_vec();
        for w in words {
            v.extend_from_slice(&w.to_le_bytes());
        }
        v
    }

    fn open(bytes: Vec<u8>) -> Box<dyn EventReader> {
        reader(Box::new(Cursor::new(bytes))).expect("reader")
    }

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

    fn decode(words: &[u16]) -> Vec<Event> {
        let (events, end) = read_all(open(file(words)).as_mut(), 1000);
        end.expect("clean");
        events
    }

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
        let mut wr = writer(Box::new(sink.clone()), sensor).expect("writer");
        for b in batches {
            wr.write_events(b).expect("write");
        }
        wr.finish().expect("finish");
        sink.0.lock().expect("lock").clone()
    }

    fn word_types(bytes: &[u8]) -> Vec<u16> {
        let data = bytes.get(HEADER.len()..).expect("header");
        data.chunks_exact(2)
            .map(|c| u16::from_le_bytes([c[0], c[1]]) >> 12)
            .collect()
    }

    #[test]
    fn decodes_every_word_type() {
        let events = decode(&[
            w(TIME_HIGH, 0x123),
            w(TIME_LOW, 0x456),            // t = 0x123456
            w(ADDR_Y, 1 << 11 | 700),      // y = 700, system-type bit ignored
            w(ADDR_X, 1 << 11 | 1279),     // ON at x 1279
            w(ADDR_X, 5),                  // OFF at x 5
            w(VECT_BASE_X, 1 << 11 | 100), // ON vector from x 100
            w(VECT_12, 0b1000_0000_0101),  // x 100, 102, 111
            w(VECT_8, 0b1000_0001),        // x 112, 119
            w(VECT_12, 0),                 // nothing, base 120 -> 132
            w(VECT_8, 1),                  // x 132
            w(EXT_TRIGGER, 0x101),
            w(OTHERS, 0x014),
            w(CONTINUED_4, 0xf),
            w(CONTINUED_12, 0xfff),
            w(UNUSED_1, 0),
            w(UNUSED_2, 0),
            w(IMU, 0),
            w(TIME_LOW, 0x457),
            w(ADDR_X, 1 << 11 | 6),
        ]);
        let t = 0x123456;
        assert_eq!(
            events,
            vec![
                ev(t, 1279, 700, 1),
                ev(t, 5, 700, 0),
                ev(t, 100, 700, 1),
                ev(t, 102, 700, 1),
                ev(t, 111, 700, 1),
                ev(t, 112, 700, 1),
                ev(t, 119, 700, 1),
                ev(t, 132, 700, 1),
                ev(t + 1, 6, 700, 1),
            ]
        );
    }

    #[test]
    fn events_before_the_first_row_are_dropped() {
        let events = decode(&[
            w(ADDR_X, 3),
            w(VECT_BASE_X, 0),
            w(VECT_12, 0xfff),
            w(ADDR_Y, 2),
            w(ADDR_X, 4),
        ]);
        assert_eq!(events, vec![ev(0, 4, 2, 0)]);
        // …and counted, with the words read past, for `evcatch info`.
        let mut r = open(file(&[
            w(ADDR_X, 3),
            w(VECT_BASE_X, 0),
            w(VECT_12, 0xfff),
            w(EXT_TRIGGER, 1),
            w(ADDR_Y, 2),
            w(ADDR_X, 4),
        ]));
        let (events, end) = read_all(r.as_mut(), 1000);
        end.expect("clean");
        assert_eq!(events.len(), 1);
        let report = r.report();
        assert_eq!(
            report.skipped,
            vec![
                (
                    "events before the first row word (EVT_ADDR_Y), their row unknown".to_string(),
                    13
                ),
                ("trigger, IMU, continuation and unused words".to_string(), 1)
            ]
        );
    }

    #[test]
    fn new_time_high_clears_time_low() {
        let events = decode(&[
            w(ADDR_Y, 0),
            w(TIME_HIGH, 1),
            w(TIME_LOW, 0xfff),
            w(ADDR_X, 1),
            w(TIME_HIGH, 2),
            w(ADDR_X, 2), // before its TIME_LOW: low = 0, as in OpenEB
            w(TIME_LOW, 9),
            w(TIME_HIGH, 2), // same high: low kept
            w(ADDR_X, 3),
        ]);
        let t: Vec<i64> = events.iter().map(|e| e.t_us).collect();
        assert_eq!(t, vec![0x1fff, 0x2000, 0x2009]);
    }

    #[test]
    fn time_wrap_of_the_24_bit_counter_is_unfolded() {
        let events = decode(&[
            w(ADDR_Y, 0),
            w(TIME_HIGH, 0xfff),
            w(TIME_LOW, 0xffe),
            w(ADDR_X, 1), // 2^24 - 2
            w(TIME_HIGH, 0x000),
            w(TIME_LOW, 0x003),
            w(ADDR_X, 2), // 2^24 + 3
            w(TIME_HIGH, 0x7ff),
            w(TIME_HIGH, 0x000), // back by 0x7ff < 2048: jitter, not a wrap
            w(ADDR_X, 3),
            w(TIME_HIGH, 0x800),
            w(TIME_HIGH, 0x000), // back by exactly 2048: a wrap
            w(ADDR_X, 4),
        ]);
        let t: Vec<i64> = events.iter().map(|e| e.t_us).collect();
        assert_eq!(t, vec![WRAP - 2, WRAP + 3, WRAP, 2 * WRAP]);
    }

    #[test]
    fn reserved_word_types_are_corrupt_at_their_offset() {
        for ty in [0x1, 0x9] {
            let mut r = open(file(&[w(ADDR_Y, 0), w(ADDR_X, 1), w(ty, 0), w(ADDR_X, 2)]));
            let mut out = Vec::new();
            assert_eq!(
                r.read_events(&mut out, 10),
                Ok(1),
                "the event before the bad word comes first"
            );
            let err = r.read_events(&mut out, 10).expect_err("corrupt");
            assert_eq!(
                (err.kind, err.offset),
                (FormatErrorKind::Corrupt, HEADER.len() as u64 + 4),
                "type {ty:#x}"
            );
            assert!(r.read_events(&mut out, 10).is_err(), "sticky");
        }
    }

    #[test]
    fn truncated_word_is_reported_with_its_offset() {
        let mut bytes = file(&[w(ADDR_Y, 0), w(ADDR_X, 1)]);
        bytes.push(0x20);
        let (events, end) = read_all(open(bytes).as_mut(), 10);
        assert_eq!(events.len(), 1);
        let err = end.expect_err("truncated");
        assert_eq!(
            (err.kind, err.offset),
            (FormatErrorKind::Truncated, HEADER.len() as u64 + 4)
        );
    }

    #[test]
    fn max_smaller_than_a_vector_carries_the_rest_over() {
        let words = [
            w(ADDR_Y, 9),
            w(VECT_BASE_X, 1 << 11 | 10),
            w(VECT_12, 0xfff),
            w(VECT_12, 0b1010_1010_1010),
            w(VECT_8, 0xff),
            w(ADDR_X, 500),
        ];
        let expected: Vec<Event> = (10..22)
            .chain((0..12).filter(|i| i % 2 == 1).map(|i| 22 + i))
            .chain(34..42)
            .map(|x| ev(0, x, 9, 1))
            .chain([ev(0, 500, 9, 0)])
            .collect();
        assert_eq!(decode(&words), expected);
        for max in [1, 2, 5, 7, 11, 13] {
            let mut r = open(file(&words));
            let mut out = Vec::new();
            loop {
                let n = r.read_events(&mut out, max).expect("read");
                assert!(n <= max);
                if n == 0 {
                    break;
                }
            }
            assert_eq!(out, expected, "max {max}");
            assert_eq!(r.bytes_read(), (HEADER.len() + 2 * words.len()) as u64);
        }
    }

    #[test]
    fn byte_by_byte_input_decodes_the_same() {
        struct Trickle(Cursor<Vec<u8>>);
        impl Read for Trickle {
            fn read(&mut self, b: &mut [u8]) -> std::io::Result<usize> {
                let n = b.len().min(1);
                self.0.read(&mut b[..n])
            }
        }
        let words = [
            w(ADDR_Y, 3),
            w(TIME_HIGH, 7),
            w(VECT_BASE_X, 40),
            w(VECT_12, 0x0f0),
            w(TIME_LOW, 1),
            w(ADDR_X, 2),
        ];
        let expected = decode(&words);
        let mut r = reader(Box::new(Trickle(Cursor::new(file(&words))))).expect("reader");
        assert_eq!(
            r.sensor(),
            Some(SensorSize {
                width: 1280,
                height: 720
            })
        );
        let (events, end) = read_all(r.as_mut(), 3);
        end.expect("clean");
        assert_eq!(events, expected);
    }

    #[test]
    fn header_declaring_another_encoding_is_refused_and_no_size_is_none() {
        let err = reader(Box::new(Cursor::new(b"% evt 2.0\n".to_vec())))
            .err()
            .expect("refused");
        assert_eq!(err.kind, FormatErrorKind::BadHeader);
        let r = reader(Box::new(Cursor::new(b"% evt 3.0\n% end\n".to_vec()))).expect("reader");
        assert_eq!(r.sensor(), None);
    }

    #[test]
    fn writer_uses_vectors_for_row_bursts() {
        let sensor = SensorSize {
            width: 1280,
            height: 720,
        };
        let burst: Vec<Event> = (200..232).map(|x| ev(5000, x, 17, 1)).collect();
        let bytes = encode(sensor, &[&burst]);
        assert_eq!(
            word_types(&bytes),
            vec![
                TIME_HIGH,
                TIME_LOW,
                ADDR_Y,
                VECT_BASE_X,
                VECT_12,
                VECT_12,
                VECT_8
            ],
            "32 pixels in 7 words"
        );
        assert_eq!(read_all(open(bytes).as_mut(), 1000).0, burst);
    }

    fn random_events(rng: &mut rand_pcg::Pcg64, n: usize, sensor: SensorSize) -> Vec<Event> {
        let (mut t, mut y) = (rng.random_range(0..100_000i64), 0u16);
        let mut v = Vec::with_capacity(n);
        while v.len() < n {
            match rng.random_range(0..10) {
                0 => t += rng.random_range(0..30_000_000), // up to ~2 wraps of silence
                1..=4 => t += rng.random_range(0..50),
                _ => {}
            }
            y = if rng.random_range(0..4) == 0 {
                rng.random_range(0..sensor.height)
            } else {
                y
            };
            let p = rng.random_range(0..=1);
            if rng.random_range(0..3) == 0 {
                // A row burst, with gaps, as cameras produce.
                let mut x = rng.random_range(0..sensor.width);
                for _ in 0..rng.random_range(1..40) {
                    v.push(ev(t, x, y, p));
                    x += rng.random_range(1..5);
                    if x >= sensor.width {
                        break;
                    }
                }
            } else {
                v.push(ev(t, rng.random_range(0..sensor.width), y, p));
            }
        }
        v
    }

    #[test]
    fn write_read_round_trip_past_the_time_wrap() {
        let sensor = SensorSize {
            width: 1280,
            height: 720,
        };
        let mut rng = rand_pcg::Pcg64::seed_from_u64(5);
        let mut events = random_events(&mut rng, 5000, sensor);
        let last = events.last().map_or(0, |e| e.t_us);
        assert!(last > 10 * WRAP, "covers many wraps: {last}");
        // A gap of hours, and events repeated at the same place and time.
        events.push(ev(last + 3 * 3_600_000_000, 3, 3, 0));
        events.push(ev(last + 3 * 3_600_000_000, 3, 3, 0));
        let bytes = encode(
            sensor,
            &[&events[..1000], &events[1000..1001], &events[1001..]],
        );
        assert_eq!(super::super::detect(&bytes), Some(Format::Evt3));
        assert!(word_types(&bytes).contains(&VECT_12));
        assert_eq!(open(bytes.clone()).sensor(), Some(sensor));
        for max in [1, 37, 100_000] {
            let (decoded, end) = read_all(open(bytes.clone()).as_mut(), max);
            end.expect("clean");
            assert_eq!(decoded, events, "max {max}");
        }
    }

    #[test]
    fn a_first_event_after_the_first_wrap_gets_its_epoch() {
        let sensor = SensorSize {
            width: 10,
            height: 10,
        };
        let events = [ev(5 * WRAP + 7, 1, 1, 1), ev(40 * WRAP, 2, 2, 0)];
        let bytes = encode(sensor, &[&events]);
        assert_eq!(read_all(open(bytes).as_mut(), 10).0, events);
    }

    #[test]
    fn writer_refuses_bad_events_and_stays_usable() {
        let sensor = SensorSize {
            width: 10,
            height: 5,
        };
        let sink = Shared::default();
        let mut wr = writer(Box::new(sink.clone()), sensor).expect("writer");
        wr.write_events(&[ev(100, 1, 1, 1)]).expect("ok");
        for bad in [
            ev(100, 10, 0, 1),
            ev(100, 0, 5, 1),
            ev(100, 0, 0, 2),
            ev(99, 0, 0, 1),
            ev(WRITE_TIME_LIMIT, 0, 0, 0),
        ] {
            let err = wr
                .write_events(&[ev(100, 2, 2, 0), bad])
                .expect_err("refused");
            assert_eq!(err.kind, FormatErrorKind::Corrupt, "{bad:?}");
        }
        wr.write_events(&[ev(101, 9, 4, 0)]).expect("still usable");
        wr.finish().expect("finish");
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
                    width: 10,
                    height: 2049
                }
            )
            .is_err()
        );
    }

    #[test]
    fn random_bytes_never_panic_or_hang() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(13);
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
                    // At most 12 events per 2-byte word, at least one event per call.
                    assert!(calls <= 6 * bytes.len() + 2, "too many calls");
                    if n == 0 {
                        break;
                    }
                }
                assert!(r.bytes_read() <= bytes.len() as u64);
            }
        }
    }

    /// ~20 M events: time mostly increasing, small moves, a third in row bursts like an edge.
    #[test]
    #[ignore = "throughput check: run with --release --ignored --nocapture"]
    fn throughput_evt3() {
        let sensor = SensorSize {
            width: 1280,
            height: 720,
        };
        let n = 20_000_000;
        let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
        let sink = Shared::default();
        let mut wr = writer(Box::new(sink.clone()), sensor).expect("writer");
        let (mut t, mut x, mut y) = (0i64, 640i32, 360i32);
        let mut batch = Vec::with_capacity(1 << 16);
        let (mut count_in, mut sum) = (0usize, 0i64);
        while count_in < n {
            t += i64::from(rng.random_range(0..3u8) == 0);
            x = (x + rng.random_range(-3..=3)).clamp(0, 1200);
            y = (y + rng.random_range(-2..=2)).clamp(0, 719);
            let p = rng.random_range(0..=1);
            let burst = if rng.random_range(0..3) == 0 {
                rng.random_range(2..24)
            } else {
                1
            };
            for i in 0..burst {
                let e = ev(t, (x + 2 * i) as u16, y as u16, p);
                sum = sum.wrapping_add(e.t_us ^ i64::from(e.x) << 20 ^ i64::from(e.y) << 40);
                batch.push(e);
                count_in += 1;
            }
            if batch.len() >= 60_000 {
                wr.write_events(&batch).expect("write");
                batch.clear();
            }
        }
        wr.write_events(&batch).expect("write");
        wr.finish().expect("finish");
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
            assert_eq!((count, check), (count_in, sum));
        }
        println!(
            "EVT3 decode: {:.1} Mev/s, best of 3 ({count_in} events, {mb:.0} MB, {:.2} bytes/event, {best:.3} s)",
            count_in as f64 / best / 1e6,
            mb * 1e6 / count_in as f64
        );
    }
}
