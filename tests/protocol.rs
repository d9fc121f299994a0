//! Protocol automata: validation of shipped and broken files, engine runs over the network.

use flotilla::protocol::validate::{default_manoeuvres, validate_file, validate_str};
use std::path::Path;

const STATIONARY: &str = "automata/docking/stationary.ron";
const MOVING: &str = "automata/docking/moving.ron";

#[test]
fn shipped_automata_validate_cleanly() {
    let (n, r) = flotilla::verify::validate::validate_paths(
        &[STATIONARY.into(), MOVING.into()],
        &flotilla::protocol::loader::ManoeuvreNames::builtin(),
    );
    assert_eq!(n, 2);
    for f in r.errors.iter().chain(&r.warnings) {
        eprintln!("{f}");
    }
    assert!(r.errors.is_empty(), "{} errors", r.errors.len());
    assert!(r.warnings.is_empty(), "{} warnings", r.warnings.len());
    assert_eq!(r.exit_code(), 0);
    let (c, _) = validate_file(Path::new(MOVING), &default_manoeuvres());
    let (_, c) = c.unwrap();
    assert_eq!(
        c.states,
        ["Indep", "Wait", "Approach", "Join", "Coord", "Abort"]
    );
    let _ = validate_str;
}

// ---------------------------------------------------------------------------------------------
// The validator catches each class of bad file.

const BASE: &str = r#"(
    name: "t",
    role: "r",
    peers: [(name: "p", role: "r")],
    messages: [(name: "Ping", payload: Range(0, 1)), (name: "Pong")],
    variables: [(name: "v", domain: Range(0, 1), initial: Int(0))],
    timers: [(name: "tm", duration_s: 1.0)],
    states: ["A", "B"],
    initial: "A",
    transitions: [
        (from: "A", on: Receive(message: "Ping", from: Peer("p")), guard: Eq(Payload, Var("v")),
         do: [Send(message: "Pong", to: Sender), StartTimer("tm")], to: "B"),
        (from: "B", on: Timeout("tm"), do: [Command(manoeuvre: "dp")], to: "A"),
    ],
)"#;

fn check(text: &str) -> flotilla::protocol::validate::ValidationReport {
    validate_str(text, Path::new("bad.ron"), &default_manoeuvres()).1
}

#[test]
fn base_file_is_clean() {
    let r = check(BASE);
    assert!(
        r.errors.is_empty() && r.warnings.is_empty(),
        "{:?}",
        r.errors
    );
}

/// Replace `from` by `to` in BASE, validate, and return (message, line) of the first error.
fn first_error(from: &str, to: &str) -> (String, usize) {
    assert!(BASE.contains(from), "{from}");
    let r = check(&BASE.replacen(from, to, 1));
    let f = r
        .errors
        .first()
        .unwrap_or_else(|| panic!("no error for {to}"));
    (f.message.clone(), f.line)
}

#[test]
fn validator_names_the_bad_item_and_line() {
    let cases: [(&str, &str, &str, usize); 9] = [
        (
            r#"to: "B"),"#,
            r#"to: "Nowhere"),"#,
            "unknown state `Nowhere`",
            12,
        ),
        (
            r#"message: "Ping""#,
            r#"message: "Pang""#,
            "unknown message `Pang`",
            11,
        ),
        (
            r#"Timeout("tm")"#,
            r#"Timeout("tx")"#,
            "unknown timer `tx`",
            13,
        ),
        (r#"Var("v")"#, r#"Var("w")"#, "unknown variable `w`", 11),
        (r#"Peer("p")"#, r#"Peer("q")"#, "unknown peer `q`", 11),
        (
            r#"manoeuvre: "dp""#,
            r#"manoeuvre: "dance""#,
            "unknown manoeuvre `dance`",
            13,
        ),
        (
            r#"states: ["A", "B"]"#,
            r#"states: ["A", "B", "A"]"#,
            "duplicate name `A`",
            8,
        ),
        (
            r#"initial: "A""#,
            r#"initial: "Z""#,
            "unknown initial state `Z`",
            9,
        ),
        (
            r#"to: Sender)"#,
            r#"to: Sender, payload: Int(1))"#,
            "carries no payload",
            12,
        ),
    ];
    for (from, to, want, line) in cases {
        let (msg, l) = first_error(from, to);
        assert!(msg.contains(want), "{to}: got {msg:?}");
        assert_eq!(l, line, "{to}: {msg}");
    }
}

#[test]
fn ron_syntax_error_has_position() {
    let r = check(&BASE.replacen(r#"initial: "A","#, r#"initial: "A""#, 1));
    let f = &r.errors[0];
    assert!(
        f.message.contains("invalid automaton file"),
        "{}",
        f.message
    );
    assert_eq!(f.line, 10, "{}", f.message);
    let r = check(&BASE.replacen("initial:", "inital:", 1));
    assert!(
        r.errors[0].message.contains("inital"),
        "{} {}:{}",
        r.errors[0].message,
        r.errors[0].line,
        r.errors[0].col
    );
    // The first `initial:` is the variable's, on line 6.
    assert_eq!(r.errors[0].line, 6, "{}", r.errors[0].message);
}

#[test]
fn overlapping_transitions_are_errors_exclusive_guards_are_not() {
    let extra = r#"        (from: "A", on: Receive(message: "Ping", from: Role("r")), do: [], to: "A"),
    ],"#;
    let r = check(&BASE.replacen("    ],", extra, 1));
    assert_eq!(r.errors.len(), 1, "{:?}", r.errors);
    assert!(
        r.errors[0].message.contains("can both fire"),
        "{}",
        r.errors[0].message
    );
    assert_eq!(r.errors[0].line, 14);
    assert_eq!(r.exit_code(), 1);
    let exclusive = r#"        (from: "A", on: Receive(message: "Ping", from: Role("r")), guard: Ne(Var("v"), Payload), do: [], to: "A"),
    ],"#;
    let r = check(&BASE.replacen("    ],", exclusive, 1));
    assert!(r.errors.is_empty(), "{:?}", r.errors);
}

#[test]
fn unreachable_state_is_a_warning_only() {
    let r = check(&BASE.replacen(r#"states: ["A", "B"]"#, r#"states: ["A", "B", "Lost"]"#, 1));
    assert!(r.errors.is_empty());
    assert_eq!(r.warnings.len(), 1);
    assert!(r.warnings[0].message.contains("`Lost` is unreachable"));
    assert_eq!((r.warnings[0].line, r.warnings[0].col), (8, 25));
    assert_eq!(r.exit_code(), 0);
}

// ---------------------------------------------------------------------------------------------
// Engine runs over the simulated network with a mock supervisor.

use flotilla::network::{Delivery, LinkSpec, Network};
use flotilla::protocol::engine::{
    Engine, NoConditions, NumberedMessage, StepInput, StepOutput, TraceEntry, TraceEvent,
    TriggerRecord,
};
use flotilla::protocol::semantics::{InstanceSpec, System};
use flotilla::types::{ModuleId, SupervisorEvent};
use std::collections::BTreeMap;

/// The shipped manoeuvre library (what the mock supervisor's events name).
fn builtin_library() -> flotilla::manoeuvre::ManoeuvreLibrary {
    flotilla::sim::library::manoeuvres(
        &flotilla::sim::scenario::ManoeuvreSource::Builtin,
        Path::new(""),
    )
    .unwrap()
}

struct Run {
    engine: Engine,
    /// Messages sent, in order: (from, to, name, payload).
    trace: Vec<TraceEntry>,
}

fn system(movers: &[&str]) -> System {
    let m = flotilla::protocol::loader::ManoeuvreNames::builtin();
    let st = flotilla::protocol::loader::load_file(Path::new(STATIONARY), &m)
        .unwrap()
        .0;
    let mv = flotilla::protocol::loader::load_file(Path::new(MOVING), &m)
        .unwrap()
        .0;
    let mut modules = vec!["centre".to_string()];
    modules.extend(movers.iter().map(|s| s.to_string()));
    let mut inst = vec![InstanceSpec {
        module: "centre".into(),
        automaton: "docking_stationary".into(),
        peers: BTreeMap::new(),
        offsets: BTreeMap::new(),
    }];
    for (k, mv) in movers.iter().enumerate() {
        inst.push(InstanceSpec {
            module: mv.to_string(),
            automaton: "docking_moving".into(),
            peers: [("station".to_string(), "centre".to_string())].into(),
            offsets: [(
                "berth".to_string(),
                [if k == 0 { -6.0 } else { 6.0 }, 0.0, 0.0],
            )]
            .into(),
        });
    }
    System::bind(vec![st, mv], &modules, &inst).unwrap()
}

/// Run to `t_end` (s) at 0.1 s steps. `ops`: (time, module, command). The mock supervisor
/// completes `assemble` `assemble_s` after it is commanded (never, if `None`).
/// After every step, the safety invariants are asserted.
fn run(
    movers: &[&str],
    link: LinkSpec,
    seed: u64,
    ops: &[(f64, usize, &str)],
    assemble_s: Option<f64>,
    t_end: f64,
) -> Run {
    let sys = system(movers);
    let n = sys.modules.len();
    let library = builtin_library();
    let assemble = library.id_of("assemble").unwrap();
    let mut engine = Engine::new(sys, &library);
    let mut net: Network<NumberedMessage> = Network::uniform(n, link, seed).unwrap();
    let mut out = StepOutput::default();
    let mut delivered: Vec<Delivery<NumberedMessage>> = vec![];
    let mut completes: Vec<(f64, ModuleId)> = vec![];
    let steps = (t_end / 0.1).round() as usize;
    for k in 0..=steps {
        let t = k as f64 * 0.1;
        delivered.clear();
        net.deliver_until(t, &mut delivered);
        let mut sup = vec![];
        completes.retain(|&(tc, m)| {
            if tc <= t + 1e-9 {
                sup.push((m, SupervisorEvent::Complete { spec: assemble }));
                false
            } else {
                true
            }
        });
        let op: Vec<(ModuleId, String)> = ops
            .iter()
            .filter(|o| (o.0 - t).abs() < 0.05)
            .map(|o| (ModuleId::new(o.1), o.2.to_string()))
            .collect();
        engine.step(
            t,
            &StepInput {
                delivered: &delivered,
                supervisor: &sup,
                operator: &op,
                lost: &[],
            },
            &NoConditions,
            &mut out,
        );
        for s in &out.sends {
            let outcome = net.send(t, s.from, s.to, s.numbered()).unwrap();
            engine.record_send(t, s, outcome);
        }
        for (m, c) in &out.commands {
            if c.manoeuvre == "assemble"
                && let Some(d) = assemble_s
            {
                completes.push((t + d, *m));
            }
        }
        check_invariants(&engine, n);
    }
    let trace = engine.trace().to_vec();
    Run { engine, trace }
}

/// Nobody is in Approach/Join unless the station is blocked for it; at most one is.
fn check_invariants(e: &Engine, n: usize) {
    let blocked = e.var_of(ModuleId::new(0), "blocked_for").unwrap();
    let mut active = 0;
    for m in 1..n {
        let s = e.state_of(ModuleId::new(m)).unwrap();
        if s == "Approach" || s == "Join" {
            active += 1;
            assert_eq!(
                blocked, m as i8,
                "module {m} in {s} but station blocked for {blocked}"
            );
        }
    }
    assert!(active <= 1, "{active} movers approaching at once");
}

fn sent_messages(trace: &[TraceEntry]) -> Vec<String> {
    let mut v = vec![];
    for e in trace {
        if let TraceEvent::Transition { sent, .. } = &e.event {
            for s in sent {
                v.push(format!("{}>{}:{}", e.module, s.to, s.message));
            }
        }
    }
    v
}

fn fast_link() -> LinkSpec {
    LinkSpec {
        latency_s: 0.2,
        jitter_s: 0.1,
        ..LinkSpec::default()
    }
}

#[test]
fn nominal_docking_follows_the_handshake() {
    let r = run(
        &["left"],
        fast_link(),
        1,
        &[(1.0, 0, "make_available"), (2.0, 1, "dock")],
        Some(20.0),
        40.0,
    );
    assert_eq!(r.engine.state_of(ModuleId::new(0)), Some("Coord"));
    assert_eq!(r.engine.state_of(ModuleId::new(1)), Some("Coord"));
    assert_eq!(
        sent_messages(&r.trace),
        [
            "left>centre:Request",
            "centre>left:Grant",
            "left>centre:Joining",
            "centre>left:Welcome",
            "left>centre:Joined"
        ]
    );
    // The assemble command targets the granting platform with this mover's berth.
    let cmd = r.trace.iter().find_map(|e| match &e.event {
        TraceEvent::Transition { commands, .. } => {
            commands.iter().find(|c| c.manoeuvre == "assemble").cloned()
        }
        _ => None,
    });
    let cmd = cmd.unwrap();
    assert_eq!(cmd.target.as_deref(), Some("centre"));
    assert_eq!(cmd.offset, Some([-6.0, 0.0, 0.0]));
    insta::assert_ron_snapshot!("nominal_docking", r.trace);
}

#[test]
fn refused_request_returns_the_mover_to_indep() {
    // left is granted first; right asks while the station is blocked for left.
    let r = run(
        &["left", "right"],
        fast_link(),
        2,
        &[
            (1.0, 0, "make_available"),
            (2.0, 1, "dock"),
            (5.0, 2, "dock"),
        ],
        Some(20.0),
        12.0,
    );
    assert_eq!(r.engine.state_of(ModuleId::new(1)), Some("Approach"));
    assert_eq!(r.engine.state_of(ModuleId::new(2)), Some("Indep"));
    let s = sent_messages(&r.trace);
    assert!(s.contains(&"centre>right:Refuse".to_string()), "{s:?}");
    insta::assert_ron_snapshot!("refused_request", r.trace);
}

#[test]
fn time_out_aborts_when_station_never_available() {
    // The station is never made available: it ignores requests (Fig. 6: "a time-out occurs").
    let r = run(
        &["left"],
        fast_link(),
        3,
        &[(2.0, 1, "dock")],
        Some(20.0),
        40.0,
    );
    let s = sent_messages(&r.trace);
    let requests = s.iter().filter(|x| x.ends_with(":Request")).count();
    // One request; its time-out aborts the attempt (the request retries were removed so that
    // the model checker can explore three movers, see docs/model-checking.md).
    assert_eq!(requests, 1, "{s:?}");
    assert!(s.contains(&"left>centre:Abort".to_string()));
    assert!(s.contains(&"centre>left:AbortAck".to_string()));
    assert_eq!(r.engine.state_of(ModuleId::new(1)), Some("Indep"));
    assert_eq!(r.engine.state_of(ModuleId::new(0)), Some("Indep"));
    // Wait -> Abort exactly one wait_t (5 s) after the request (t = 2 + 5 = 7 s).
    let abort_t = r
        .trace
        .iter()
        .find(|e| matches!(&e.event, TraceEvent::Transition { to, .. } if to == "Abort"))
        .map(|e| e.t_s)
        .unwrap();
    assert!((abort_t - 7.0).abs() < 0.05, "{abort_t}");
    insta::assert_ron_snapshot!("time_out_abort", r.trace);
}

#[test]
fn lossy_link_docks_with_retries() {
    let link = LinkSpec {
        loss: 0.3,
        ..fast_link()
    };
    let r = run(
        &["left"],
        link,
        16,
        &[
            (1.0, 0, "make_available"),
            (2.0, 1, "dock"),
            (40.0, 1, "dock"),
            (80.0, 1, "dock"),
        ],
        Some(20.0),
        120.0,
    );
    let dropped = r
        .trace
        .iter()
        .filter(|e| matches!(e.event, TraceEvent::Dropped { .. }))
        .count();
    assert!(dropped > 0, "seed should lose something");
    assert_eq!(r.engine.state_of(ModuleId::new(0)), Some("Coord"));
    assert_eq!(r.engine.state_of(ModuleId::new(1)), Some("Coord"));
    insta::assert_ron_snapshot!("lossy_docking", r.trace);
}

#[test]
fn lossy_runs_never_get_stuck() {
    // Over many seeds at 30 % loss: every run ends docked, or back in Indep with the station
    // not blocked; never stuck half-way (invariants are asserted at every step inside `run`).
    let link = LinkSpec {
        loss: 0.3,
        ..fast_link()
    };
    let mut docked = 0;
    for seed in 0..40 {
        let r = run(
            &["left"],
            link.clone(),
            seed,
            // The operator re-issues `dock` (ignored unless the mover is back in Indep): a
            // failed attempt aborts cleanly and is tried again.
            &[
                (1.0, 0, "make_available"),
                (2.0, 1, "dock"),
                (50.0, 1, "dock"),
                (100.0, 1, "dock"),
            ],
            Some(20.0),
            150.0,
        );
        let (s, m) = (
            r.engine.state_of(ModuleId::new(0)).unwrap(),
            r.engine.state_of(ModuleId::new(1)).unwrap(),
        );
        match (s, m) {
            ("Coord", "Coord") => docked += 1,
            ("AvailableToJoin", "Indep") => {}
            other => panic!("seed {seed}: ended in {other:?}"),
        }
    }
    assert!(docked >= 30, "{docked}/40 docked");
}

/// (sender, receiver) → (messages the sender's transitions sent, receipts the receiver's
/// automaton saw: transitions and ignored events triggered by a receive).
fn sends_and_receipts(trace: &[TraceEntry]) -> BTreeMap<(String, String), (usize, usize)> {
    let mut m: BTreeMap<(String, String), (usize, usize)> = BTreeMap::new();
    for e in trace {
        match &e.event {
            TraceEvent::Transition { sent, trigger, .. } => {
                for s in sent {
                    m.entry((e.module.clone(), s.to.clone())).or_default().0 += 1;
                }
                if let TriggerRecord::Receive { from, .. } = trigger {
                    m.entry((from.clone(), e.module.clone())).or_default().1 += 1;
                }
            }
            TraceEvent::Ignored {
                trigger: TriggerRecord::Receive { from, .. },
                ..
            } => m.entry((from.clone(), e.module.clone())).or_default().1 += 1,
            _ => {}
        }
    }
    m
}

#[test]
fn duplicating_reordering_links_reach_the_automata_as_lossy_fifo_links() {
    // Links that lose, duplicate half the messages and reorder (jitter ≫ the send spacing, no
    // FIFO): the duplicate filter (`NumberedMessage`) discards every second copy and every
    // overtaken message before the automaton sees it, so no automaton sees more receipts
    // from a sender than that sender sent it; the safety invariants hold at every step (checked
    // inside `run`), and the movers still dock.
    let link = LinkSpec {
        loss: 0.1,
        duplication: 0.5,
        latency_s: 0.2,
        jitter_s: 2.0,
        fifo: false,
        ..LinkSpec::default()
    };
    let (mut discarded, mut docked, mut copies) = (0, 0, 0);
    for seed in 0..20 {
        let r = run(
            &["left", "right"],
            link.clone(),
            seed,
            &[
                (1.0, 0, "make_available"),
                (2.0, 1, "dock"),
                (2.0, 2, "dock"),
                (60.0, 1, "dock"),
                (60.0, 2, "dock"),
                (120.0, 1, "dock"),
                (120.0, 2, "dock"),
            ],
            Some(20.0),
            200.0,
        );
        for e in &r.trace {
            match e.event {
                TraceEvent::DuplicateDiscarded { .. } => discarded += 1,
                TraceEvent::Duplicated { .. } => copies += 1,
                _ => {}
            }
        }
        for ((from, to), (sent, seen)) in sends_and_receipts(&r.trace) {
            assert!(
                seen <= sent,
                "seed {seed}: {to} saw {seen} messages from {from}, which sent {sent}"
            );
        }
        if (1..3).all(|m| r.engine.state_of(ModuleId::new(m)) == Some("Coord")) {
            docked += 1;
        }
    }
    assert!(
        copies > 0 && discarded > 0,
        "{copies} copies, {discarded} discarded"
    );
    assert!(docked >= 10, "{docked}/20 runs docked both movers");
}

#[test]
fn the_duplicate_filter_discards_repeats_and_forgets_a_lost_sender() {
    use flotilla::protocol::engine::ProtocolInstance;
    use flotilla::protocol::semantics::WireMessage;
    let sys = std::sync::Arc::new(system(&["left"]));
    let library = builtin_library();
    let mut station = ProtocolInstance::all(&sys, &library).remove(0);
    let abort = sys.messages.iter().position(|m| m == "Abort").unwrap() as u16;
    let numbered = |number| NumberedMessage {
        msg: WireMessage {
            msg: abort,
            payload: 0,
        },
        number,
    };
    let mut out = StepOutput::default();
    let mut trace = vec![];
    let mut discarded = |station: &mut ProtocolInstance, number| {
        trace.clear();
        station.receive(
            1.0,
            ModuleId::new(1),
            numbered(number),
            &mut out,
            &mut trace,
        );
        matches!(
            trace.as_slice(),
            [TraceEntry {
                event: TraceEvent::DuplicateDiscarded { .. },
                ..
            }]
        )
    };
    // a stale Abort in Indep is acknowledged: the automaton sees number 5 ...
    assert!(!discarded(&mut station, 5));
    // ... but not its second copy, nor an older message overtaken by it
    assert!(discarded(&mut station, 5));
    assert!(discarded(&mut station, 3));
    assert!(!discarded(&mut station, 6));
    // declared lost: a restarted sender numbering from 1 again is heard
    station.lost(
        2.0,
        ModuleId::new(1),
        &mut StepOutput::default(),
        &mut vec![],
    );
    assert!(!discarded(&mut station, 1));
}

#[test]
fn the_engine_offers_lost_events_in_the_instances_order() {
    use flotilla::protocol::engine::{InstanceInputs, ProtocolInstance};
    let library = builtin_library();
    let sys = system(&["left"]);
    let mut e = Engine::new(sys.clone(), &library);
    let mut out = StepOutput::default();
    // left asks to dock (its Request is never delivered): Indep -> Wait
    let dock = [(ModuleId::new(1), "dock".to_string())];
    let first = StepInput {
        operator: &dock,
        ..StepInput::default()
    };
    e.step(0.0, &first, &NoConditions, &mut out);
    assert_eq!(e.state_of(ModuleId::new(1)), Some("Wait"));
    // In one step the station is declared lost to left and left is told to dock again: lost
    // modules come before operator commands, so Wait -> Indep on Lost, then Indep -> Wait.
    let lost = [(ModuleId::new(1), ModuleId::new(0))];
    let second = StepInput {
        operator: &dock,
        lost: &lost,
        ..StepInput::default()
    };
    e.step(1.0, &second, &NoConditions, &mut out);
    assert_eq!(e.state_of(ModuleId::new(1)), Some("Wait"));
    let at_1: Vec<_> = e
        .trace()
        .iter()
        .filter(|x| x.t_s == 1.0)
        .map(|x| match &x.event {
            TraceEvent::Transition {
                from, to, trigger, ..
            } => (
                x.module.as_str(),
                from.as_str(),
                to.as_str(),
                trigger.clone(),
            ),
            other => panic!("{other:?}"),
        })
        .collect();
    assert_eq!(
        at_1,
        [
            (
                "left",
                "Wait",
                "Indep",
                TriggerRecord::Lost {
                    from: "centre".into()
                }
            ),
            (
                "left",
                "Indep",
                "Wait",
                TriggerRecord::Operator("dock".into())
            ),
        ]
    );
    // The same inputs through the instance's own step (the onboard stack's call) give the
    // same trace for left.
    let sys = std::sync::Arc::new(sys);
    let mut left = ProtocolInstance::all(&sys, &library).remove(1);
    let mut trace = vec![];
    for (t, lost) in [(0.0, &[][..]), (1.0, &[ModuleId::new(0)][..])] {
        let inputs = InstanceInputs {
            received: std::iter::empty::<(ModuleId, NumberedMessage)>(),
            lost: lost.iter().copied(),
            supervisor: std::iter::empty::<&SupervisorEvent>(),
            operator: ["dock"],
        };
        left.step(t, inputs, |_, _| false, &mut out, &mut trace);
    }
    let engine_left: Vec<_> = e
        .trace()
        .iter()
        .filter(|x| x.module == "left")
        .cloned()
        .collect();
    assert_eq!(trace, engine_left);
    assert_eq!(left.state_name(), "Wait");
}

#[test]
fn two_competing_movers_one_granted_then_the_other() {
    let r = run(
        &["left", "right"],
        fast_link(),
        5,
        &[
            (1.0, 0, "make_available"),
            (2.0, 1, "dock"),
            (2.0, 2, "dock"),
            // whichever was refused asks again (the docked one ignores it)
            (40.0, 1, "dock"),
            (40.0, 2, "dock"),
        ],
        Some(20.0),
        80.0,
    );
    let s = sent_messages(&r.trace);
    // Both asked at the same instant: exactly one grant, one refusal.
    let first_grants: Vec<_> = s
        .iter()
        .take_while(|x| !x.ends_with(":Joining"))
        .filter(|x| x.ends_with(":Grant"))
        .collect();
    assert_eq!(first_grants.len(), 1, "{s:?}");
    assert!(s.iter().any(|x| x.ends_with(":Refuse")), "{s:?}");
    // The refused one asks again later and docks too (the station is available from Coord).
    assert_eq!(r.engine.state_of(ModuleId::new(0)), Some("Coord"));
    assert_eq!(r.engine.state_of(ModuleId::new(1)), Some("Coord"));
    assert_eq!(r.engine.state_of(ModuleId::new(2)), Some("Coord"));
    // Nobody is told Welcome unless the station was blocked for it (checked every step too).
    insta::assert_ron_snapshot!("competing_movers", r.trace);
}

#[test]
fn traces_are_deterministic_and_replayable() {
    let go = || {
        run(
            &["left"],
            LinkSpec {
                loss: 0.3,
                ..fast_link()
            },
            11,
            &[(1.0, 0, "make_available"), (2.0, 1, "dock")],
            Some(20.0),
            120.0,
        )
    };
    let a = flotilla::ronfile::to_string(&go().trace).unwrap();
    let b = flotilla::ronfile::to_string(&go().trace).unwrap();
    assert_eq!(a, b);
    // Replaying the run's triggers (transitions and ignored events) reproduces its transitions.
    let r = go();
    let steps = r
        .trace
        .iter()
        .filter_map(|e| match &e.event {
            TraceEvent::Transition { trigger, .. } | TraceEvent::Ignored { trigger, .. } => {
                Some(flotilla::protocol::engine::ReplayStep {
                    t_s: e.t_s,
                    module: e.module.clone(),
                    trigger: trigger.clone(),
                })
            }
            _ => None,
        })
        .collect();
    let replay = flotilla::protocol::engine::Replay { steps };
    let text = flotilla::ronfile::to_string(&replay).unwrap();
    let back: flotilla::protocol::engine::Replay =
        flotilla::ronfile::from_str(&text, Path::new("replay.ron")).unwrap();
    let re = Engine::replay(system(&["left"]), &back).unwrap();
    let only_moves = |t: &[TraceEntry]| {
        t.iter()
            .filter(|e| {
                !matches!(
                    e.event,
                    TraceEvent::Dropped { .. } | TraceEvent::Duplicated { .. }
                )
            })
            .cloned()
            .collect::<Vec<_>>()
    };
    assert_eq!(only_moves(&re), only_moves(&r.trace));
    let _ = TriggerRecord::Operator(String::new());
}
