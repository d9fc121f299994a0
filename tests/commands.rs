//! The supervisor's transition table, known to `validate` and `check` (issue 24): a protocol
//! that commands a manoeuvre the table refuses is reported by both, and its run shows the
//! refusals; the shipped protocols command nothing the table refuses.

use flotilla::sim::LoadedScenario;
use flotilla::verify::{CheckOptions, PropertyKind, Verdict, run_check};
use std::path::Path;
use std::process::Command;

fn flotilla(args: &[&str]) -> (i32, String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_flotilla"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(args)
        .output()
        .unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn commands_accepted(opts: &CheckOptions) -> flotilla::verify::PropertyResult {
    let r = run_check(opts, &mut |_| {}).unwrap();
    r.properties
        .into_iter()
        .find(|p| p.name == "commands_accepted")
        .expect("the built-in is always reported")
}

#[test]
fn validate_warns_of_a_command_the_table_always_refuses() {
    let (code, out, err) = flotilla(&["validate", "tests/automata/turn_refused"]);
    assert_eq!(code, 0, "warnings only: {out}{err}");
    // (miette wraps the message to the terminal's width: words, not the whole sentence)
    assert!(
        err.contains("always") && err.contains("rotate_into_wind") && err.contains("`dp`"),
        "{err}"
    );
    assert!(
        err.contains("turn_refused/follower.ron:"),
        "names the file: {err}"
    );
}

#[test]
fn check_finds_the_refused_command_with_a_counterexample() {
    let p = commands_accepted(&CheckOptions {
        paths: vec!["tests/automata/turn_refused".into()],
        movers: 2,
        ..CheckOptions::default()
    });
    assert_eq!(p.kind, PropertyKind::CommandsAccepted);
    assert_eq!(p.verdict, Verdict::Violated, "{}", p.message);
    assert!(p.message.contains("rotate_into_wind"), "{}", p.message);
    let cex = p.counterexample.expect("a counterexample");
    // the shortest path: the operator's spread, the proposal's time-out, the Commit received
    let last = cex.steps.last().unwrap();
    assert!(last.module.starts_with("follower"), "{last:?}");
    assert_eq!(last.to, "Turning");
    assert!(cex.steps.len() <= 4, "{} steps", cex.steps.len());
    // the CLI: exit 1, the property named, JSON with holds false
    let (code, out, _) = flotilla(&["check", "tests/automata/turn_refused", "--json"]);
    assert_eq!(code, 1);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let ca = v["properties"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "commands_accepted")
        .unwrap();
    assert_eq!(ca["holds"], false);
    assert_eq!(ca["kind"], "commands_accepted");
}

#[test]
fn the_shipped_protocols_command_nothing_the_table_refuses() {
    for (paths, replicate) in [
        (vec!["automata/docking"], vec![]),
        (vec!["automata/separation"], vec![]),
        (vec!["automata/spread"], vec![("follower".to_string(), 2)]),
    ] {
        let p = commands_accepted(&CheckOptions {
            paths: paths.iter().map(Into::into).collect(),
            movers: 2,
            replicate,
            ..CheckOptions::default()
        });
        assert_eq!(p.verdict, Verdict::Holds, "{paths:?}: {}", p.message);
    }
}

#[test]
fn the_initial_manoeuvre_matters() {
    // from `off` the turn is refused too, and the counterexample says from what
    let p = commands_accepted(&CheckOptions {
        paths: vec!["tests/automata/turn_refused".into()],
        initial_manoeuvre: Some("off".into()),
        ..CheckOptions::default()
    });
    assert_eq!(p.verdict, Verdict::Violated, "{}", p.message);
    assert!(p.message.contains("while `off` runs"), "{}", p.message);
    let (code, _, err) = flotilla(&[
        "check",
        "tests/automata/turn_refused",
        "--initial-manoeuvre",
        "turn",
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("initial manoeuvre `turn`"), "{err}");
}

#[test]
fn a_run_prints_its_refusals() {
    let dir = std::env::temp_dir().join(format!("flotilla_refusals_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (code, out, err) = flotilla(&[
        "run",
        "tests/scenarios/turn_refused.ron",
        "--out",
        dir.to_str().unwrap(),
    ]);
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("refused commands: 2"), "{out}");
    assert!(
        out.contains("f1 at ")
            && out.contains("rotate_into_wind refused: transition dp -> rotate_into_wind"),
        "{out}"
    );
    // the viewer's data marks them
    let l = LoadedScenario::load(Path::new("tests/scenarios/turn_refused.ron")).unwrap();
    let sim = flotilla::sim::Simulation::new(l).unwrap();
    let extras = flotilla::viewer::RunExtras::of(&sim);
    let o = sim.run(|_| {}).unwrap();
    let d = flotilla::viewer::ReplayData::from_run(&o, &extras);
    assert_eq!(d.refusals.len(), 2, "{:?}", d.refusals);
    assert!(d.refusals.iter().all(|r| r.manoeuvre == "rotate_into_wind"));
}
