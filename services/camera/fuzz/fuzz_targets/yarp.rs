//! Fuzz target: the yarp decoder must never panic or hang, whatever the bytes.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    evcatch_camera::formats::decode_bounded(evcatch_camera::formats::Format::YarpAe, data);
});
