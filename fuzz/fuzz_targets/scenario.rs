//! libFuzzer target: arbitrary bytes as a scenario RON file (see `flotilla_fuzz::scenario`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = flotilla_fuzz::scenario(data);
});
