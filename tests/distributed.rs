//! Each vessel its own process over zenoh: `flotilla fleet` (world + one node per module) against
//! `flotilla run`, a killed vessel, lossy docking, bad wire input. Real processes on 127.0.0.1
//! only; every child is killed when its guard drops and every wait is bounded.
#![cfg(feature = "zenoh")]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use flotilla::distributed::wire::{self, Body, Channel, Envelope, MeasMsg, SCHEMA_VERSION, Sender};
use flotilla::protocol::engine::{TraceEntry, TraceEvent, TriggerRecord};
use zenoh::Wait;

/// Hull length 1.83 m plus 5 cm (as tests/fig9_docking.rs).
const SAFETY_M: f64 = 1.83 + 0.05;

fn exe() -> &'static str {
    env!("CARGO_BIN_EXE_flotilla")
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn tmp(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("distributed")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A child process killed on drop; its stderr lines come through a channel (and are echoed).
struct Proc {
    child: Child,
    lines: mpsc::Receiver<String>,
}

impl Proc {
    fn spawn(args: &[&str]) -> Proc {
        let mut child = Command::new(exe())
            .args(args)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn flotilla");
        let err = child.stderr.take().unwrap();
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for l in BufReader::new(err).lines().map_while(Result::ok) {
                eprintln!("  | {l}");
                if tx.send(l).is_err() {
                    break;
                }
            }
        });
        Proc { child, lines }
    }

    /// Wait for a stderr line containing `pat`, at most `limit`; returns the line.
    fn wait_line(&self, pat: &str, limit: Duration, seen: &mut Vec<String>) -> Option<String> {
        let end = Instant::now() + limit;
        while let Some(left) = end.checked_duration_since(Instant::now()) {
            match self.lines.recv_timeout(left) {
                Ok(l) => {
                    seen.push(l.clone());
                    if l.contains(pat) {
                        return Some(l);
                    }
                }
                Err(mpsc::RecvTimeoutError::Timeout) => return None,
                Err(mpsc::RecvTimeoutError::Disconnected) => return None,
            }
        }
        None
    }

    /// Wait for exit at most `limit`; kill on time-out (and fail).
    fn finish(mut self, limit: Duration, seen: &mut Vec<String>) -> std::process::ExitStatus {
        let end = Instant::now() + limit;
        loop {
            while let Ok(l) = self.lines.try_recv() {
                seen.push(l);
            }
            if let Some(st) = self.child.try_wait().unwrap() {
                // the reader thread drains what is left
                std::thread::sleep(Duration::from_millis(50));
                while let Ok(l) = self.lines.try_recv() {
                    seen.push(l);
                }
                return st;
            }
            assert!(
                Instant::now() < end,
                "process did not finish within {limit:?}"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        // SIGINT first: the fleet forwards it to its children
        let _ = Command::new("kill")
            .args(["-INT", &self.child.id().to_string()])
            .status();
        let end = Instant::now() + Duration::from_secs(5);
        while Instant::now() < end {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn run_sim(scenario: &Path, out: &Path) {
    let st = Command::new(exe())
        .arg("run")
        .arg(scenario)
        .arg("--out")
        .arg(out)
        .arg("--json")
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success());
}

fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn summary(out: &Path) -> serde_json::Value {
    serde_json::from_slice(&read(&out.join("summary.json"))).unwrap()
}

fn assert_same(a: &Path, b: &Path, file: &str) {
    let (x, y) = (read(&a.join(file)), read(&b.join(file)));
    if x != y {
        let first = x
            .split(|&c| c == b'\n')
            .zip(y.split(|&c| c == b'\n'))
            .position(|(p, q)| p != q);
        panic!(
            "{file} differs ({} vs {} bytes), first differing line {first:?}",
            x.len(),
            y.len()
        );
    }
}

/// The world's endpoint from the fleet's "world pid N on tcp/..." line.
fn world_endpoint(line: &str) -> String {
    line.rsplit(' ').next().unwrap().to_string()
}

/// Publish garbage, a wrong schema version, a wrong fleet and misaddressed payloads on every
/// key of every module, `rounds` times.
fn inject_bad_input(endpoint: &str, fleet: &str, modules: &[&str], rounds: usize) -> usize {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").unwrap();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    c.insert_json5("connect/endpoints", &format!("[{endpoint:?}]"))
        .unwrap();
    let session = zenoh::open(c).wait().unwrap();
    let meas = Body::Meas(MeasMsg {
        tick: 3,
        measurement: Default::default(),
        tau: Default::default(),
        thrusters: vec![],
        expect: vec![0; modules.len()],
    });
    let env = |version, fleet: &str, from, body: &Body| {
        wire::encode(&Envelope {
            version,
            fleet: fleet.into(),
            from,
            sent_wall_ns: 0,
            body: body.clone(),
        })
        .unwrap()
    };
    let payloads: Vec<Vec<u8>> = vec![
        vec![],
        vec![0xff; 40],
        b"not postcard at all".to_vec(),
        env(SCHEMA_VERSION + 1, fleet, Sender::World, &meas),
        env(SCHEMA_VERSION, "intruder", Sender::World, &meas),
        // right version and fleet, wrong sender for the key it comes on
        env(SCHEMA_VERSION, fleet, Sender::Operator, &meas),
        env(SCHEMA_VERSION, fleet, Sender::World, &Body::Ready),
    ];
    let mut pubs = Vec::new();
    for m in modules {
        for ch in Channel::ALL {
            pubs.push(
                session
                    .declare_publisher(wire::key(fleet, m, ch))
                    .wait()
                    .unwrap(),
            );
        }
    }
    // wait (bounded) until the processes' subscriptions are known
    let end = Instant::now() + Duration::from_secs(10);
    while Instant::now() < end
        && !pubs
            .iter()
            .all(|p| p.matching_status().wait().unwrap().matching())
    {
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut sent = 0;
    for _ in 0..rounds {
        for p in &pubs {
            for b in &payloads {
                p.put(b.clone()).wait().unwrap();
                sent += 1;
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = session.close().wait();
    sent
}

#[test]
fn lockstep_fleet_is_byte_identical_to_run_and_refuses_bad_wire_input() {
    let scenario = root().join("tests/scenarios/fig9_lockstep.ron");
    let d = tmp("lockstep");
    let (sim_out, fleet_out) = (d.join("run"), d.join("fleet"));
    run_sim(&scenario, &sim_out);
    let fleet = Proc::spawn(&[
        "fleet",
        scenario.to_str().unwrap(),
        "--out",
        fleet_out.to_str().unwrap(),
    ]);
    let mut seen = Vec::new();
    let line = fleet
        .wait_line("fleet: world pid", Duration::from_secs(10), &mut seen)
        .expect("fleet started the world");
    let ep = world_endpoint(&line);
    fleet
        .wait_line("node(s) ready", Duration::from_secs(60), &mut seen)
        .expect("nodes ready");
    let sent = inject_bad_input(&ep, "fig9_lockstep", &["m1", "m2", "m3"], 5);
    let st = fleet.finish(Duration::from_secs(240), &mut seen);
    assert!(st.success(), "fleet failed: {st:?}");
    assert_same(&sim_out, &fleet_out, "log.csv");
    assert_same(&sim_out, &fleet_out, "trace.ron");
    let s = summary(&fleet_out);
    let dist = &s["distributed"];
    assert_eq!(dist["mode"], "lockstep");
    assert_eq!(dist["dead_nodes"].as_array().unwrap().len(), 0);
    // every process refused what reached it, and nothing of it was applied (the files above)
    let world_err = dist["wire_errors"].as_u64().unwrap();
    assert!(world_err > 0, "the world refused nothing");
    for n in dist["nodes"].as_array().unwrap() {
        assert_eq!(n["reported"], true);
        assert!(n["wire_errors"].as_u64().unwrap() > 0, "{n}");
    }
    assert!(dist["wire_errors_total"].as_u64().unwrap() <= sent as u64);
    // the figures the simulator also reports agree
    let r = summary(&sim_out);
    for k in ["min_separation_m", "final_spacing_error_m", "network"] {
        assert_eq!(s[k], r[k], "{k}");
    }
    for (a, b) in s["modules"]
        .as_array()
        .unwrap()
        .iter()
        .zip(r["modules"].as_array().unwrap())
    {
        assert_eq!(a, b);
    }
}

/// fig9 with 30 % loss and the operator asking again every 20 s, as the simulator test does.
fn lossy_scenario(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(root().join("tests/scenarios/fig9_lockstep.ron")).unwrap();
    let mut events = String::new();
    for k in 1..12 {
        for m in ["m1", "m3"] {
            events.push_str(&format!(
                "        (at_s: {}.0, module: \"{m}\", action: Operator(\"dock\")),\n",
                5 + 20 * k
            ));
        }
    }
    let text = text
        .replace("name: \"fig9_lockstep\"", "name: \"fig9_lossy\"")
        .replace("duration_s: 130.0", "duration_s: 240.0")
        .replace(
            "network: (default: (latency_s: 0.1)),",
            "network: (default: (latency_s: 0.1, jitter_s: 0.02, loss: 0.3)),",
        )
        .replace("    events: [\n", &format!("    events: [\n{events}"));
    let p = dir.join("fig9_lossy.ron");
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn lossy_docking_over_zenoh_docks_and_matches_the_simulator() {
    let d = tmp("lossy");
    let scenario = lossy_scenario(&d);
    let (sim_out, fleet_out) = (d.join("run"), d.join("fleet"));
    run_sim(&scenario, &sim_out);
    let fleet = Proc::spawn(&[
        "fleet",
        scenario.to_str().unwrap(),
        "--out",
        fleet_out.to_str().unwrap(),
    ]);
    let mut seen = Vec::new();
    let st = fleet.finish(Duration::from_secs(300), &mut seen);
    assert!(st.success());
    let s = summary(&fleet_out);
    let min_sep = s["min_separation_m"].as_f64().unwrap();
    assert!(min_sep >= SAFETY_M, "hulls came within {min_sep} m");
    assert!(s["network"]["dropped"].as_u64().unwrap() > 0);
    // a mover docked (the station may be blocked again for the second mover at the end)
    let docked = s["modules"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| m["id"] != "m2" && m["protocol_state"] == "Coord")
        .count();
    assert!(docked >= 1, "nobody docked: {}", s["modules"]);
    // the loss is drawn on each node's own send path from the same per-sender streams as the
    // simulator's: the runs are the same
    assert_same(&sim_out, &fleet_out, "log.csv");
    assert_same(&sim_out, &fleet_out, "trace.ron");
}

#[test]
fn a_killed_mover_is_reported_and_nothing_collides() {
    let d = tmp("kill");
    let scenario = root().join("tests/scenarios/fig9_lockstep.ron");
    let fleet_out = d.join("fleet");
    let fleet = Proc::spawn(&[
        "fleet",
        scenario.to_str().unwrap(),
        "--out",
        fleet_out.to_str().unwrap(),
    ]);
    let mut seen = Vec::new();
    fleet
        .wait_line("fleet: node m3 pid", Duration::from_secs(10), &mut seen)
        .unwrap();
    let pid_of = |m: &str, seen: &[String]| -> String {
        let l = seen
            .iter()
            .find(|l| l.contains(&format!("fleet: node {m} pid")))
            .unwrap();
        l.split_whitespace().nth(4).unwrap().to_string()
    };
    // mid-approach of the first mover (see KILL_AT_S)
    fleet
        .wait_line(KILL_LINE, Duration::from_secs(120), &mut seen)
        .expect("the run reached the kill time");
    let victim = pid_of(VICTIM, &seen);
    let st = Command::new("kill")
        .args(["-KILL", &victim])
        .status()
        .unwrap();
    assert!(st.success());
    let st = fleet.finish(Duration::from_secs(240), &mut seen);
    assert!(st.success(), "the others carry on and the world finishes");
    assert!(
        seen.iter()
            .any(|l| l.contains(&format!("node {VICTIM}")) && l.contains("signal 9")),
        "the fleet reports the dead child"
    );
    let s = summary(&fleet_out);
    let dead = s["distributed"]["dead_nodes"].as_array().unwrap();
    assert_eq!(dead.len(), 1, "{dead:?}");
    assert_eq!(dead[0]["module"], VICTIM);
    let min_sep = s["min_separation_m"].as_f64().unwrap();
    assert!(min_sep >= SAFETY_M, "hulls came within {min_sep} m");
    for n in s["distributed"]["nodes"].as_array().unwrap() {
        assert_eq!(n["reported"], n["module"] != VICTIM, "{n}");
        if n["module"] != VICTIM {
            // each survivor's node saw the victim's liveliness token go and told its stack
            assert_eq!(n["lost_peers"], 1, "{n}");
        }
    }
    // the station's automaton released the berth on `Lost(m1)` (it was blocked for m1)
    #[derive(serde::Deserialize)]
    struct Trace {
        protocol: Vec<TraceEntry>,
    }
    let trace: Trace =
        ron::from_str(&std::fs::read_to_string(fleet_out.join("trace.ron")).unwrap()).unwrap();
    let released = trace.protocol.iter().any(|e| {
        e.module == "m2"
            && e.t_s > KILL_AT_S
            && matches!(&e.event, TraceEvent::Transition { from, to, trigger: TriggerRecord::Lost { from: lost }, .. }
                if from == "Blocked" && to == "AvailableToJoin" && lost == VICTIM)
    });
    assert!(
        released,
        "m2 did not release m1's berth: {:?}",
        trace
            .protocol
            .iter()
            .filter(|e| e.t_s > KILL_AT_S)
            .collect::<Vec<_>>()
    );
}

const VICTIM: &str = "m1";
const KILL_AT_S: f64 = 40.0;
const KILL_LINE: &str = "world: t = 40.0 s";
