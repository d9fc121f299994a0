//! The replay viewer in a real browser: headless Chromium (Debian's `chromium`; `.ci/run`
//! installs it) loads `replay.html` of the Fig 9 run and of a model-checking counterexample.
//! Asserts: no script error, the page finished (`data-ready`), the expected modules, states and
//! message count in the DOM, and a top view that is drawn and differs between two instants
//! (the hulls moved). Screenshots land in `target/viewer-screenshots/` for a human to look at.
//! Every browser run is bounded (30 s) and killed on time-out; the temporary folder is removed.

#![cfg(feature = "viewer")]

use flotilla::sim::{LoadedScenario, Simulation};
use flotilla::verify::{CheckOptions, run_check};
use flotilla::viewer::{self, ReplayData, RunExtras};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn chromium() -> Option<PathBuf> {
    for c in ["chromium", "chromium-browser", "google-chrome"] {
        for dir in std::env::var("PATH").unwrap_or_default().split(':') {
            let p = Path::new(dir).join(c);
            if p.is_file() {
                return Some(p);
            }
        }
    }
    None
}

/// Run Chromium headless with `args` on `url`; (stdout, stderr). Killed after 30 s.
fn browse(bin: &Path, profile: &Path, args: &[String], url: &str) -> (String, String) {
    let out = profile.join("out.txt");
    let err = profile.join("err.txt");
    let mut child = Command::new(bin)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--hide-scrollbars",
            "--no-first-run",
            "--disable-extensions",
            "--enable-logging=stderr",
            "--v=0",
            "--window-size=1480,1000",
        ])
        .arg(format!(
            "--user-data-dir={}",
            profile.join("profile").display()
        ))
        .args(args)
        .arg(url)
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&out).unwrap())
        .stderr(std::fs::File::create(&err).unwrap())
        .spawn()
        .expect("start chromium");
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        if child.try_wait().expect("wait").is_some() {
            break;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("chromium did not finish within 30 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    (
        std::fs::read_to_string(out).unwrap_or_default(),
        std::fs::read_to_string(err).unwrap_or_default(),
    )
}

fn attr(dom: &str, name: &str) -> Option<String> {
    let key = format!("{name}=\"");
    let i = dom.find(&key)? + key.len();
    Some(dom[i..].split('"').next()?.to_string())
}

struct Tmp(PathBuf);
impl Drop for Tmp {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// DOM after load at `t` and a screenshot.
fn load(bin: &Path, tmp: &Path, page: &Path, t: f64, shot: &Path) -> String {
    let url = format!("file://{}#t={t}", page.display());
    let (dom, err) = browse(bin, tmp, &["--dump-dom".to_string()], &url);
    assert!(
        !err.contains("Uncaught") && !err.contains(":ERROR:CONSOLE"),
        "console errors: {err}"
    );
    assert_eq!(attr(&dom, "data-errors"), None, "script errors");
    assert_eq!(
        attr(&dom, "data-ready").as_deref(),
        Some("1"),
        "page did not finish"
    );
    let (_, err) = browse(
        bin,
        tmp,
        &[format!("--screenshot={}", shot.display())],
        &url,
    );
    assert!(!err.contains("Uncaught"), "console errors: {err}");
    let size = std::fs::metadata(shot).map(|m| m.len()).unwrap_or(0);
    assert!(
        size > 20_000,
        "screenshot {} is {size} bytes",
        shot.display()
    );
    dom
}

#[test]
fn replay_pages_load_in_headless_chromium() {
    let Some(bin) = chromium() else {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must install chromium (.ci/run does)"
        );
        eprintln!("SKIPPED: no chromium on PATH (apt-get install chromium)");
        return;
    };
    let tmp = Tmp(std::env::temp_dir().join(format!("flotilla-viewer-{}", std::process::id())));
    std::fs::create_dir_all(&tmp.0).unwrap();
    let shots = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/viewer-screenshots");
    std::fs::create_dir_all(&shots).unwrap();

    // Fig 9 in closed loop.
    let loaded = LoadedScenario::load(Path::new("examples/scenarios/fig9_docking.ron")).unwrap();
    let sim = Simulation::new(loaded).unwrap();
    let extras = RunExtras::of(&sim);
    let out = sim.run(|_| {}).unwrap();
    let data = ReplayData::from_run(&out, &extras);
    let page = viewer::html(&data);
    assert_eq!(
        page,
        viewer::html(&ReplayData::from_run(&out, &extras)),
        "deterministic"
    );
    assert!(
        !page.contains("src=\"http") && !page.contains("href=\"http"),
        "no network"
    );
    let f9 = tmp.0.join("fig9.html");
    std::fs::write(&f9, &page).unwrap();
    let n_msgs = data.messages.len();
    assert!(n_msgs >= 10, "{n_msgs} messages");
    let mut hashes = vec![];
    for t in [20.0, 150.0, 300.0] {
        let dom = load(&bin, &tmp.0, &f9, t, &shots.join(format!("fig9_t{t}.png")));
        assert_eq!(attr(&dom, "data-modules").as_deref(), Some("m1,m2,m3"));
        assert_eq!(attr(&dom, "data-messages"), Some(n_msgs.to_string()));
        assert_eq!(dom.matches("class=\"msg\"").count(), n_msgs);
        for s in [
            "Coord",
            "WaitingToJoin",
            "Approach",
            "coordinated_dp",
            "assemble",
        ] {
            assert!(dom.contains(s), "state {s} missing");
        }
        let ink: usize = attr(&dom, "data-top-ink").unwrap().parse().unwrap();
        assert!(
            ink > 5_000,
            "top view nearly blank at t = {t}: {ink} pixels drawn"
        );
        hashes.push(attr(&dom, "data-top-hash").unwrap());
    }
    assert_ne!(
        hashes[0], hashes[1],
        "the top view did not change (hulls did not move)"
    );

    // A protocol whose every turn is refused (issue 24): the refusals are marked on the
    // manoeuvre lanes and listed with the states.
    let loaded = LoadedScenario::load(Path::new("tests/scenarios/turn_refused.ron")).unwrap();
    let sim = Simulation::new(loaded).unwrap();
    let extras = RunExtras::of(&sim);
    let out = sim.run(|_| {}).unwrap();
    let data = ReplayData::from_run(&out, &extras);
    assert_eq!(data.refusals.len(), 2);
    let tr = tmp.0.join("turn_refused.html");
    std::fs::write(&tr, viewer::html(&data)).unwrap();
    let dom = load(&bin, &tmp.0, &tr, 20.0, &shots.join("turn_refused.png"));
    assert_eq!(attr(&dom, "data-refusals").as_deref(), Some("2"));
    assert_eq!(
        dom.matches("refused: rotate_into_wind at 16.1").count(),
        2,
        "each follower's refusal listed"
    );
    assert!(dom.contains("dp -&gt; rotate_into_wind") || dom.contains("dp -> rotate_into_wind"));

    // Names that look like markup stay text: a module named `<!--<script>` (issue 24).
    let mut odd = data.clone();
    odd.modules[0].name = "<!--<script>".into();
    let pg = tmp.0.join("odd.html");
    std::fs::write(&pg, viewer::html(&odd)).unwrap();
    let dom = load(&bin, &tmp.0, &pg, 1.0, &shots.join("odd_names.png"));
    assert!(
        attr(&dom, "data-modules").is_some_and(|m| m.contains("script")),
        "the page's script ran"
    );

    // A counterexample: the stationary automaton without its block.
    let report = run_check(
        &CheckOptions {
            paths: vec![
                "tests/automata/no_block_stationary.ron".into(),
                "automata/docking/moving.ron".into(),
                "automata/docking/properties.ron".into(),
            ],
            movers: 2,
            ..CheckOptions::default()
        },
        &mut |_| {},
    )
    .unwrap();
    assert!(!report.all_hold());
    let cx = tmp.0.join("cex.html");
    std::fs::write(&cx, viewer::check_html(&report)).unwrap();
    let dom = load(&bin, &tmp.0, &cx, 3.0, &shots.join("counterexample.png"));
    assert_eq!(
        attr(&dom, "data-modules").as_deref(),
        Some("stationary,moving1,moving2")
    );
    // Two requests, two grants: both movers are let in.
    assert_eq!(attr(&dom, "data-messages").as_deref(), Some("4"));
    assert!(dom.contains("counterexample: exclusive_docking"));
    assert_eq!(dom.matches("data-name=\"Grant\"").count(), 2);
}
