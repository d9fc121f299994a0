//! libFuzzer target: arbitrary bytes as a automaton RON file (see `flotilla_fuzz::automaton`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = flotilla_fuzz::automaton(data);
});
