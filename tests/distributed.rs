//! Each vessel its own process over zenoh: `flotilla fleet` (world + one node per module) against
//! `flotilla run`, a killed vessel, lossy docking, bad and forged wire input without
//! authentication (`--insecure`; the secured fleet is tests/distributed_security.rs). Real processes on 127.0.0.1
//! only; every child is killed when its guard drops and every wait is bounded.
#![cfg(feature = "zenoh")]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

#[path = "common/procs.rs"]
mod procs;
use procs::*;
#[path = "common/attacker.rs"]
mod attacker;

use flotilla::protocol::engine::{TraceEntry, TraceEvent, TriggerRecord};

/// Every endpoint the fleet printed ("... pid N on ENDPOINT").
fn endpoints(seen: &[String]) -> Vec<String> {
    seen.iter()
        .filter(|l| l.starts_with("fleet: world pid "))
        .map(|l| world_endpoint(l))
        .collect()
}

#[test]
fn lockstep_fleet_is_byte_identical_to_run_and_refuses_bad_wire_input() {
    // --insecure: an attacker who reaches the endpoints can publish; the plausibility checks
    // refuse what they can, count it, and nothing of it is applied
    let scenario = root().join("tests/scenarios/fig9_lockstep.ron");
    let d = tmp("lockstep");
    let (sim_out, fleet_out) = (d.join("run"), d.join("fleet"));
    run_sim(&scenario, &sim_out);
    let fleet = Proc::spawn(&[
        "fleet",
        scenario.to_str().unwrap(),
        "--insecure",
        "--out",
        fleet_out.to_str().unwrap(),
    ]);
    let mut seen = Vec::new();
    fleet
        .wait_line("node(s) ready", Duration::from_secs(60), &mut seen)
        .expect("nodes ready");
    assert!(seen.iter().any(|l| l.contains("warning: --insecure")));
    let eps = endpoints(&seen);
    assert_eq!(eps.len(), 1, "only the world listens: {seen:?}");
    let fleet_name = "fig9_lockstep";
    let attacker = attacker::Attacker::open(
        &eps,
        &attacker::Creds::Plain,
        fleet_name,
        &["m1", "m2", "m3"],
        &[format!("flotilla/{fleet_name}/**")],
    );
    let sent = attacker.attack_until(
        Instant::now() + Duration::from_secs(3),
        Duration::from_millis(50),
    );
    assert!(
        attacker.received.load(std::sync::atomic::Ordering::SeqCst) > 0,
        "insecure: it hears the fleet"
    );
    drop(attacker);
    let st = fleet.finish(Duration::from_secs(240), &mut seen);
    assert!(st.success(), "fleet failed: {st:?}");
    assert_same(&sim_out, &fleet_out, "log.csv");
    assert_same(&sim_out, &fleet_out, "trace.ron");
    assert!(
        !seen.iter().any(|l| l.contains("died with")),
        "a normal end reported as a death"
    );
    let s = summary(&fleet_out);
    let dist = &s["distributed"];
    assert_eq!(dist["mode"], "lockstep");
    assert_eq!(dist["dead_nodes"].as_array().unwrap().len(), 0);
    // every kind of forgery the checks can see was refused and counted, per reason
    let refused = &dist["refused_total"];
    for reason in [
        "undecodable",
        "oversize",
        "implausible_command",
        "actuator_kind",
        "sender_mismatch",
        "future_tick",
        "link_window",
        "replay",
    ] {
        assert!(
            refused[reason].as_u64().unwrap_or(0) > 0,
            "no {reason} refused: {refused}"
        );
    }
    assert!(
        dist["wire_errors"].as_u64().unwrap() > 0,
        "the world refused nothing"
    );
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
    // the viewer's data is written as by `flotilla run`
    let st = Command::new(exe())
        .arg("view")
        .arg(&fleet_out)
        .stdout(std::process::Stdio::null())
        .status()
        .unwrap();
    assert!(st.success() && fleet_out.join("replay.html").is_file());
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
    fleet_to_end(&scenario, &fleet_out);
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
    let trace_path = fleet_out.join("trace.ron");
    let trace: Trace =
        flotilla::ronfile::from_str(&std::fs::read_to_string(&trace_path).unwrap(), &trace_path)
            .unwrap();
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
