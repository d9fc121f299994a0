//! libFuzzer target: arbitrary bytes as a vessel RON file (see `flotilla_fuzz::vessel`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = flotilla_fuzz::vessel(data);
});
