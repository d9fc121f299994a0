//! Model checking the docking automata: pinned state counts, every property on the shipped
//! protocol, and the deliberately broken variants under tests/automata/ caught with the expected
//! counterexample (insta snapshots of the readable form), replayed by the protocol engine.

use flotilla::protocol::engine::{Engine, TraceEvent};
use flotilla::verify::{CheckOptions, CheckReport, Outcome, Stop, Verdict, prepare, run_check};
use std::path::PathBuf;

const STATIONARY: &str = "automata/docking/stationary.ron";
const MOVING: &str = "automata/docking/moving.ron";
const PROPS: &str = "automata/docking/properties.ron";
/// The deliberately broken variants (tests/automata/): the platform does not block, the mover
/// acts on a late Grant, the platform never acknowledges an Abort.
const NO_BLOCK: [&str; 3] = ["tests/automata/no_block_stationary.ron", MOVING, PROPS];
const LATE_GRANT: [&str; 3] = [STATIONARY, "tests/automata/late_grant_moving.ron", PROPS];
const NO_ACK: [&str; 3] = ["tests/automata/no_abort_ack_stationary.ron", MOVING, PROPS];

fn opts(paths: &[&str], k: usize, lossy: bool, symmetry: bool) -> CheckOptions {
    CheckOptions {
        paths: paths.iter().map(PathBuf::from).collect(),
        movers: k,
        capacity: 1,
        lossy,
        duplicating: false,
        duplicate_filter: false,
        symmetry,
        max_states: 5_000_000,
        max_seconds: None,
        threads: 1,
        recoverability: true,
        instances: None,
        replicate: Vec::new(),
        bitstate: None,
        manoeuvre_dir: None,
        initial_manoeuvre: None,
        por: false,
        value_symmetry: false,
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
        (1, false, (366, 1044, 30)),
        (1, true, (378, 1887, 22)),
        (2, false, (46611, 229140, 46)),
        (2, true, (48699, 425988, 38)),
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
    for (lossy, want) in [(false, (869936, 5114556)), (true, (915872, 5387040))] {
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
    assert_eq!((r.states, r.transitions), (46611, 229140));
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
    assert_eq!(full.states % 46611, 0, "{} states", full.states);
    assert!(full.states > 46611);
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

/// The shipped protocol on lossy, duplicating links, with recoverability, in the configurations
/// of docs/model-checking.md that fit CI time: (movers, capacity, symmetry) -> (states stored,
/// unreduced states). (At capacity 1 a duplicate never fits, so K = 3 at capacity 1 is the
/// lossy count pinned in `pinned_counts_k3_symmetric`; the duplicating capacity-2 runs for
/// K >= 2 take minutes: see the docs.)
#[test]
fn shipped_protocol_verdicts_on_lossy_duplicating_links() {
    let cases = [(1, 2, false, (1722, 1722)), (2, 1, true, (24465, 48699))];
    for (k, cap, sym, want) in cases {
        let o = CheckOptions {
            capacity: cap,
            duplicating: true,
            ..opts(&["automata/docking"], k, true, sym)
        };
        let r = check(&o);
        assert_eq!(r.outcome, Outcome::Verified, "K={k} cap={cap}:\n{r}");
        assert_all_hold(&r);
        assert_eq!(
            (r.states, r.full_states.unwrap_or(r.states)),
            want,
            "K={k} cap={cap}"
        );
    }
}

/// The first failing property of a broken variant, its readable counterexample, and a check
/// that the protocol engine replays the counterexample to the same transitions.
fn caught(paths: &[&str], k: usize, lossy: bool, property: &str) -> String {
    caught_with(paths, k, lossy, false, property)
}

fn caught_with(paths: &[&str], k: usize, lossy: bool, symmetry: bool, property: &str) -> String {
    caught_opts(&opts(paths, k, lossy, symmetry), property).0
}

/// [`caught_with`] for any options; also returns the report.
fn caught_opts(o: &CheckOptions, property: &str) -> (String, CheckReport) {
    let r = check(o);
    let p = r
        .properties
        .iter()
        .find(|p| p.name == property)
        .unwrap_or_else(|| panic!("no property {property}"));
    assert!(!p.holds, "{property} should fail:\n{r}");
    let c = p.counterexample.as_ref().unwrap();
    // Replay in the engine: the same sequence of (module, from, to).
    let sys = prepare(o).unwrap().model.sys;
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
    (format!("{}: {}\n{c}", p.name, p.message), r.clone())
}

/// Counterexample steps in a readable counterexample.
fn steps(text: &str) -> usize {
    text.lines()
        .filter(|l| l.trim_start().starts_with(|c: char| c.is_ascii_digit()))
        .count()
}

/// Lossy links at capacity `cap` (duplicating if `dup`), with or without symmetry and the
/// recoverability edge graph.
fn lossy_opts(
    paths: &[&str],
    k: usize,
    cap: usize,
    dup: bool,
    symmetry: bool,
    recoverability: bool,
) -> CheckOptions {
    CheckOptions {
        capacity: cap,
        duplicating: dup,
        recoverability,
        ..opts(paths, k, true, symmetry)
    }
}

const ONE_BIT: [&str; 3] = [
    "tests/automata/one_bit/moving.ron",
    "tests/automata/one_bit/stationary.ron",
    PROPS,
];

/// Two movers, capacity 2, duplicating links, symmetry, no edge graph, a bound of 3 M states
/// (the violations lie at depth 29: about 2.6 M states).
fn duplicating_k2_cap2(paths: &[&str]) -> CheckOptions {
    CheckOptions {
        capacity: 2,
        duplicating: true,
        recoverability: false,
        max_states: 3_000_000,
        ..opts(paths, 2, false, true)
    }
}

/// Issue 14 regression: the automata as shipped before, with one-bit sessions, are unsafe on
/// duplicating links. The checker finds the violation before the state bound (which it hits:
/// the whole space is about 282 M states), reports it with its shortest counterexample, and
/// the run is "violated", not "inconclusive".
#[test]
fn one_bit_sessions_fail_under_duplication() {
    let (text, r) = caught_opts(&duplicating_k2_cap2(&ONE_BIT), "join_implies_blocked");
    assert_eq!(steps(&text), 29, "{text}");
    assert_eq!(r.stopped, Some(Stop::StateBound { limit: 3_000_000 }));
    assert_eq!(r.outcome, Outcome::Violated);
    assert_eq!(r.outcome.exit_code(), 1);
    insta::assert_snapshot!("one_bit_duplication", text);
    // The same search over the shipped (three-session) automata finds nothing.
    let shipped = check(&duplicating_k2_cap2(&["automata/docking"]));
    assert_eq!(shipped.outcome, Outcome::Inconclusive, "{shipped}");
    assert!(
        shipped
            .properties
            .iter()
            .all(|p| p.verdict != Verdict::Violated),
        "{shipped}"
    );
}

/// Under symmetry reduction the stored states are canonical representatives: the
/// counterexample is rebuilt through concrete successors whose canonical forms follow the BFS
/// parents, is just as short, and replays in the engine.
#[test]
fn counterexamples_are_rebuilt_under_symmetry() {
    let paths = &NO_BLOCK;
    let plain = caught(paths, 2, false, "exclusive_docking");
    let sym = caught_with(paths, 2, false, true, "exclusive_docking");
    assert_eq!(steps(&sym), 7, "{sym}");
    assert_eq!(steps(&plain), steps(&sym));
    let sym3 = caught_with(paths, 3, true, true, "exclusive_docking");
    assert_eq!(steps(&sym3), 7, "{sym3}");
}

#[test]
fn broken_no_block_is_caught() {
    let text = caught(&NO_BLOCK, 2, false, "exclusive_docking");
    insta::assert_snapshot!("no_block", text);
}

#[test]
fn broken_late_grant_is_caught() {
    let text = caught(&LATE_GRANT, 1, false, "join_implies_blocked");
    insta::assert_snapshot!("late_grant", text);
}

#[test]
fn broken_abort_never_acknowledged_is_caught() {
    let text = caught(&NO_ACK, 1, false, "recoverability");
    insta::assert_snapshot!("no_abort_ack", text);
}

/// A state bound that stops the search makes the check inconclusive, not an error: what was
/// not decided says how far the search got, and nothing is claimed to hold.
#[test]
fn state_bound_makes_the_check_inconclusive() {
    let mut o = opts(&["automata/docking"], 2, false, false);
    o.max_states = 100;
    let r = run_check(&o, &mut |_| {}).unwrap();
    assert_eq!(r.outcome, Outcome::Inconclusive);
    assert_eq!(r.outcome.exit_code(), 3);
    assert_eq!(r.states, 100);
    assert_eq!(r.stopped, Some(Stop::StateBound { limit: 100 }));
    assert!(r.complete_depth > 0 && r.complete_depth < 32, "{r}");
    let inv = r
        .properties
        .iter()
        .find(|p| p.name == "exclusive_docking")
        .unwrap();
    assert_eq!(inv.verdict, Verdict::Inconclusive);
    assert_eq!(
        inv.message,
        format!(
            "no violation in the first 100 states, depth {}",
            r.complete_depth
        )
    );
    let rec = r
        .properties
        .iter()
        .find(|p| p.name == "recoverability")
        .unwrap();
    assert_eq!(rec.verdict, Verdict::Inconclusive);
    assert!(!r.all_hold());
    let text = r.to_string();
    assert!(
        text.contains("stopped: state bound of 100 states hit"),
        "{text}"
    );
    assert!(text.contains("UNKNOWN exclusive_docking"), "{text}");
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
        "outcome",
        "stopped",
        "complete_depth",
    ] {
        assert!(v.get(k).is_some(), "{k}");
    }
    assert_eq!(v["outcome"], "verified");
    assert_eq!(v["properties"][0]["verdict"], "holds");
    assert_eq!(v["properties"][0]["kind"], "deadlock_freedom");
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
        duplicate_filter: env("VERIFY_FILTER", "0") == "1",
        symmetry: env("VERIFY_SYM", "0") == "1",
        recoverability: env("VERIFY_REC", "1") == "1",
        max_states: 30_000_000,
        max_seconds: None,
        threads: env("VERIFY_THREADS", "1").parse().unwrap(),
        instances: std::env::var("VERIFY_INSTANCES").ok().map(PathBuf::from),
        replicate: Vec::new(),
        bitstate: None,
        manoeuvre_dir: None,
        initial_manoeuvre: None,
        por: env("VERIFY_POR", "0") == "1",
        value_symmetry: false,
    };
    let r = run_check(&o, &mut |_| {}).unwrap();
    println!("{r}");
}

#[test]
fn dot_output() {
    let (c, _) = flotilla::protocol::loader::load_file(
        std::path::Path::new(MOVING),
        &flotilla::protocol::loader::ManoeuvreNames::builtin(),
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
    assert_eq!(small.matches(" [label=").count(), 366);
    let e =
        flotilla::verify::reachable_dot(&opts(&["automata/docking"], 2, false, false)).unwrap_err();
    assert!(
        matches!(e, flotilla::verify::VerifyError::GraphTooLarge { .. }),
        "{e}"
    );
}

/// The parallel search (`threads` > 1) merges successors in state order: the same states,
/// transitions, edges, depths, orbit sums, verdicts and counterexamples as one thread, also
/// when the state bound stops it.
#[test]
fn parallel_search_is_identical() {
    let summary = |r: &CheckReport| {
        (
            r.states,
            r.transitions,
            r.edges,
            r.max_depth,
            r.full_states,
            r.complete_depth,
            r.properties
                .iter()
                .map(|p| (p.name.clone(), p.verdict, p.counterexample.clone()))
                .collect::<Vec<_>>(),
            r.dead_logic.clone(),
        )
    };
    let configs = [
        opts(&["automata/docking"], 2, true, false),
        opts(&["automata/docking"], 2, true, true),
        opts(&NO_BLOCK, 2, true, true),
        CheckOptions {
            max_states: 200_000,
            ..duplicating_k2_cap2(&ONE_BIT)
        },
    ];
    for o in configs {
        let one = check(&o);
        for threads in [2, 3] {
            let many = check(&CheckOptions {
                threads,
                ..o.clone()
            });
            assert_eq!(summary(&one), summary(&many), "threads={threads}: {o:?}");
        }
    }
}

/// `--bitstate`: an approximate search. It still finds the one-bit violation (a real one: the
/// counterexample replays in the engine, and it is no longer than the exact search's), never
/// proves a property on the shipped automata (inconclusive, exit status 3), visits at most the
/// exact search's states, and is refused where a property needs the reachable graph.
#[test]
fn bitstate_search_is_approximate() {
    let o = CheckOptions {
        bitstate: Some(26),
        ..duplicating_k2_cap2(&ONE_BIT)
    };
    let (text, r) = caught_opts(&o, "join_implies_blocked");
    assert!(steps(&text) >= 29, "{text}");
    assert_eq!(r.outcome, Outcome::Violated);
    let b = r.bitstate.expect("bitstate report");
    assert_eq!((b.bits_log2, b.hashes), (26, 2));
    assert!(b.fill > 0.0 && b.fill < 1.0 && b.miss_probability.is_finite());

    let exact = shipped(2, true, true);
    let o = CheckOptions {
        recoverability: false,
        bitstate: Some(24),
        ..opts(&["automata/docking"], 2, true, true)
    };
    let r = check(&o);
    assert!(
        r.states <= exact.states && r.states > exact.states * 9 / 10,
        "{r}"
    );
    assert_eq!(r.outcome, Outcome::Inconclusive, "{r}");
    assert_eq!(r.outcome.exit_code(), 3);
    for p in &r.properties {
        assert_ne!(p.verdict, Verdict::Violated, "{r}");
        // commands_accepted is decided per automaton, without the search
        if p.kind != flotilla::verify::PropertyKind::Reachable
            && p.kind != flotilla::verify::PropertyKind::CommandsAccepted
        {
            assert_eq!(p.verdict, Verdict::Inconclusive, "{r}");
        }
    }
    let v = serde_json::to_value(&r).unwrap();
    assert_eq!(v["bitstate"]["bits_log2"], 24);
    assert!(format!("{r}").contains("APPROXIMATE"));

    for bad in [
        CheckOptions {
            bitstate: Some(24),
            ..opts(&["automata/docking"], 1, true, false)
        },
        CheckOptions {
            bitstate: Some(3),
            recoverability: false,
            ..opts(&["automata/docking"], 1, true, false)
        },
    ] {
        assert!(run_check(&bad, &mut |_| {}).is_err(), "{bad:?}");
    }
}

/// Issue 12: the JSON report never holds NaN or an infinity (nor the `null` serde_json writes
/// for them), however short the run; a non-finite or non-positive `--max-seconds` is refused.
#[test]
fn json_numbers_are_finite() {
    fn walk(v: &serde_json::Value, path: &str) {
        match v {
            serde_json::Value::Number(n) => {
                assert!(n.as_f64().is_some_and(f64::is_finite), "{path}: {n}");
            }
            serde_json::Value::Array(a) => {
                for (i, x) in a.iter().enumerate() {
                    walk(x, &format!("{path}[{i}]"));
                }
            }
            serde_json::Value::Object(o) => {
                for (k, x) in o {
                    walk(x, &format!("{path}.{k}"));
                }
            }
            _ => {}
        }
    }
    for o in [
        opts(&["automata/docking"], 1, false, false),
        CheckOptions {
            recoverability: false,
            bitstate: Some(16),
            ..opts(&["automata/docking"], 1, true, false)
        },
        CheckOptions {
            max_states: 1,
            ..opts(&["automata/docking"], 2, true, true)
        },
    ] {
        let r = check(&o);
        let text = serde_json::to_string(&r).unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        walk(&v, "");
        for k in ["wall_s", "states_per_s", "bytes_per_state"] {
            assert!(v[k].as_f64().is_some_and(f64::is_finite), "{k}: {text}");
        }
    }
    assert_eq!(flotilla::verify::per_second(10, 0.0), 0.0);
    assert_eq!(flotilla::verify::per_second(10, f64::NAN), 0.0);
    for s in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let o = CheckOptions {
            max_seconds: Some(s),
            ..opts(&["automata/docking"], 1, false, false)
        };
        assert!(run_check(&o, &mut |_| {}).is_err(), "--max-seconds {s}");
    }
}

/// `--por`: partial-order reduction. On every configuration that fits, each property gets the
/// verdict of the full search (violations found stay found, their counterexamples replay in
/// the engine), with at most as many states; one, two and three threads give the same result.
#[test]
fn partial_order_reduction_keeps_the_verdicts() {
    let base = |paths: &[&str], k: usize, cap: usize, dup: bool, sym: bool| {
        lossy_opts(paths, k, cap, dup, sym, false)
    };
    let configs = [
        base(&["automata/docking"], 1, 2, true, false),
        base(&["automata/docking"], 2, 1, false, false),
        base(&["automata/docking"], 2, 2, false, true),
        base(&["automata/docking"], 3, 1, false, true),
        base(&["automata/separation"], 1, 2, true, false),
        base(&["automata/separation"], 2, 1, false, true),
        base(&NO_BLOCK, 2, 1, false, false),
        base(&LATE_GRANT, 2, 1, false, true),
        base(&NO_ACK, 2, 1, false, false),
        base(&["examples/tutorial/v1"], 2, 1, false, false),
        base(&["examples/tutorial/v2"], 2, 1, false, false),
        base(&["examples/tutorial/v3"], 2, 1, false, false),
    ];
    let mut reduced_somewhere = false;
    for o in configs {
        let full = check(&o);
        let por_opts = CheckOptions {
            por: true,
            ..o.clone()
        };
        let por = check(&por_opts);
        let verdicts = |r: &CheckReport| {
            r.properties
                .iter()
                .map(|p| (p.name.clone(), p.verdict))
                .collect::<Vec<_>>()
        };
        assert_eq!(verdicts(&full), verdicts(&por), "{o:?}\n{por}");
        assert!(por.states <= full.states, "{o:?}");
        assert!(por.por.is_some() && full.por.is_none());
        assert_eq!(por.full_states, None, "no unreduced count under --por");
        reduced_somewhere |= por.states < full.states;
        for p in &por.properties {
            if p.verdict == Verdict::Violated && p.counterexample.is_some() {
                caught_opts(&por_opts, &p.name);
            }
        }
        for threads in [2, 3] {
            let many = check(&CheckOptions {
                threads,
                ..por_opts.clone()
            });
            assert_eq!(
                (por.states, por.transitions, por.max_depth, por.por),
                (many.states, many.transitions, many.max_depth, many.por),
                "threads={threads}: {o:?}"
            );
            assert_eq!(verdicts(&por), verdicts(&many));
        }
    }
    assert!(reduced_somewhere);
}

/// The one-bit automata (issue 14's regression) are still caught with `--por`, on lossy and
/// duplicating links at capacity 2; and `--por` is refused where it is not sound.
#[test]
fn partial_order_reduction_still_catches_one_bit_sessions() {
    let o = CheckOptions {
        lossy: true,
        por: true,
        max_states: 6_000_000,
        ..duplicating_k2_cap2(&ONE_BIT)
    };
    let (text, r) = caught_opts(&o, "join_implies_blocked");
    assert_eq!(r.outcome, Outcome::Violated);
    assert!(r.por.is_some_and(|p| p.ample_states > 0), "{r}");
    assert!(steps(&text) >= 27, "{text}");
    assert!(format!("{r}").contains("partial-order reduction (--por)"));

    for (bad, why) in [
        (
            CheckOptions {
                por: true,
                ..opts(&["automata/docking"], 1, true, false)
            },
            "recoverability",
        ),
        (
            CheckOptions {
                por: true,
                recoverability: false,
                ..opts(&["automata/docking"], 1, false, false)
            },
            "--lossy",
        ),
    ] {
        let e = run_check(&bad, &mut |_| {}).unwrap_err();
        assert!(e.to_string().contains(why), "{e}");
    }
}

/// `--value-symmetry`: on every configuration that fits, each property gets the verdict of the
/// plain symmetric search, every violation the same shortest counterexample length (rebuilt
/// from the concrete initial state, replayed in the engine), with fewer states; one and two
/// threads agree; and the reduction is refused where it does not apply.
#[test]
fn value_symmetry_keeps_the_verdicts() {
    let base = |paths: &[&str], k: usize, cap: usize, dup: bool, recov: bool| {
        lossy_opts(paths, k, cap, dup, true, recov)
    };
    let configs = [
        base(&["automata/docking"], 2, 1, false, true),
        base(&["automata/docking"], 2, 2, false, true),
        base(&["automata/docking"], 3, 1, true, true),
        base(&NO_BLOCK, 2, 1, false, true),
        base(&NO_BLOCK, 3, 1, false, false),
        base(&LATE_GRANT, 2, 1, false, true),
        base(&NO_ACK, 2, 1, false, true),
        duplicating_k2_cap2(&ONE_BIT),
    ];
    for o in configs {
        let plain = check(&o);
        let vo = CheckOptions {
            value_symmetry: true,
            ..o.clone()
        };
        let vs = check(&vo);
        let verdicts = |r: &CheckReport| {
            r.properties
                .iter()
                .map(|p| {
                    // A search stopped by the bound decides less; compare what both decided.
                    let len = p.counterexample.as_ref().map(|c| c.steps.len());
                    (p.name.clone(), p.verdict, len)
                })
                .collect::<Vec<_>>()
        };
        if plain.stopped.is_none() {
            assert_eq!(verdicts(&plain), verdicts(&vs), "{o:?}\n{vs}");
            assert!(vs.states < plain.states, "{o:?}: {} states", vs.states);
        } else {
            // The one-bit configuration: the plain search stops at the bound; both find the
            // violation, equally short.
            let v = |r: &CheckReport| {
                let p = r
                    .properties
                    .iter()
                    .find(|p| p.name == "join_implies_blocked");
                p.and_then(|p| p.counterexample.as_ref().map(|c| c.steps.len()))
            };
            assert_eq!(v(&plain), v(&vs), "{vs}");
            assert!(v(&vs).is_some());
        }
        assert_eq!(
            vs.full_states, None,
            "no unreduced count with --value-symmetry"
        );
        for p in &vs.properties {
            if p.verdict == Verdict::Violated && p.counterexample.is_some() {
                caught_opts(&vo, &p.name);
            }
        }
        let two = check(&CheckOptions {
            threads: 2,
            ..vo.clone()
        });
        assert_eq!(
            (vs.states, vs.transitions, vs.max_depth),
            (two.states, two.transitions, two.max_depth),
            "{o:?}"
        );
    }

    // Refused: without symmetry; with --por; a property reading a rotated variable; a session
    // set to a literal (its rotations are never sent); a guard comparing a session with a
    // literal (a step that does not commute with the rotation).
    let dir = std::env::temp_dir().join(format!("flotilla-value-sym-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let props = dir.join("session.props.ron");
    std::fs::write(
        &props,
        r#"(properties: [(name: "s0", check: Invariant(ForAll(var: "m", role: "moving",
            pred: Not(VarEq(who: "m", var: "session", value: Int(2))))))])"#,
    )
    .unwrap();
    let literal = dir.join("moving.ron");
    let text = std::fs::read_to_string(MOVING).unwrap();
    assert!(text.contains(r#"Set("session", Next("session"))"#));
    std::fs::write(
        &literal,
        text.replace(
            r#"Set("session", Next("session"))"#,
            r#"Set("session", Int(1))"#,
        ),
    )
    .unwrap();
    let guard = dir.join("guard").join("moving.ron");
    std::fs::create_dir_all(guard.parent().unwrap()).unwrap();
    let refuse = r#"on: Receive(message: "Refuse", from: Peer("station")), guard: Eq(Payload, Var("session")),"#;
    assert!(text.contains(refuse));
    std::fs::write(
        &guard,
        text.replace(
            refuse,
            r#"on: Receive(message: "Refuse", from: Peer("station")), guard: Eq(Payload, Int(1)),"#,
        ),
    )
    .unwrap();
    let with_props = [STATIONARY, MOVING, props.to_str().unwrap()];
    let with_literal = [STATIONARY, literal.to_str().unwrap(), PROPS];
    let with_guard = [STATIONARY, guard.to_str().unwrap(), PROPS];
    for (bad, why) in [
        (
            CheckOptions {
                value_symmetry: true,
                ..opts(&["automata/docking"], 2, true, false)
            },
            "--symmetry",
        ),
        (
            CheckOptions {
                value_symmetry: true,
                por: true,
                recoverability: false,
                ..opts(&["automata/docking"], 2, true, true)
            },
            "--por",
        ),
        (
            CheckOptions {
                value_symmetry: true,
                ..opts(&with_props, 2, true, true)
            },
            "reads variable `session`",
        ),
        (
            CheckOptions {
                value_symmetry: true,
                ..opts(&with_literal, 2, true, true)
            },
            "outside the alphabet",
        ),
        (
            CheckOptions {
                value_symmetry: true,
                ..opts(&with_guard, 2, true, true)
            },
            "does not commute",
        ),
    ] {
        let e = run_check(&bad, &mut |_| {}).unwrap_err();
        assert!(e.to_string().contains(why), "{why}: {e}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// The shipped automata on lossy, duplicating links, every property including recoverability,
/// through value symmetry: two movers at capacity 2 (the plain symmetric search needs
/// 45 523 917 states and an edge graph of 9.5 GB for this) and four movers at capacity 1
/// (24 593 514 states and 6.4 GB); docs/model-checking.md.
#[test]
fn shipped_verdicts_with_value_symmetry() {
    for (k, cap, states, transitions) in [(2, 2, 4_383_015, 70_889_448), (4, 1, 261_045, 6_250_890)]
    {
        let r = check(&CheckOptions {
            capacity: cap,
            duplicating: true,
            value_symmetry: true,
            max_states: 6_000_000,
            threads: 2,
            ..opts(&["automata/docking"], k, true, true)
        });
        assert_eq!(r.outcome, Outcome::Verified, "{r}");
        assert!(r.properties.iter().any(|p| p.name == "recoverability"));
        assert_eq!((r.states, r.transitions), (states, transitions), "{r}");
    }
}

/// `--duplicate-filter` (issue 14): lossy, duplicating links at capacity `cap`, symmetry and
/// value symmetry, the receivers' duplicate filter on.
fn filtered(paths: &[&str], k: usize, cap: usize) -> CheckOptions {
    CheckOptions {
        capacity: cap,
        duplicating: true,
        duplicate_filter: true,
        value_symmetry: true,
        ..opts(paths, k, true, true)
    }
}

/// The one-bit automata (`tests/automata/one_bit/`), which violate three invariants at K = 2,
/// capacity 2 on duplicating links (`one_bit_sessions_fail_under_duplication`), are verified
/// *with* the receivers' duplicate filter: on duplicating links (the failing configuration,
/// plus the filter), and on lossy, duplicating links with recoverability, through symmetry and
/// through value symmetry. With the stale second copies gone, one bit separates an attempt
/// from the previous one, as the alternating-bit argument says on lossy FIFO links; with value
/// symmetry the quotient is the shipped (three-session) automata's, state for state.
#[test]
fn one_bit_sessions_hold_with_the_duplicate_filter() {
    let dup_only = CheckOptions {
        duplicate_filter: true,
        ..duplicating_k2_cap2(&ONE_BIT)
    };
    let lossy_sym = CheckOptions {
        value_symmetry: false,
        ..filtered(&ONE_BIT, 2, 2)
    };
    for (o, want) in [
        (dup_only, (1_224_995, Some(2_448_562), 12_201_802, 44)),
        (lossy_sym, (1_253_955, Some(2_506_482), 17_355_890, 37)),
        (filtered(&ONE_BIT, 2, 2), (257_832, None, 3_697_093, 27)),
    ] {
        let r = check(&o);
        assert_eq!(r.outcome, Outcome::Verified, "{o:?}\n{r}");
        assert!(r.duplicate_filter);
        assert_eq!(
            (r.states, r.full_states, r.transitions, r.max_depth),
            want,
            "{o:?}"
        );
        assert_eq!(
            r.properties.iter().any(|p| p.name == "recoverability"),
            o.recoverability
        );
    }
}

/// The shipped automata with the duplicate filter, lossy and duplicating links, symmetry and
/// value symmetry, every property including recoverability: K = 2 at capacity 2 (4 383 015
/// states without the filter), the same on two threads; K = 3 at capacity 1, where a
/// duplicate never fits a channel, so the filter changes nothing (the counts of the unfiltered
/// run). K = 3 at capacity 2: `shipped_k3_cap2_with_the_duplicate_filter` (ignored).
#[test]
fn shipped_verdicts_with_the_duplicate_filter() {
    let o = filtered(&["automata/docking"], 2, 2);
    let r = check(&o);
    assert_eq!(r.outcome, Outcome::Verified, "{r}");
    assert!(r.properties.iter().any(|p| p.name == "recoverability"));
    assert_eq!(
        (r.states, r.transitions, r.max_depth),
        (257_832, 3_697_093, 27),
        "{r}"
    );
    let two = check(&CheckOptions {
        threads: 2,
        ..o.clone()
    });
    assert_eq!(
        (two.states, two.transitions, two.max_depth, two.edges),
        (r.states, r.transitions, r.max_depth, r.edges)
    );
    let text = r.to_string();
    assert!(
        text.contains("duplicate filter (--duplicate-filter): on"),
        "{text}"
    );
    let json = serde_json::to_value(&r).unwrap();
    assert_eq!(json["duplicate_filter"], serde_json::Value::Bool(true));

    let cap1 = check(&filtered(&["automata/docking"], 3, 1));
    let plain = check(&CheckOptions {
        duplicate_filter: false,
        ..filtered(&["automata/docking"], 3, 1)
    });
    assert_eq!(cap1.outcome, Outcome::Verified, "{cap1}");
    assert_eq!(
        (cap1.states, cap1.transitions, cap1.max_depth),
        (plain.states, plain.transitions, plain.max_depth)
    );
    assert_eq!((cap1.states, cap1.transitions), (26_769, 501_969));
    // Off, the report says nothing about it (the JSON has no such key).
    assert!(!plain.duplicate_filter);
    assert!(!plain.to_string().contains("duplicate filter"));
    let json = serde_json::to_value(&plain).unwrap();
    assert!(json.get("duplicate_filter").is_none());
}

/// Issue 14's last configuration: K = 3, capacity 2, lossy and duplicating links, with the
/// duplicate filter, symmetry and value symmetry, no recoverability (the edge graph holds
/// 431 279 883 distinct edges: verified once with it, 271.5 s and 11.4 GB on two threads).
/// Verified in 40 754 414 states. Ignored in CI: in release 109.9 s on one thread (load
/// 4.3–7.2), 115.1 s and 133.6 s on two (load 3.9–5.3 and 8.1–8.9: the machine was shared),
/// 2.1 GB; a debug build is slower still. Run with
/// `cargo test --release --test verify -- --ignored shipped_k3_cap2_with_the_duplicate_filter`,
/// or `flotilla check automata/docking --movers 3 --capacity 2 --lossy --duplicating
/// --duplicate-filter --symmetry --value-symmetry --no-recoverability --max-states 60000000`.
#[test]
#[ignore]
fn shipped_k3_cap2_with_the_duplicate_filter() {
    let r = check(&CheckOptions {
        recoverability: false,
        max_states: 60_000_000,
        threads: 2,
        ..filtered(&["automata/docking"], 3, 2)
    });
    assert_eq!(r.outcome, Outcome::Verified, "{r}");
    assert_eq!(
        (r.states, r.transitions, r.max_depth),
        (40_754_414, 831_190_332, 40),
        "{r}"
    );
}

/// The duplicate filter with partial-order reduction (the same verdicts as the full search,
/// at most as many states, the counterexamples replay; the discard of a copy is an invisible
/// step), with a bitstate search (at most the exact count, nothing proved), and refused
/// without duplicating links: one mover at capacity 2, lossy and duplicating links, the
/// shipped docking automata, the late-grant variant (violated) and the separation automata.
#[test]
fn duplicate_filter_with_por_and_bitstate() {
    let base = |paths: &[&str]| CheckOptions {
        capacity: 2,
        duplicating: true,
        duplicate_filter: true,
        recoverability: false,
        ..opts(paths, 1, true, false)
    };
    for o in [
        base(&["automata/docking"]),
        base(&LATE_GRANT),
        base(&["automata/separation"]),
    ] {
        let full = check(&o);
        let por_opts = CheckOptions {
            por: true,
            ..o.clone()
        };
        let por = check(&por_opts);
        let verdicts = |r: &CheckReport| {
            r.properties
                .iter()
                .map(|p| (p.name.clone(), p.verdict))
                .collect::<Vec<_>>()
        };
        assert_eq!(verdicts(&full), verdicts(&por), "{o:?}\n{por}");
        assert!(por.states <= full.states, "{o:?}");
        assert!(por.duplicate_filter && full.duplicate_filter);
        for p in &por.properties {
            if p.verdict == Verdict::Violated && p.counterexample.is_some() {
                caught_opts(&por_opts, &p.name);
            }
        }
        let two = check(&CheckOptions {
            threads: 2,
            ..por_opts.clone()
        });
        assert_eq!(
            (por.states, por.transitions, por.por),
            (two.states, two.transitions, two.por)
        );
        let bits = check(&CheckOptions {
            bitstate: Some(26),
            ..o.clone()
        });
        assert!(bits.states <= full.states, "{o:?}");
        match full.outcome {
            Outcome::Verified => assert_eq!(bits.outcome, Outcome::Inconclusive, "{o:?}"),
            _ => assert_ne!(bits.outcome, Outcome::Verified, "{o:?}"),
        }
    }
    let e = run_check(
        &CheckOptions {
            duplicate_filter: true,
            ..opts(&["automata/docking"], 1, true, false)
        },
        &mut |_| {},
    )
    .unwrap_err();
    assert!(
        e.to_string()
            .contains("--duplicate-filter needs --duplicating"),
        "{e}"
    );
}
