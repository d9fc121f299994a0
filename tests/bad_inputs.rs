//! The bad inputs of issue 24, each with its clean error, and nothing written outside the
//! output folder (the symlink and module-name cases run in a temporary folder, removed after).

use std::path::{Path, PathBuf};
use std::process::Command;

struct Tmp(PathBuf);
impl Tmp {
    fn new(tag: &str) -> Tmp {
        let p = std::env::temp_dir().join(format!("flotilla_bad_{tag}_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        Tmp(p)
    }
}
impl Drop for Tmp {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn flotilla_in(dir: &Path, args: &[&str]) -> (i32, String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_flotilla"))
        .current_dir(dir)
        .args(args)
        .output()
        .unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn flotilla(args: &[&str]) -> (i32, String, String) {
    flotilla_in(Path::new(env!("CARGO_MANIFEST_DIR")), args)
}

fn root(p: &str) -> String {
    format!("{}/{p}", env!("CARGO_MANIFEST_DIR"))
}

/// Fig 4 cut to 2 s, with its module renamed to `name`, written into `dir`.
fn short_scenario(dir: &Path, name: &str) -> PathBuf {
    let text = std::fs::read_to_string(root("examples/scenarios/fig4_single_dp.ron"))
        .unwrap()
        .replace("duration_s: 450.0", "duration_s: 2.0")
        .replace("(name: \"m1\"", &format!("(name: {name:?}"));
    let f = dir.join("short.ron");
    std::fs::write(&f, text).unwrap();
    f
}

#[cfg(unix)]
#[test]
fn output_folders_do_not_follow_links() {
    use std::os::unix::fs::symlink;
    let t = Tmp::new("links");
    let scenario = short_scenario(&t.0, "m1");
    let outside = t.0.join("outside.txt");
    std::fs::write(&outside, "keep").unwrap();
    let out = t.0.join("out");
    std::fs::create_dir(&out).unwrap();
    for f in [
        "log.csv",
        "summary.json",
        "trace.ron",
        "replay.html",
        "pose_m1.svg",
    ] {
        symlink(&outside, out.join(f)).unwrap();
    }
    symlink(t.0.join("dangling.json"), out.join("replay.json")).unwrap();
    let (code, _, err) = flotilla(&[
        "run",
        scenario.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--html",
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(std::fs::read_to_string(&outside).unwrap(), "keep");
    assert!(!t.0.join("dangling.json").exists());
    for f in ["log.csv", "summary.json", "replay.json", "replay.html"] {
        let m = std::fs::symlink_metadata(out.join(f)).unwrap();
        assert!(m.file_type().is_file(), "{f} is still a link");
    }
    // `view` replaces replay.html, and reads no link
    let (code, _, err) = flotilla(&["view", out.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    std::fs::remove_file(out.join("replay.json")).unwrap();
    symlink("/dev/zero", out.join("replay.json")).unwrap();
    let (code, _, err) = flotilla(&["view", out.to_str().unwrap()]);
    assert_ne!(code, 0);
    assert!(err.contains("not a regular file"), "{err}");
    assert_eq!(std::fs::read_to_string(&outside).unwrap(), "keep");
    // a campaign's files likewise
    let camp = t.0.join("camp");
    std::fs::create_dir(&camp).unwrap();
    for f in ["runs.csv", "campaign.json", "shard-0-of-2.json"] {
        symlink(&outside, camp.join(f)).unwrap();
    }
    for extra in [&[][..], &["--shard", "0/2"][..]] {
        let mut args = vec![
            "campaign",
            scenario.to_str().unwrap(),
            "--seeds",
            "2",
            "--jobs",
            "1",
            "--out",
            camp.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let (code, _, err) = flotilla(&args);
        assert_eq!(code, 0, "{err}");
    }
    assert_eq!(std::fs::read_to_string(&outside).unwrap(), "keep");
}

#[cfg(unix)]
#[test]
fn view_reads_only_a_bounded_regular_file() {
    let t = Tmp::new("view");
    let f = t.0.join("replay.json");
    // a FIFO would block a plain read for ever
    let ok = Command::new("mkfifo")
        .arg(&f)
        .status()
        .is_ok_and(|s| s.success());
    if ok {
        let (code, _, err) = flotilla(&["view", t.0.to_str().unwrap()]);
        assert_ne!(code, 0);
        assert!(err.contains("not a regular file"), "{err}");
        std::fs::remove_file(&f).unwrap();
    }
    // larger than the bound (sparse: no disk used)
    let file = std::fs::File::create(&f).unwrap();
    file.set_len(flotilla::viewer::MAX_REPLAY_JSON_BYTES + 1)
        .unwrap();
    let (code, _, err) = flotilla(&["view", t.0.to_str().unwrap()]);
    assert_ne!(code, 0);
    assert!(err.contains("at most"), "{err}");
    // a page's data beyond the page bound: a hull of 10^12 m is refused
    std::fs::write(
        &f,
        r#"{"title":"x","kind":"run","modules":[{"name":"m1","length_m":1e12,"beam_m":1.0}],"t":[],"series":[],"berths":[],"manoeuvres":[],"protocol":[],"messages":[],"t_end":1.0,"note":""}"#,
    )
    .unwrap();
    let (code, _, err) = flotilla(&["view", t.0.to_str().unwrap()]);
    assert_ne!(code, 0);
    assert!(err.contains("length_m"), "{err}");
    assert!(!t.0.join("replay.html").exists());
}

#[test]
fn input_files_are_read_only_when_regular_and_bounded() {
    let t = Tmp::new("input");
    let big = t.0.join("big.ron");
    // one byte over the bound (sparse: no disk used): refused before it is read, by every
    // command that reads an input file, naming the file and the size
    std::fs::File::create(&big)
        .unwrap()
        .set_len(flotilla::ronfile::MAX_INPUT_BYTES + 1)
        .unwrap();
    let name = big.to_str().unwrap();
    for args in [
        vec!["run", name],
        vec!["check", name],
        vec!["validate", name],
    ] {
        let (code, _, err) = flotilla(&args);
        assert_ne!(code, 0, "{args:?}");
        assert!(err.contains("big.ron"), "{args:?}: {err}");
        assert!(
            err.contains(&format!("at most {}", flotilla::ronfile::MAX_INPUT_BYTES)),
            "{args:?}: {err}"
        );
    }
    // a FIFO would block a plain read for ever
    let fifo = t.0.join("fifo.ron");
    let made = Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .is_ok_and(|s| s.success());
    if made {
        let (code, _, err) = flotilla(&["run", fifo.to_str().unwrap()]);
        assert_ne!(code, 0);
        assert!(err.contains("not a regular file"), "{err}");
    }
}

#[test]
fn module_names_are_safe_path_components() {
    let t = Tmp::new("names");
    for bad in ["../evil", "a/b", ".hidden", ""] {
        let scenario = short_scenario(&t.0, bad);
        let out = t.0.join("out");
        let (code, _, err) = flotilla(&[
            "run",
            scenario.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_ne!(code, 0, "{bad:?} accepted");
        assert!(err.contains("fleet.modules[0].name"), "{bad:?}: {err}");
        // refused at load: no folder, no file anywhere
        assert!(!out.exists(), "{bad:?}: the output folder was created");
        assert!(!t.0.join("evil").exists() && !t.0.join("pose_evil.svg").exists());
    }
}

#[test]
fn huge_hulls_are_refused_at_load() {
    let t = Tmp::new("hull");
    std::fs::write(
        t.0.join("huge.ron"),
        r#"FroudeScaled(base: "cybership2", length_m: 600.0, name: "huge")"#,
    )
    .unwrap();
    let text = std::fs::read_to_string(short_scenario(&t.0, "m1"))
        .unwrap()
        .replace("Builtin(\"module_6ft\")", "File(\"huge.ron\")");
    std::fs::write(t.0.join("short.ron"), text).unwrap();
    let (code, _, err) = flotilla(&[
        "run",
        t.0.join("short.ron").to_str().unwrap(),
        "--out",
        t.0.join("o").to_str().unwrap(),
    ]);
    assert_ne!(code, 0);
    assert!(err.contains("length_m") && err.contains("500"), "{err}");
}

#[test]
fn check_flags_have_upper_bounds() {
    let cases: &[(&[&str], &str)] = &[
        (&["--threads", "1000000"], "--threads 1000000"),
        (&["--threads", "0"], "--threads 0"),
        (
            &["--replicate", "moving=99999999999"],
            "at most 8 instances",
        ),
        (
            &["--replicate", "moving=2", "--replicate", "moving=3"],
            "twice",
        ),
        (
            &["--bitstate", "40", "--no-recoverability"],
            "--bitstate 40",
        ),
    ];
    for (extra, want) in cases {
        let mut args = vec!["check", "automata/docking"];
        args.extend_from_slice(extra);
        let (code, _, err) = flotilla(&args);
        assert_eq!(code, 2, "{extra:?}: {err}");
        assert!(err.contains(want), "{extra:?}: {err}");
    }
}

#[test]
fn duplicating_at_capacity_one_is_said_to_change_nothing() {
    let (code, _, err) = flotilla(&[
        "check",
        "automata/spread",
        "--duplicating",
        "--no-recoverability",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("changes nothing"), "{err}");
}

#[test]
fn an_undecided_property_has_holds_null() {
    let (code, out, _) = flotilla(&["check", "automata/docking", "--max-states", "200", "--json"]);
    assert_eq!(code, 3);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let props = v["properties"].as_array().unwrap();
    let undecided: Vec<&serde_json::Value> = props
        .iter()
        .filter(|p| p["verdict"] == "inconclusive")
        .collect();
    assert!(!undecided.is_empty());
    assert!(
        undecided.iter().all(|p| p["holds"].is_null()),
        "{undecided:?}"
    );
    assert!(
        props
            .iter()
            .filter(|p| p["verdict"] == "holds")
            .all(|p| p["holds"] == true)
    );
}

#[test]
fn a_scenario_in_an_automata_folder_gets_a_hint() {
    let t = Tmp::new("hint");
    for f in ["leader.ron", "follower.ron"] {
        std::fs::copy(root(&format!("automata/spread/{f}")), t.0.join(f)).unwrap();
    }
    std::fs::copy(
        root("examples/scenarios/spread.ron"),
        t.0.join("spread.ron"),
    )
    .unwrap();
    let (code, _, err) = flotilla(&["validate", t.0.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(err.contains("looks like a scenario file"), "{err}");
    let (code, _, err) = flotilla(&["validate", "automata/nope"]);
    assert_ne!(code, 0);
    assert!(!err.contains(":0:0"), "{err}");
}

#[test]
fn campaign_arguments_are_checked_before_anything_is_written() {
    let t = Tmp::new("campargs");
    let scenario = short_scenario(&t.0, "m1");
    let s = scenario.to_str().unwrap();
    let out = t.0.join("o");
    let o = out.to_str().unwrap();
    for (extra, want) in [
        (&["--jobs", "0"][..], "--jobs 0"),
        (&["--jobs", "100000"][..], "--jobs 100000"),
        (
            &["--first-seed", "18446744073709551615", "--seeds", "2"][..],
            "past the largest seed",
        ),
        (&["--success-state", "Cord"][..], "Cord"),
    ] {
        let mut args = vec!["campaign", s, "--out", o];
        args.extend_from_slice(extra);
        let (code, _, err) = flotilla(&args);
        assert_ne!(code, 0, "{extra:?}");
        assert!(err.contains(want), "{extra:?}: {err}");
        assert!(!out.exists(), "{extra:?} left {o} behind");
    }
    // a misspelt state of a protocol scenario names the states there are
    let (code, _, err) = flotilla(&[
        "campaign",
        &root("examples/scenarios/spread.ron"),
        "--success-state",
        "Cleared",
        "--out",
        o,
    ]);
    assert_ne!(code, 0);
    assert!(err.contains("Clear") && err.contains("Committed"), "{err}");
}

#[test]
fn campaign_merge_finds_its_scenario_creates_out_and_refuses_tampering() {
    let t = Tmp::new("merge");
    let scenario = short_scenario(&t.0, "m1");
    let sh = t.0.join("shards");
    for i in ["0/2", "1/2"] {
        let (code, _, err) = flotilla_in(
            &t.0,
            &[
                "campaign",
                "short.ron",
                "--seeds",
                "2",
                "--jobs",
                "1",
                "--shard",
                i,
                "--out",
                "shards",
            ],
        );
        assert_eq!(code, 0, "{err}");
    }
    let _ = scenario;
    let s0 = sh.join("shard-0-of-2.json");
    let s1 = sh.join("shard-1-of-2.json");
    // from another folder, into an --out that does not exist yet
    let elsewhere = Tmp::new("merge_cwd");
    let merged = t.0.join("merged/deeper");
    let (code, _, err) = flotilla_in(
        &elsewhere.0,
        &[
            "campaign",
            "merge",
            s0.to_str().unwrap(),
            s1.to_str().unwrap(),
            "--out",
            merged.to_str().unwrap(),
        ],
    );
    assert_eq!(code, 0, "{err}");
    assert!(merged.join("campaign.json").is_file());
    // a tampered figure is refused
    let text = std::fs::read_to_string(&s1).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["records"][0]["peak_force_n"] = serde_json::json!(1e308);
    std::fs::write(&s1, serde_json::to_string(&v).unwrap()).unwrap();
    let (code, _, err) = flotilla_in(
        &t.0,
        &[
            "campaign",
            "merge",
            s0.to_str().unwrap(),
            s1.to_str().unwrap(),
        ],
    );
    assert_ne!(code, 0);
    assert!(err.contains("peak_force_n"), "{err}");
    // a changed scenario is refused
    std::fs::write(&s1, text).unwrap();
    let changed = std::fs::read_to_string(&scenario).unwrap() + "\n// changed\n";
    std::fs::write(&scenario, changed).unwrap();
    let (code, _, err) = flotilla_in(
        &t.0,
        &[
            "campaign",
            "merge",
            s0.to_str().unwrap(),
            s1.to_str().unwrap(),
        ],
    );
    assert_ne!(code, 0);
    assert!(err.contains("has changed"), "{err}");
}

#[test]
fn semantic_scenario_errors_name_the_field_with_its_position() {
    let t = Tmp::new("semantic");
    // the short scenario with `from` replaced by `to`: `run` must fail naming `short.ron`, the
    // line holding `marker`, and each of `names`
    let fails_at = |from: &str, to: &str, marker: &str, names: &[&str]| {
        let text = std::fs::read_to_string(short_scenario(&t.0, "m1"))
            .unwrap()
            .replace(from, to);
        assert!(text.contains(marker), "the edit did not apply: {from}");
        std::fs::write(t.0.join("short.ron"), &text).unwrap();
        let (code, _, err) = flotilla(&[
            "run",
            t.0.join("short.ron").to_str().unwrap(),
            "--out",
            t.0.join("o").to_str().unwrap(),
        ]);
        assert_ne!(code, 0);
        let line = text.lines().position(|l| l.contains(marker)).unwrap() + 1;
        assert!(err.contains(&format!("short.ron:{line}:")), "{err}");
        for n in names {
            assert!(err.contains(n), "{n} not in: {err}");
        }
    };
    // an event for a module the fleet does not have
    fails_at(
        "events: [],",
        "events: [\n        (at_s: 1.0, module: \"m9\", action: Operator(\"go\")),\n    ],",
        "\"m9\"",
        &["events[0].module", "m9"],
    );
    // a vessel file that does not exist: the scenario, the field's line and the file are named
    fails_at(
        "vessel: Builtin(\"module_6ft\"),",
        "vessel: File(\"no_such_vessel.ron\"),",
        "no_such_vessel",
        &["vessel", "no_such_vessel.ron"],
    );
}

#[test]
fn a_peer_slot_typo_is_reported_as_the_unknown_slot() {
    let t = Tmp::new("staton");
    let text = std::fs::read_to_string(root("examples/scenarios/fig9_docking.ron"))
        .unwrap()
        .replacen(
            "peers: {\"station\": \"m2\"}",
            "peers: {\"staton\": \"m2\"}",
            1,
        );
    let f = t.0.join("typo.ron");
    std::fs::write(&f, &text).unwrap();
    let (code, _, err) = flotilla(&[
        "run",
        f.to_str().unwrap(),
        "--out",
        t.0.join("o").to_str().unwrap(),
    ]);
    assert_ne!(code, 0);
    assert!(
        err.contains("peer slot `staton`") && err.contains("declares no such peer"),
        "{err}"
    );
    assert!(err.contains("its peer slots: station"), "{err}");
}
