//! One conformance suite run over every format evcatch reads (AEDAT4, EVT 2.0, EVT 3.0, ECD,
//! YARP): write → read round trip, truncation at every offset, random bytes and flipped bytes,
//! and the time-jump seeds of the fuzz corpora. Each format's own tests cover its details; this
//! suite holds all five to the same contract (`formats/mod.rs`): never a panic or a hang, errors
//! name an offset, and what is delivered before an error is a correct prefix of the file.

#![allow(clippy::unwrap_used)]

use super::{EventReader, Format, FormatError, SensorSize, decode_bounded, reader_for, writer_for};
use ipc_schema::Event;
use rand::{Rng, SeedableRng};
use std::io::{Cursor, Write};
use std::sync::{Arc, Mutex};

const ALL: [Format; 5] = [
    Format::Aedat4,
    Format::Evt2,
    Format::Evt3,
    Format::Ecd,
    Format::YarpAe,
];

const SENSOR: SensorSize = SensorSize {
    width: 304,
    height: 240,
};

#[derive(Clone, Default)]
struct Sink(Arc<Mutex<Vec<u8>>>);
impl Write for Sink {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

fn encode(format: Format, events: &[Event]) -> Vec<u8> {
    let sink = Sink::default();
    let mut w = writer_for(format, Box::new(sink.clone()), SENSOR).unwrap();
    // Several batches, so writers' state carried between calls is exercised.
    for part in events.chunks(97) {
        w.write_events(part).unwrap();
    }
    w.finish().unwrap();
    sink.0.lock().unwrap().clone()
}

/// Reads to the end or the first error, with a bound on the calls (more calls than bytes
/// would be a hang). Checks each call appends what it says and at most `max`.
fn decode(format: Format, bytes: &[u8], max: usize) -> (Vec<Event>, Option<FormatError>) {
    let mut r: Box<dyn EventReader> =
        match reader_for(format, Box::new(Cursor::new(bytes.to_vec()))) {
            Ok(r) => r,
            Err(e) => return (Vec::new(), Some(e)),
        };
    let mut out = Vec::new();
    for _ in 0..bytes.len() + 4 {
        let before = out.len();
        match r.read_events(&mut out, max) {
            Ok(0) => return (out, None),
            Ok(n) => {
                assert_eq!(out.len() - before, n, "{format:?}: count matches");
                assert!(n <= max, "{format:?}: at most max");
            }
            Err(e) => {
                assert_eq!(out.len(), before, "{format:?}: an error appends nothing");
                // Errors are sticky: the next call fails the same way.
                assert_eq!(r.read_events(&mut out, max).unwrap_err(), e);
                assert!(e.offset <= bytes.len() as u64, "{format:?}: {e}");
                return (out, Some(e));
            }
        }
    }
    panic!(
        "{format:?}: the reader did not terminate on {} bytes",
        bytes.len()
    );
}

/// Events every format can hold exactly: even µs (YARP's 80 ns ticks: 25 per 2 µs), gaps
/// below YARP's 42.9 s unwrapping limit, times from 0, inside 304×240.
fn events(n: usize, seed: u64) -> Vec<Event> {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let mut t = 0i64;
    (0..n)
        .map(|i| {
            // Mostly dense, with a few long gaps (EVT2 TIME_HIGH steps, EVT3 wraps).
            t += match i % 50 {
                49 => 2 * rng.random_range(0..9_000_000),
                _ => 2 * rng.random_range(0..40),
            };
            Event {
                t_us: t,
                x: rng.random_range(0..SENSOR.width),
                y: rng.random_range(0..SENSOR.height),
                polarity: rng.random_range(0..2),
                _pad: [0; 3],
            }
        })
        .collect()
}

#[test]
fn every_format_round_trips_exactly() {
    let evs = events(3000, 1);
    for f in ALL {
        let bytes = encode(f, &evs);
        for max in [1, 7, 4096] {
            let (got, err) = decode(f, &bytes, max);
            assert!(err.is_none(), "{f:?}: {err:?}");
            assert_eq!(got.len(), evs.len(), "{f:?}, max {max}");
            assert!(got == evs, "{f:?}, max {max}: events differ");
        }
    }
}

#[test]
fn truncation_at_every_offset_gives_an_error_or_a_correct_prefix() {
    let evs = events(120, 2);
    for f in ALL {
        let bytes = encode(f, &evs);
        for cut in 0..bytes.len() {
            let (got, err) = decode(f, &bytes[..cut], 16);
            assert!(
                got.len() <= evs.len() && got[..] == evs[..got.len()],
                "{f:?} cut at {cut}/{}: not a prefix ({err:?})",
                bytes.len()
            );
        }
    }
}

#[test]
fn random_and_flipped_bytes_never_panic_or_hang() {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
    let evs = events(200, 4);
    for f in ALL {
        let good = encode(f, &evs);
        for round in 0..200 {
            // Pure noise, a valid file's start followed by noise, and a valid file with a few
            // bytes flipped.
            let len = rng.random_range(0..2048);
            let noise: Vec<u8> = (0..len).map(|_| rng.random()).collect();
            decode_bounded(f, &noise);
            let keep = rng.random_range(0..good.len());
            let mut mixed = good[..keep].to_vec();
            mixed.extend_from_slice(&noise);
            decode(f, &mixed, 64);
            let mut flipped = good.clone();
            for _ in 0..=(round % 4) {
                let at = rng.random_range(0..flipped.len());
                flipped[at] ^= 1 << rng.random_range(0..8);
            }
            decode(f, &flipped, 64);
        }
    }
}

/// The fuzz corpora's time-jump seeds: one event far in the future (or a flipped byte in an
/// AEDAT4 timestamp). Every decoder delivers all three events, the last one far ahead.
#[test]
fn time_jump_seeds_decode_with_the_far_event() {
    let corpus = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/seeds");
    for (f, dir, file) in [
        (Format::Ecd, "ecd", "time-jump.txt"),
        (Format::Aedat4, "aedat4", "time-jump.aedat4"),
        (Format::Aedat4, "aedat4", "time-flip.aedat4"),
        (Format::Evt2, "evt2", "time-jump.raw"),
        (Format::Evt3, "evt3", "time-jump.evt3"),
        (Format::YarpAe, "yarp", "time-jump.log"),
    ] {
        let path = corpus.join(dir).join(file);
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let (got, err) = decode(f, &bytes, 4096);
        assert!(err.is_none(), "{}: {err:?}", path.display());
        assert_eq!(got.len(), 3, "{}", path.display());
        assert!(
            got[2].t_us - got[1].t_us > 10_000_000,
            "{}: the last event is far ahead: {got:?}",
            path.display()
        );
    }
}
