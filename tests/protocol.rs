//! Protocol automata: validation of shipped and broken files, engine runs over the network.

use flotilla::protocol::validate::{default_manoeuvres, validate_file, validate_files, validate_str};
use std::path::Path;

const STATIONARY: &str = "automata/docking/stationary.ron";
const MOVING: &str = "automata/docking/moving.ron";

#[test]
fn shipped_automata_validate_cleanly() {
    let r = validate_files(&[STATIONARY, MOVING]);
    for f in r.errors.iter().chain(&r.warnings) {
        eprintln!("{f}");
    }
    assert!(r.errors.is_empty(), "{} errors", r.errors.len());
    assert!(r.warnings.is_empty(), "{} warnings", r.warnings.len());
    assert_eq!(r.exit_code(), 0);
    let (c, _) = validate_file(Path::new(MOVING), &default_manoeuvres());
    let (_, c) = c.unwrap();
    assert_eq!(c.states, ["Indep", "Wait", "Approach", "Join", "Coord", "Abort"]);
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

fn check(text: &str) -> flotilla::protocol::validate::Report {
    validate_str(text, Path::new("bad.ron"), &default_manoeuvres()).1
}

#[test]
fn base_file_is_clean() {
    let r = check(BASE);
    assert!(r.errors.is_empty() && r.warnings.is_empty(), "{:?}", r.errors);
}

/// Replace `from` by `to` in BASE, validate, and return (message, line) of the first error.
fn first_error(from: &str, to: &str) -> (String, usize) {
    assert!(BASE.contains(from), "{from}");
    let r = check(&BASE.replacen(from, to, 1));
    let f = r.errors.first().unwrap_or_else(|| panic!("no error for {to}"));
    (f.message.clone(), f.line)
}

#[test]
fn validator_names_the_bad_item_and_line() {
    let cases: [(&str, &str, &str, usize); 9] = [
        (r#"to: "B"),"#, r#"to: "Nowhere"),"#, "unknown state `Nowhere`", 12),
        (r#"message: "Ping""#, r#"message: "Pang""#, "unknown message `Pang`", 11),
        (r#"Timeout("tm")"#, r#"Timeout("tx")"#, "unknown timer `tx`", 13),
        (r#"Var("v")"#, r#"Var("w")"#, "unknown variable `w`", 11),
        (r#"Peer("p")"#, r#"Peer("q")"#, "unknown peer `q`", 11),
        (r#"manoeuvre: "dp""#, r#"manoeuvre: "dance""#, "unknown manoeuvre `dance`", 13),
        (r#"states: ["A", "B"]"#, r#"states: ["A", "B", "A"]"#, "duplicate name `A`", 8),
        (r#"initial: "A""#, r#"initial: "Z""#, "unknown initial state `Z`", 9),
        (r#"to: Sender)"#, r#"to: Sender, payload: Int(1))"#, "carries no payload", 12),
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
    assert!(f.message.contains("invalid automaton file"), "{}", f.message);
    assert_eq!(f.line, 10, "{}", f.message);
    let r = check(&BASE.replacen("initial:", "inital:", 1));
    assert!(r.errors[0].message.contains("inital"), "{} {}:{}", r.errors[0].message, r.errors[0].line, r.errors[0].col);
    // The first `initial:` is the variable's, on line 6.
    assert_eq!(r.errors[0].line, 6, "{}", r.errors[0].message);
}

#[test]
fn overlapping_transitions_are_errors_exclusive_guards_are_not() {
    let extra = r#"        (from: "A", on: Receive(message: "Ping", from: Role("r")), do: [], to: "A"),
    ],"#;
    let r = check(&BASE.replacen("    ],", extra, 1));
    assert_eq!(r.errors.len(), 1, "{:?}", r.errors);
    assert!(r.errors[0].message.contains("can both fire"), "{}", r.errors[0].message);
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
