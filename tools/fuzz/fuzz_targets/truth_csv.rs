//! Fuzz target: the truth CSV reader must never panic or hang, whatever the text.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = evcatch_camera::truth_csv::parse_truth(&String::from_utf8_lossy(data));
});
