//! libFuzzer target: arbitrary bytes as a manoeuvre RON file (see `flotilla_fuzz::manoeuvre`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = flotilla_fuzz::manoeuvre(data);
});
