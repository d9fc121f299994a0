//! The timed check (`flotilla check --timed`, `flotilla::verify::timed`): the zone-graph
//! search against the timed-automata literature (Fischer's mutual exclusion, the train–gate
//! controller), against its integer-clock oracle, and on the shipped docking protocol.

use std::path::PathBuf;

use flotilla::verify::timed::discrete::explore_discrete;
use flotilla::verify::timed::network::{fischer, train_gate};
use flotilla::verify::timed::trace::step_times;
use flotilla::verify::timed::{
    TimedKind, TimedOptions, TimedReport, ZoneLimits, check_timed, explore, prepare_timed,
    run_timed_check,
};
use flotilla::verify::{CheckOptions, Verdict, run_check};

fn limits() -> ZoneLimits {
    ZoneLimits {
        max_states: 2_000_000,
        max_seconds: None,
        threads: 2,
    }
}

#[test]
fn fischer_is_safe_exactly_when_the_wait_exceeds_the_set_delay() {
    // The literature's verdict (Lamport 1987; the UPPAAL and TChecker benchmark), closed
    // constraints: with x ≤ set_delay to write and x ≥ wait_delay to enter, mutual
    // exclusion holds iff wait_delay > set_delay.
    for n in [2, 3] {
        for (set, wait) in [(1, 1), (1, 2), (2, 1), (2, 2), (2, 3), (3, 2), (3, 4)] {
            let net = fischer(n, set, wait);
            let g = explore(&net, limits()).unwrap();
            assert!(g.stopped.is_none());
            let violated = g.found[0].is_some();
            assert_eq!(
                violated,
                wait <= set,
                "n = {n}, set {set}, wait {wait}: {} symbolic states",
                g.states.len()
            );
        }
    }
}

#[test]
fn fischer_violation_is_the_shortest_timed_trace() {
    // set = wait = 2: both request at once, the first writes and enters at x = 2, the
    // second writes at the last moment (2 after its request) and enters 2 later. Six steps
    // (three per process), the second entry no earlier than 2 · wait = 4 and unbounded above
    // (the run may start late).
    let net = fischer(2, 2, 2);
    let g = explore(&net, limits()).unwrap();
    let id = g.found[0].expect("violated");
    let path = g.path(id);
    assert_eq!(path.len() - 1, 6, "shortest violation in steps");
    let times = step_times(&net, &g, id, None).unwrap();
    assert_eq!(times.len(), 6);
    let last = times[5];
    assert_eq!(last.earliest, 4);
    assert_eq!(last.latest, None);
    // the concrete run is consistent: times never decrease and lie in their intervals
    let mut t = 0;
    for s in &times {
        let at =
            s.at.expect("a concrete integer run exists for closed constraints");
        assert!(at >= t && at >= s.earliest && s.latest.is_none_or(|l| at <= l));
        t = at;
    }
    assert_eq!(times[5].at, Some(4));
    let labels: Vec<String> = path[1..]
        .iter()
        .map(|&k| net.describe(g.labels[k as usize].as_ref().unwrap()))
        .collect();
    assert_eq!(labels.iter().filter(|l| l.ends_with("-> cs")).count(), 2);
}

#[test]
fn train_gate_is_safe_with_the_papers_delays_and_unsafe_when_the_controller_is_late() {
    // Alur & Dill (1994): the controller lowers the gate 1 after the approach, the gate is
    // down within 1 more, the train enters after more than 2 (closed form: ≥ 3). Safe.
    let ok = train_gate(3, 1);
    let g = explore(&ok, limits()).unwrap();
    assert!(g.stopped.is_none());
    assert!(g.found[0].is_none() && g.found[1].is_none() && g.found[2].is_none());
    assert!(g.found[3].is_some(), "the train does get into the crossing");
    // A controller that waits 2 lets the train in while the gate is still lowering; one
    // that waits 3 while it is still up.
    let g2 = explore(&train_gate(3, 2), limits()).unwrap();
    assert!(g2.found[1].is_some() && g2.found[0].is_none());
    let g3 = explore(&train_gate(3, 3), limits()).unwrap();
    assert!(g3.found[0].is_some());
}

#[test]
fn zone_verdicts_agree_with_the_integer_clock_oracle_on_the_classics() {
    for (set, wait) in [(1, 1), (1, 2), (2, 2), (2, 3), (3, 2)] {
        let net = fischer(2, set, wait);
        let z = explore(&net, limits()).unwrap();
        let d = explore_discrete(&net, 1_000_000).unwrap();
        assert!(!d.truncated);
        let zf: Vec<bool> = z.found.iter().map(Option::is_some).collect();
        assert_eq!(zf, d.found, "fischer set {set} wait {wait}");
    }
    for (enter, delay) in [(3, 1), (3, 2), (3, 3), (4, 2)] {
        let net = train_gate(enter, delay);
        let z = explore(&net, limits()).unwrap();
        let d = explore_discrete(&net, 1_000_000).unwrap();
        assert!(!d.truncated);
        let zf: Vec<bool> = z.found.iter().map(Option::is_some).collect();
        assert_eq!(zf, d.found, "train-gate enter {enter} delay {delay}");
    }
}

fn small(stationary: &str, lossy: bool) -> (CheckOptions, TimedOptions) {
    let o = CheckOptions {
        paths: vec![
            PathBuf::from(stationary),
            PathBuf::from("tests/automata/timed_small/moving.ron"),
            PathBuf::from("tests/automata/timed_small/properties.ron"),
        ],
        movers: 1,
        capacity: 1,
        lossy,
        recoverability: false,
        ..CheckOptions::default()
    };
    let t = TimedOptions {
        latency_s: 0.0,
        jitter_s: 1.0,
        resolution_s: 1.0,
        manoeuvre_dir: Some(PathBuf::from("tests/automata/timed_small/manoeuvres")),
        nominal_only: false,
    };
    (o, t)
}

#[test]
fn zone_verdicts_agree_with_the_integer_clock_oracle_on_the_docking_protocol() {
    // The docking automata with small constants (one mover, capacity 1): every goal — the
    // invariant, the witnesses, the time-outs, the bounded responses — has the same
    // verdict in dense time (zones) and in integer time.
    let mut differ = 0;
    for st in [
        "tests/automata/timed_small/stationary.ron",
        "tests/automata/timed_small/short/stationary.ron",
    ] {
        for lossy in [false, true] {
            let (o, t) = small(st, lossy);
            let p = prepare_timed(&o, &t).unwrap();
            let sys = p.system().unwrap();
            let z = explore(&sys, limits()).unwrap();
            assert!(z.stopped.is_none());
            let d = explore_discrete(&sys, 5_000_000).unwrap();
            assert!(!d.truncated, "{st}: {} integer states", d.states);
            let zf: Vec<bool> = z.found.iter().map(Option::is_some).collect();
            assert_eq!(zf, d.found, "{st} lossy {lossy}: {:?}", p.goal_names());
            differ += zf.iter().filter(|&&b| b).count();
        }
    }
    assert!(
        differ > 0,
        "some goal is hit: the comparison is not vacuous"
    );
}

fn verdict(r: &TimedReport, name: &str) -> Verdict {
    r.properties
        .iter()
        .find(|p| p.name == name)
        .unwrap_or_else(|| panic!("no property {name}"))
        .verdict
}

#[test]
fn small_lease_below_the_contract_is_a_spurious_time_out() {
    let (o, t) = small("tests/automata/timed_small/short/stationary.ron", false);
    let r = run_timed_check(&o, &t).unwrap();
    assert_eq!(verdict(&r, "lease_not_spurious"), Verdict::Violated);
    let (o, t) = small("tests/automata/timed_small/stationary.ron", false);
    let r = run_timed_check(&o, &t).unwrap();
    assert_eq!(verdict(&r, "lease_not_spurious"), Verdict::Holds, "{r}");
    assert_eq!(verdict(&r, "docks_in_time"), Verdict::Holds, "{r}");
    assert_eq!(verdict(&r, "docks_in_time_tight"), Verdict::Violated, "{r}");
}

fn shipped(paths: &[&str], movers: usize, capacity: usize, lossy: bool) -> CheckOptions {
    CheckOptions {
        paths: paths.iter().map(PathBuf::from).collect(),
        movers,
        capacity,
        lossy,
        recoverability: false,
        threads: 2,
        ..CheckOptions::default()
    }
}

#[test]
fn shipped_docking_keeps_its_timers_k2() {
    // The shipped automata, two movers, capacity 1, lossy: safety as in the untimed check,
    // and on nominal runs no lease, Welcome or Joining time-out and every granted mover
    // docked within 201 s.
    // (nominal runs only: the timed properties speak about them; the untimed check proves
    // the invariants for every run)
    let o = shipped(&["automata/docking", "automata/docking/timed"], 2, 1, true);
    let t = TimedOptions {
        nominal_only: true,
        ..TimedOptions::default()
    };
    let r = run_timed_check(&o, &t).unwrap();
    assert_eq!(r.stopped, None);
    for p in &r.properties {
        assert_eq!(p.verdict, Verdict::Holds, "{}: {}\n{r}", p.name, p.message);
    }
    // one mover, capacity 2, lossy, every run (not only the nominal ones)
    let o1 = shipped(&["automata/docking", "automata/docking/timed"], 1, 2, true);
    let r1 = run_timed_check(&o1, &TimedOptions::default()).unwrap();
    assert_eq!(r1.stopped, None);
    for p in &r1.properties {
        assert_eq!(p.verdict, Verdict::Holds, "{}: {}\n{r1}", p.name, p.message);
    }
    assert!(
        r.contracts
            .iter()
            .any(|c| c.manoeuvre == "assemble" && c.max_s == 200.0)
    );
}

#[test]
fn a_lease_below_the_assemble_contract_fails_only_the_timed_check() {
    let files = [
        "tests/automata/short_lease/stationary.ron",
        "automata/docking/moving.ron",
        "automata/docking/properties.ron",
    ];
    // untimed: every property holds (the abstraction lets the lease fire at any step)
    let mut u = shipped(&files, 2, 1, true);
    u.recoverability = true;
    let ur = run_check(&u, &mut |_| {}).unwrap();
    assert!(ur.properties.iter().all(|p| p.holds), "{ur}");
    // timed: the lease expires in a nominal run, with a timed trace
    let mut tf = files.to_vec();
    tf.push("automata/docking/timed/properties.ron");
    let o = shipped(&tf, 2, 1, true);
    let t = TimedOptions {
        manoeuvre_dir: Some(PathBuf::from("automata/manoeuvres")),
        nominal_only: true,
        ..TimedOptions::default()
    };
    let r = run_timed_check(&o, &t).unwrap();
    assert_eq!(verdict(&r, "lease_not_spurious"), Verdict::Violated, "{r}");
    assert_eq!(
        verdict(&r, "granted_mover_docks_in_time"),
        Verdict::Violated
    );
    assert_eq!(verdict(&r, "exclusive_docking"), Verdict::Holds);
    let p = r
        .properties
        .iter()
        .find(|p| p.name == "lease_not_spurious")
        .unwrap();
    assert_eq!(p.kind, TimedKind::NoSpuriousTimeout);
    let tr = p.trace.as_ref().unwrap();
    let last = tr.steps.last().unwrap();
    // the lease fires exactly 100 s after the Grant, while the mover still runs assemble
    let grant = tr
        .steps
        .iter()
        .find(|s| s.step.sent.iter().any(|m| m.message == "Grant"))
        .unwrap();
    let (g_at, l_at) = (grant.at_s.unwrap(), last.at_s.unwrap());
    assert!((l_at - g_at - 100.0).abs() < 1e-6, "{g_at} {l_at}");
    assert_eq!(last.step.module, "stationary");
    assert_eq!(last.step.to, "Abort");
    let mover = &grant.step.sent[0].to;
    let approach = tr
        .steps
        .iter()
        .rev()
        .find(|s| &s.step.module == mover)
        .unwrap();
    assert_eq!(approach.step.to, "Approach");
    assert_eq!(approach.manoeuvre.as_deref(), Some("assemble"));
    // the replay carries the concrete times
    assert_eq!(tr.replay.steps.last().unwrap().t_s, l_at);
}

#[test]
fn timed_properties_are_refused_by_the_untimed_check() {
    let o = shipped(&["automata/docking", "automata/docking/timed"], 1, 1, false);
    let e = run_check(&o, &mut |_| {}).unwrap_err().to_string();
    assert!(e.contains("--timed"), "{e}");
}

#[test]
fn bad_timing_is_refused_with_the_value() {
    let o = shipped(&["automata/docking"], 1, 1, false);
    let t = TimedOptions {
        latency_s: 0.105,
        ..TimedOptions::default()
    };
    let e = run_timed_check(&o, &t).unwrap_err().to_string();
    assert!(e.contains("latency") && e.contains("0.105"), "{e}");
    let mut s = o.clone();
    s.symmetry = true;
    let e = run_timed_check(&s, &TimedOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("symmetry"), "{e}");
    let p = prepare_timed(&o, &TimedOptions::default()).unwrap();
    let r = check_timed(&p, limits()).unwrap();
    assert_eq!(r.outcome, flotilla::verify::Outcome::Verified, "{r}");
}

#[test]
fn the_short_lease_trace_in_the_closed_loop_expires_mid_approach() {
    // The timed counterexample's operator commands at their concrete times (+ 2 s) in the
    // Fig. 9 docking scenario with the short-lease platform: the lease expires while the
    // granted mover still runs `assemble` (examples/timed_lease_in_the_loop.rs prints it).
    use flotilla::protocol::engine::TraceEvent;
    use flotilla::protocol::trace::TriggerRecord;
    use flotilla::sim::counterexample::{module_map, schedule_operator_steps};
    use flotilla::sim::scenario::AutomataSource;
    use flotilla::sim::{LoadedScenario, Simulation};
    let short = "tests/automata/short_lease/stationary.ron";
    let moving = "automata/docking/moving.ron";
    let o = shipped(
        &[short, moving, "automata/docking/timed/properties.ron"],
        2,
        1,
        true,
    );
    let t = TimedOptions {
        manoeuvre_dir: Some(PathBuf::from("automata/manoeuvres")),
        nominal_only: true,
        ..TimedOptions::default()
    };
    let r = run_timed_check(&o, &t).unwrap();
    let p = r
        .properties
        .iter()
        .find(|p| p.name == "lease_not_spurious")
        .unwrap();
    let trace = p.trace.as_ref().unwrap();
    let checked = flotilla::verify::prepare(&shipped(&[short, moving], 2, 1, false))
        .unwrap()
        .model
        .sys;
    let mut loaded =
        LoadedScenario::load(std::path::Path::new("examples/scenarios/fig9_docking.ron")).unwrap();
    let map = module_map(&checked, &loaded.scenario).unwrap();
    let n = schedule_operator_steps(&mut loaded.scenario, &trace.replay, &map, 2.0, 1.0).unwrap();
    assert!(n >= 2, "make_available and dock");
    let root = std::env::current_dir().unwrap();
    if let Some(pr) = loaded.scenario.protocol.as_mut() {
        pr.automata = AutomataSource::Files(vec![
            root.join(short).display().to_string(),
            root.join(moving).display().to_string(),
        ]);
    }
    let out = Simulation::new(loaded).unwrap().run(|_| {}).unwrap();
    let expiry = out
        .protocol_trace
        .iter()
        .find(|e| match &e.event {
            TraceEvent::Transition { trigger, .. } | TraceEvent::Ignored { trigger, .. } => {
                matches!(trigger, TriggerRecord::Timeout(x) if x == "lease_t")
            }
            _ => false,
        })
        .expect("the lease expires in the closed loop");
    // the granted mover: the one the trace's Grant went to
    let granted = trace
        .steps
        .iter()
        .find_map(|s| s.step.sent.iter().find(|m| m.message == "Grant"))
        .map(|m| map[&m.to].clone())
        .unwrap();
    let active = out
        .switches
        .iter()
        .rev()
        .find(|s| s.module == granted && s.switch.t_s <= expiry.t_s)
        .unwrap();
    assert_eq!(
        active.switch.to, "assemble",
        "mid-approach at {} s",
        expiry.t_s
    );
    assert!(
        expiry.t_s - active.switch.t_s > 99.0,
        "{} {}",
        expiry.t_s,
        active.switch.t_s
    );
}

#[test]
fn a_manoeuvre_past_its_contract_raises_contract_exceeded() {
    // The fig9 docking with the small-constant manoeuvre folder (assemble contract [2, 6] s):
    // the ~113 s approach is still running 6 s after it started, so the supervisor raises
    // ContractExceeded once, the protocol trace records it (the docking automata ignore it),
    // summary.json lists it and the replay viewer's data marks it.
    use flotilla::protocol::engine::TraceEvent;
    use flotilla::protocol::format::SupervisorKind;
    use flotilla::protocol::trace::TriggerRecord;
    use flotilla::sim::scenario::ManoeuvreSource;
    use flotilla::sim::{LoadedScenario, Simulation};
    let mut loaded =
        LoadedScenario::load(std::path::Path::new("examples/scenarios/fig9_docking.ron")).unwrap();
    let dir = std::env::current_dir()
        .unwrap()
        .join("tests/automata/timed_small/manoeuvres");
    loaded.scenario.manoeuvres = ManoeuvreSource::Dir(dir.display().to_string());
    let out = Simulation::new(loaded).unwrap().run(|_| {}).unwrap();
    let m1 = out.summary.modules.iter().find(|m| m.id == "m1").unwrap();
    assert_eq!(
        m1.contracts_exceeded.len(),
        1,
        "{:?}",
        m1.contracts_exceeded
    );
    let c = &m1.contracts_exceeded[0];
    assert_eq!(c.manoeuvre, "assemble");
    assert!((c.t_s - c.started_s - 6.0).abs() < 0.011, "{c:?}");
    let traced = out.protocol_trace.iter().any(|e| {
        e.module == "m1"
            && matches!(&e.event, TraceEvent::Ignored { trigger: TriggerRecord::Supervisor { event, .. }, .. }
                if *event == SupervisorKind::ContractExceeded)
    });
    assert!(traced, "the event reaches the automaton and is traced");
    let json = serde_json::to_string(&out.summary).unwrap();
    assert!(json.contains("\"contracts_exceeded\":[{"), "{json}");
    let data = flotilla::viewer::ReplayData::from_run(&out, &Default::default());
    assert!(
        data.contracts_exceeded
            .iter()
            .any(|(_, _, m)| m == "assemble")
    );
}
