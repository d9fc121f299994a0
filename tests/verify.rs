//! Model checking the docking automata: pinned state counts, every property on the shipped
//! protocol, and the deliberately broken variants under tests/automata/ caught with the expected
//! counterexample (insta snapshots of the readable form), replayed by the protocol engine.

use flotilla::protocol::engine::{Engine, TraceEvent};
use flotilla::verify::{CheckOptions, CheckReport, prepare, run_check};
use std::path::PathBuf;

const STATIONARY: &str = "automata/docking/stationary.ron";
const MOVING: &str = "automata/docking/moving.ron";
const PROPS: &str = "automata/docking/properties.ron";

fn opts(paths: &[&str], k: usize, lossy: bool, symmetry: bool) -> CheckOptions {
    CheckOptions {
        paths: paths.iter().map(PathBuf::from).collect(),
        movers: k,
        capacity: 1,
        lossy,
        duplicating: false,
        symmetry,
        max_states: 5_000_000,
        recoverability: true,
        instances: None,
        replicate: Vec::new(),
    }
}

fn check(o: &CheckOptions) -> CheckReport {
    run_check(o, &mut |_| {}).unwrap()
}

fn shipped(k: usize, lossy: bool, symmetry: bool) -> CheckReport {
    check(&opts(&["automata/docking"], k, lossy, symmetry))
}

fn assert_all_hold(r: &CheckReport) {
    for p in &r.properties {
        assert!(p.holds, "{} fails:\n{r}", p.name);
    }
}

/// Pinned reachable-state counts (stateright-style): any change to the automata or to the
/// checker's semantics shows here. (states, transitions, max depth).
#[test]
fn pinned_counts_k1_k2() {
    let cases = [
        (1, false, (210, 626, 18)),
        (1, true, (218, 1134, 15)),
        (2, false, (17874, 90252, 32)),
        (2, true, (18802, 169156, 27)),
    ];
    for (k, lossy, want) in cases {
        let r = shipped(k, lossy, false);
        assert_all_hold(&r);
        assert_eq!(
            (r.states, r.transitions, r.max_depth),
            want,
            "K={k} lossy={lossy}"
        );
    }
}

/// K = 3 with symmetry reduction; the unreduced count (sum of orbit sizes) is pinned too.
#[test]
fn pinned_counts_k3_symmetric() {
    for (lossy, want) in [(false, (228210, 1331058)), (true, (241898, 1411794))] {
        let r = shipped(3, lossy, true);
        assert_all_hold(&r);
        assert_eq!(
            (r.reduced_states.unwrap(), r.full_states.unwrap()),
            want,
            "lossy={lossy}"
        );
        assert_eq!(r.states, want.0);
    }
}

/// Symmetry reduction is exact: the orbit sizes of the reduced states add up to the count of
/// the unreduced exploration, and the verdicts agree.
#[test]
fn symmetry_reduction_is_exact() {
    for lossy in [false, true] {
        let full = shipped(2, lossy, false);
        let red = shipped(2, lossy, true);
        assert_eq!(red.full_states, Some(full.states));
        assert!(red.states < full.states);
        let v = |r: &CheckReport| {
            r.properties
                .iter()
                .map(|p| (p.name.clone(), p.holds))
                .collect::<Vec<_>>()
        };
        assert_eq!(v(&full), v(&red));
    }
}

fn write_system(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("flotilla-verify-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join(name);
    std::fs::write(&f, text).unwrap();
    f
}

/// An explicit instance mix: spelled out, the default system of K = 2 gives the pinned K = 2
/// counts; a second, idle platform multiplies them by its own reachable states; symmetry over
/// the movers of one platform stays exact; and the shipped example (two platforms, three
/// movers) binds.
#[test]
fn explicit_instance_mix() {
    let base = |sym: bool, f: &PathBuf| CheckOptions {
        instances: Some(f.clone()),
        ..opts(&["automata/docking"], 1, false, sym)
    };
    let k2 = write_system(
        "k2.ron",
        r#"(instances: [
            (module: "moving1", automaton: "docking_moving", peers: {"station": "stationary"}),
            (module: "moving2", automaton: "docking_moving", peers: {"station": "stationary"}),
            (module: "stationary", automaton: "docking_stationary"),
        ])"#,
    );
    let r = check(&base(false, &k2));
    assert_all_hold(&r);
    assert_eq!((r.states, r.transitions), (17874, 90252));
    let two = write_system(
        "two.ron",
        r#"(instances: [
            (module: "east", automaton: "docking_stationary"),
            (module: "west", automaton: "docking_stationary"),
            (module: "m1", automaton: "docking_moving", peers: {"station": "east"}),
            (module: "m2", automaton: "docking_moving", peers: {"station": "east"}),
        ])"#,
    );
    let full = check(&base(false, &two));
    assert_all_hold(&full);
    assert_eq!(full.states % 17874, 0, "{} states", full.states);
    assert!(full.states > 17874);
    let red = check(&base(true, &two));
    assert_all_hold(&red);
    assert_eq!(red.full_states, Some(full.states));
    assert!(red.states < full.states);
    let shipped = prepare(&base(
        true,
        &PathBuf::from("examples/systems/two_stations.ron"),
    ))
    .unwrap()
    .model;
    assert_eq!(shipped.n_inst, 5);
    assert_eq!(shipped.groups, vec![vec![2u8, 3]]);
}

#[test]
fn a_bad_instance_mix_names_the_file_and_the_problem() {
    let cases = [
        (
            "unknown.ron",
            r#"(instances: [(module: "a", automaton: "docking_mover")])"#,
            "unknown automaton `docking_mover`",
        ),
        (
            "twice.ron",
            r#"(instances: [(module: "a", automaton: "docking_stationary"),
                            (module: "a", automaton: "docking_stationary")])"#,
            "module `a` is listed twice",
        ),
        (
            "syntax.ron",
            "(instances: [(module: \"a\", automaton: \"docking_stationary\", colour: 1)])",
            "syntax.ron:1:",
        ),
    ];
    for (name, text, want) in cases {
        let f = write_system(name, text);
        let mut o = opts(&["automata/docking"], 1, false, false);
        o.instances = Some(f.clone());
        let Err(e) = run_check(&o, &mut |_| {}) else {
            panic!("{name}: accepted");
        };
        let e = e.to_string();
        assert!(e.contains(want), "{name}: {e}");
        assert!(e.contains(name), "{name}: {e}");
    }
}

#[test]
fn shipped_protocol_passes_with_duplication_and_capacity_2() {
    let mut o = opts(&["automata/docking"], 2, true, true);
    o.duplicating = true;
    assert_all_hold(&check(&o));
    let mut o = opts(&["automata/docking"], 2, true, true);
    o.capacity = 2;
    assert_all_hold(&check(&o));
}

/// The first failing property of a broken variant, its readable counterexample, and a check
/// that the protocol engine replays the counterexample to the same transitions.
fn caught(paths: &[&str], k: usize, lossy: bool, property: &str) -> String {
    caught_with(paths, k, lossy, false, property)
}

fn caught_with(paths: &[&str], k: usize, lossy: bool, symmetry: bool, property: &str) -> String {
    let o = opts(paths, k, lossy, symmetry);
    let r = check(&o);
    let p = r
        .properties
        .iter()
        .find(|p| p.name == property)
        .unwrap_or_else(|| panic!("no property {property}"));
    assert!(!p.holds, "{property} should fail:\n{r}");
    let c = p.counterexample.as_ref().unwrap();
    // Replay in the engine: the same sequence of (module, from, to).
    let sys = prepare(&o).unwrap().model.sys;
    let trace = Engine::replay(sys, &c.replay).unwrap();
    let replayed: Vec<(String, String, String)> = trace
        .iter()
        .filter_map(|e| match &e.event {
            TraceEvent::Transition { from, to, .. } => {
                Some((e.module.clone(), from.clone(), to.clone()))
            }
            _ => None,
        })
        .collect();
    let expected: Vec<(String, String, String)> = c
        .steps
        .iter()
        .filter(|s| s.fired)
        .map(|s| (s.module.clone(), s.from.clone(), s.to.clone()))
        .collect();
    assert_eq!(replayed, expected);
    format!("{}: {}\n{c}", p.name, p.message)
}

/// Under symmetry reduction the stored states are canonical representatives: the
/// counterexample is rebuilt through concrete successors whose canonical forms follow the BFS
/// parents, is just as short, and replays in the engine.
#[test]
fn counterexamples_are_rebuilt_under_symmetry() {
    let paths = &["tests/automata/no_block_stationary.ron", MOVING, PROPS];
    let plain = caught(paths, 2, false, "exclusive_docking");
    let sym = caught_with(paths, 2, false, true, "exclusive_docking");
    let steps = |t: &str| {
        t.lines()
            .filter(|l| l.trim_start().starts_with(|c: char| c.is_ascii_digit()))
            .count()
    };
    assert_eq!(steps(&sym), 7, "{sym}");
    assert_eq!(steps(&plain), steps(&sym));
    let sym3 = caught_with(paths, 3, true, true, "exclusive_docking");
    assert_eq!(steps(&sym3), 7, "{sym3}");
}

#[test]
fn broken_no_block_is_caught() {
    let text = caught(
        &["tests/automata/no_block_stationary.ron", MOVING, PROPS],
        2,
        false,
        "exclusive_docking",
    );
    insta::assert_snapshot!("no_block", text);
}

#[test]
fn broken_late_grant_is_caught() {
    let text = caught(
        &[STATIONARY, "tests/automata/late_grant_moving.ron", PROPS],
        1,
        false,
        "join_implies_blocked",
    );
    insta::assert_snapshot!("late_grant", text);
}

#[test]
fn broken_abort_never_acknowledged_is_caught() {
    let text = caught(
        &["tests/automata/no_abort_ack_stationary.ron", MOVING, PROPS],
        1,
        false,
        "recoverability",
    );
    insta::assert_snapshot!("no_abort_ack", text);
}

#[test]
fn state_bound_is_a_clear_error() {
    let mut o = opts(&["automata/docking"], 2, false, false);
    o.max_states = 100;
    let e = run_check(&o, &mut |_| {}).unwrap_err();
    assert!(
        e.to_string().contains("more than 100 reachable states"),
        "{e}"
    );
}

#[test]
fn json_report_has_the_documented_keys() {
    let r = shipped(2, false, false);
    let v = serde_json::to_value(&r).unwrap();
    for k in [
        "states",
        "transitions",
        "max_depth",
        "wall_s",
        "states_per_s",
        "bytes_per_state",
        "properties",
    ] {
        assert!(v.get(k).is_some(), "{k}");
    }
    assert_eq!(v["properties"][0]["name"], "deadlock_freedom");
    assert!(v["properties"][0]["holds"].as_bool().unwrap());
    assert!(r.bytes_per_state <= 64.0, "{}", r.bytes_per_state);
}

/// Ad-hoc exploration driven by environment variables (VERIFY_PATH, VERIFY_K, VERIFY_CAP,
/// VERIFY_LOSSY, VERIFY_DUP, VERIFY_SYM, VERIFY_REC, VERIFY_INSTANCES):
/// `cargo test --release --test verify explore_env -- --ignored --nocapture`.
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
        instances: std::env::var("VERIFY_INSTANCES").ok().map(PathBuf::from),
        replicate: Vec::new(),
    };
    let r = run_check(&o, &mut |_| {}).unwrap();
    println!("{r}");
}

#[test]
fn dot_output() {
    let (c, _) = flotilla::protocol::validate::load(
        std::path::Path::new(MOVING),
        &flotilla::protocol::validate::default_manoeuvres(),
    )
    .unwrap();
    let d = flotilla::verify::automaton_dot(&c);
    assert!(d.starts_with("digraph \"docking_moving\""));
    assert!(
        d.contains("\"Wait\" -> \"Approach\" [label=\"#1 Receive(Grant)\"]"),
        "{d}"
    );
    let small =
        flotilla::verify::reachable_dot(&opts(&["automata/docking"], 1, false, false)).unwrap();
    assert_eq!(small.matches(" [label=").count(), 210);
    let e =
        flotilla::verify::reachable_dot(&opts(&["automata/docking"], 2, false, false)).unwrap_err();
    assert!(
        matches!(e, flotilla::verify::VerifyError::GraphTooLarge { .. }),
        "{e}"
    );
}
