//! Every target's code over the shipped files (the seed corpora), on stable, without
//! libFuzzer: `cargo test --manifest-path fuzz/Cargo.toml --no-default-features`.

use flotilla_fuzz::Reached;

/// Run `f` over the shipped `*.ron` of `dir` (not property files); the least any got to.
fn each(dir: &str, f: fn(&[u8]) -> Reached) -> Reached {
    let mut least = Reached::Ran;
    let mut n = 0;
    for e in std::fs::read_dir(flotilla_fuzz::repo().join(dir))
        .unwrap()
        .flatten()
    {
        let p = e.path();
        if p.extension().is_some_and(|x| x == "ron") && !p.ends_with("properties.ron") {
            let r = f(&std::fs::read(&p).unwrap());
            assert!(r > Reached::Refused, "{} refused", p.display());
            least = least.min(r);
            n += 1;
        }
    }
    assert!(n > 0, "{dir}: no files");
    least
}

#[test]
fn shipped_inputs_get_through_every_target() {
    // chain_1000/chain_10000 are validated, not built: Loaded
    assert!(each("examples/scenarios", flotilla_fuzz::scenario) >= Reached::Loaded);
    assert_eq!(
        each("examples/vessels", flotilla_fuzz::vessel),
        Reached::Loaded
    );
    // a shipped automaton runs Fig. 9 in closed loop
    assert_eq!(
        each("automata/docking", flotilla_fuzz::automaton),
        Reached::Ran
    );
    assert_eq!(
        each("automata/manoeuvres", flotilla_fuzz::manoeuvre),
        Reached::Loaded
    );
    // and the Fig. 9 scenario itself runs
    let fig9 =
        std::fs::read(flotilla_fuzz::repo().join("examples/scenarios/fig9_docking.ron")).unwrap();
    assert_eq!(flotilla_fuzz::scenario(&fig9), Reached::Ran);
}

#[test]
fn garbage_is_refused_not_a_panic() {
    for f in [
        flotilla_fuzz::scenario,
        flotilla_fuzz::vessel,
        flotilla_fuzz::automaton,
        flotilla_fuzz::manoeuvre,
    ] {
        for input in [
            &b""[..],
            b"(\xff",
            b"(name: \"x\", duration_s: NaN)",
            b"(((((((((((",
        ] {
            assert_eq!(f(input), Reached::Refused);
        }
    }
}
