//! Fuzz target: the track CSV reader must never panic or hang, whatever the text.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = evcatch_tracker::track_csv::parse_track_csv(&String::from_utf8_lossy(data));
});
