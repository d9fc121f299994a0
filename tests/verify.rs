//! Model checking the docking automata.

use flotilla::verify::{CheckOptions, run_check};
use std::path::PathBuf;

/// Ad-hoc exploration driven by environment variables (VERIFY_PATH, VERIFY_K, VERIFY_CAP,
/// VERIFY_LOSSY, VERIFY_SYM, VERIFY_REC); `cargo test --test verify explore_env -- --ignored`.
#[test]
#[ignore]
fn explore_env() {
    let env = |k: &str, d: &str| std::env::var(k).unwrap_or_else(|_| d.to_string());
    let o = CheckOptions {
        paths: vec![PathBuf::from(env("VERIFY_PATH", "automata/docking"))],
        movers: env("VERIFY_K", "1").parse().unwrap(),
        capacity: env("VERIFY_CAP", "1").parse().unwrap(),
        lossy: env("VERIFY_LOSSY", "0") == "1",
        duplicating: env("VERIFY_DUP", "0") == "1",
        symmetry: env("VERIFY_SYM", "0") == "1",
        recoverability: env("VERIFY_REC", "1") == "1",
        max_states: 30_000_000,
    };
    let r = run_check(&o, &mut |_| {}).unwrap();
    println!("{r}");
}
