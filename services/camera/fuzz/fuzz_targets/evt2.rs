//! Fuzz target: the evt2 decoder must never panic or hang, whatever the bytes.
#![no_main]

use evcatch_camera::formats::{Format, reader_for};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let input: Box<dyn std::io::Read> = Box::new(std::io::Cursor::new(data.to_vec()));
    if let Ok(mut r) = reader_for(Format::Evt2, input) {
        let mut out = Vec::new();
        // Every call either makes progress, ends, or fails: bound the loop by the input size.
        for _ in 0..(data.len() + 2) {
            out.clear();
            match r.read_events(&mut out, 4096) {
                Ok(0) | Err(_) => break,
                Ok(_) => {}
            }
        }
    }
});
