//! The generic command line: `validate` by kind (properties against the automata's names, with
//! spans), `check --replicate ROLE=K`, `dot` on a folder, `Dir(..)` automata in scenarios.

use std::path::Path;
use std::process::Command;

fn flotilla(args: &[&str]) -> (i32, String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_flotilla"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("NO_COLOR", "1")
        .output()
        .unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into(),
        String::from_utf8_lossy(&o.stderr).into(),
    )
}

#[test]
fn validate_reads_each_file_by_its_kind() {
    for dir in [
        "automata/docking",
        "automata/separation",
        "examples/tutorial/v3",
    ] {
        let (code, out, err) = flotilla(&["validate", dir]);
        assert_eq!(code, 0, "{dir}: {out}{err}");
        // warnings: a `coordinated_dp` command whose refusal (its pre-condition) the entered
        // state ignores (issue 24)
        assert!(out.contains("3 file(s): 0 error(s), "), "{out}");
        assert!(
            err.contains("ignores a refusal") || out.contains(" 0 warning(s)"),
            "{err}"
        );
    }
}

#[test]
fn unknown_names_in_properties_are_errors_with_a_span() {
    use flotilla::protocol::validate::validate_str;
    use flotilla::verify::validate::validate_properties_str;
    let m = flotilla::protocol::validate::default_manoeuvres();
    let load = |f: &str| {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join(f);
        let (c, r) = validate_str(&std::fs::read_to_string(&p).unwrap(), &p, &m);
        assert!(r.is_ok());
        c.unwrap().1
    };
    let automata = [
        load("automata/docking/stationary.ron"),
        load("automata/docking/moving.ron"),
    ];
    let good = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("automata/docking/properties.ron"),
    )
    .unwrap();
    assert!(validate_properties_str(&good, Path::new("p.ron"), &automata).is_ok());
    for (from, to, message) in [
        (
            r#"ForEach(var: "m", role: "moving""#,
            r#"ForEach(var: "m", role: "mover""#,
            "unknown role `mover`",
        ),
        (
            r#"Reachable(InState(who: "m", states: ["Coord"]))"#,
            r#"Reachable(InState(who: "m", states: ["Cord"]))"#,
            "has no state `Cord`",
        ),
        (
            r#"var: "blocked_for""#,
            r#"var: "blocked""#,
            "has no variable `blocked`",
        ),
        (
            r#"slot: "station", peer: "s""#,
            r#"slot: "berth", peer: "s""#,
            "no peer slot `berth`",
        ),
    ] {
        assert!(good.contains(from), "{from}");
        let bad = good.replacen(from, to, 1);
        let r = validate_properties_str(&bad, Path::new("p.ron"), &automata);
        assert_eq!(r.errors.len(), 1, "{message}: {:?}", r.errors);
        let e = &r.errors[0];
        assert!(e.message.contains(message), "{}", e.message);
        // The span covers the offending name.
        let name = message.split('`').nth(1).unwrap();
        let at = e.span.offset();
        assert_eq!(&bad[at..at + e.span.len()], name, "{}", e);
        assert!(e.line > 1);
    }
    // And through the command line, with exit status 1.
    let dir = std::env::temp_dir().join(format!("flotilla-val-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for f in ["stationary.ron", "moving.ron"] {
        std::fs::copy(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("automata/docking")
                .join(f),
            dir.join(f),
        )
        .unwrap();
    }
    std::fs::write(
        dir.join("properties.ron"),
        good.replacen("\"Coord\"", "\"Cord\"", 1),
    )
    .unwrap();
    let (code, out, err) = flotilla(&["validate", dir.to_str().unwrap()]);
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(code, 1, "{out}{err}");
    assert!(err.contains("has no state `Cord`"), "{err}");
    assert!(out.contains("3 file(s): 1 error(s)"), "{out}");
}

#[test]
fn replicate_any_role_and_movers_as_shorthand() {
    let (code, out, _) = flotilla(&["check", "automata/docking", "--movers", "2"]);
    assert_eq!(code, 0);
    let (code2, out2, _) = flotilla(&["check", "automata/docking", "--replicate", "moving=2"]);
    assert_eq!(code2, 0);
    let states = |o: &str| {
        o.lines()
            .find(|l| l.starts_with("states:"))
            .unwrap()
            .to_string()
    };
    assert_eq!(states(&out), states(&out2));
    let (code, out, _) = flotilla(&["check", "examples/tutorial/v3", "--replicate", "leader=2"]);
    assert_eq!(code, 0, "{out}");
    assert!(
        out.contains(
            "instances: follower: couple_follower, leader1: couple_leader, leader2: couple_leader"
        ),
        "{out}"
    );
    let (code, _, err) = flotilla(&["check", "automata/docking", "--replicate", "mover=2"]);
    assert_eq!(code, 2);
    assert!(err.contains("unknown role `mover`"), "{err}");
    let (code, _, err) = flotilla(&["check", "automata/docking", "--replicate", "moving"]);
    assert_eq!(code, 2, "clap usage error");
    assert!(err.contains("expected ROLE=K"), "{err}");
}

#[test]
fn dot_of_a_folder_prints_every_automaton_and_nothing_on_failure() {
    let (code, out, err) = flotilla(&["dot", "automata/docking"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(out.matches("digraph").count(), 2, "{out}");
    let (code, out, _) = flotilla(&[
        "dot",
        "automata/docking",
        "tests/automata/does_not_exist.ron",
    ]);
    assert_ne!(code, 0);
    assert!(out.is_empty(), "partial output: {out}");
}

#[test]
fn run_html_and_view_write_the_same_self_contained_page_every_time() {
    let out = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/cli-view-test");
    let o = out.to_str().unwrap();
    let (code, _, err) = flotilla(&["run", "examples/tutorial/couple.ron", "--out", o, "--html"]);
    assert_eq!(code, 0, "{err}");
    let first = std::fs::read(out.join("replay.html")).unwrap();
    std::fs::remove_file(out.join("replay.html")).unwrap();
    let (code, stdout, err) = flotilla(&["view", o]);
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains("replay.html"), "{stdout}");
    assert_eq!(
        first,
        std::fs::read(out.join("replay.html")).unwrap(),
        "view = run --html"
    );
    let (code, _, _) = flotilla(&["run", "examples/tutorial/couple.ron", "--out", o, "--html"]);
    assert_eq!(code, 0);
    assert_eq!(
        first,
        std::fs::read(out.join("replay.html")).unwrap(),
        "byte-identical"
    );
    let page = String::from_utf8(first).unwrap();
    for banned in ["src=\"http", "href=\"http", "<link", "import("] {
        assert!(!page.contains(banned), "external resource: {banned}");
    }
    let (code, _, err) = flotilla(&["view", "target/no-such-run"]);
    assert_eq!(code, 1);
    assert!(err.contains("replay.json"), "{err}");
}

/// `check --duplicate-filter` (issue 14): refused without `--duplicating` (a usage error,
/// exit status 2, naming the missing flag); with it, the report and the JSON say the filter
/// was on.
#[test]
fn check_duplicate_filter_needs_duplicating_and_is_reported() {
    let (code, out, err) = flotilla(&[
        "check",
        "automata/docking",
        "--movers",
        "1",
        "--lossy",
        "--duplicate-filter",
    ]);
    assert_eq!(code, 2, "{out}{err}");
    assert!(err.contains("--duplicating"), "{err}");
    let args = [
        "check",
        "automata/docking",
        "--movers",
        "1",
        "--capacity",
        "2",
        "--lossy",
        "--duplicating",
        "--duplicate-filter",
        "--threads",
        "1",
    ];
    let (code, out, err) = flotilla(&args);
    assert_eq!(code, 0, "{out}{err}");
    assert!(
        out.contains("duplicate filter (--duplicate-filter): on"),
        "{out}"
    );
    let (code, out, err) = flotilla(&[&args[..], &["--json"]].concat());
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("\"duplicate_filter\": true"), "{out}");
}
