//! A fleet that fails safe: one node stopped (SIGSTOP) for 12 s in lock-step and in realtime is
//! declared dead alone and no other hull goes unpowered; a killed world (SIGKILL) ends every
//! node cleanly within the stated time and leaves a partial output marked interrupted; a
//! scenario `PowerLoss` under `flotilla fleet` is `flotilla run`'s. Real processes on 127.0.0.1
//! only (secured with the fleet's ephemeral keys); every wait is bounded, every child is killed
//! when its guard drops.
#![cfg(feature = "zenoh")]

use std::process::Command;
use std::time::{Duration, Instant};

#[path = "common/procs.rs"]
mod procs;
use procs::*;

/// The separation the issue asks for (m): hull length 1.83 m, less a margin for the sensor.
const MIN_SEP_M: f64 = 1.8;

fn pid_of(who: &str, seen: &[String]) -> String {
    let l = seen
        .iter()
        .find(|l| l.starts_with(&format!("fleet: {who} pid")))
        .unwrap_or_else(|| panic!("no pid line for {who}: {seen:?}"));
    l.split_whitespace()
        .nth(if who == "world" { 3 } else { 4 })
        .unwrap()
        .to_string()
}

fn signal(sig: &str, pid: &str) {
    let st = Command::new("kill").args([sig, pid]).status().unwrap();
    assert!(st.success(), "kill {sig} {pid}");
}

/// Stop m3 for 12 s once the run reaches `at_line`; the run must go on without it.
fn stall_m3(extra: &[&str], at_line: &str, name: &str) {
    let scenario = root().join("tests/scenarios/fig9_lockstep.ron");
    let out = tmp(name).join("fleet");
    let mut args = vec![
        "fleet",
        scenario.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let fleet = Proc::spawn(&args);
    let mut seen = Vec::new();
    fleet
        .wait_line(at_line, Duration::from_secs(120), &mut seen)
        .expect("the run reached the stall time");
    let victim = pid_of("node m3", &seen);
    signal("-STOP", &victim);
    std::thread::sleep(Duration::from_secs(12));
    signal("-CONT", &victim);
    let st = fleet.finish(Duration::from_secs(240), &mut seen);
    assert!(st.success(), "the world finishes: {st:?}");
    let s = summary(&out);
    let dead = s["distributed"]["dead_nodes"].as_array().unwrap();
    assert_eq!(
        dead.len(),
        1,
        "only the stalled node is declared dead: {dead:?}"
    );
    assert_eq!(dead[0]["module"], "m3");
    let min_sep = s["min_separation_m"].as_f64().unwrap();
    assert!(min_sep >= MIN_SEP_M, "hulls came within {min_sep} m");
    for n in s["distributed"]["nodes"].as_array().unwrap() {
        if n["module"] != "m3" {
            assert_eq!(n["reported"], true, "{n}");
        }
    }
    // the stalled node noticed, dropped what arrived meanwhile, and ended without acting
    assert!(
        seen.iter()
            .any(|l| l.contains("node m3: resumed after a stall")),
        "m3 did not notice its stall"
    );
    assert!(
        !seen
            .iter()
            .any(|l| l.contains("node m3") && l.contains("died with")),
        "m3 did not end cleanly"
    );
}

#[test]
fn a_node_stopped_for_12_s_in_lockstep_is_declared_dead_alone() {
    stall_m3(&[], "world: t = 40.0 s", "stall_lockstep");
}

#[test]
fn a_node_stopped_for_12_s_in_realtime_is_declared_dead_alone() {
    stall_m3(
        &["--realtime", "--duration", "30"],
        "world: t = 10.0 s",
        "stall_realtime",
    );
}

/// What a node says when it ends after the world: (module, status, seconds after the world).
fn ended_after_world(seen: &[String]) -> Vec<(String, String, f64)> {
    seen.iter()
        .filter_map(|l| {
            let rest = l.strip_prefix("fleet: node ")?;
            let (who, rest) = rest.split_once(" ended with ")?;
            let (status, rest) = rest.split_once(", ")?;
            let secs: f64 = rest.strip_suffix(" s after the world")?.parse().ok()?;
            Some((who.to_string(), status.to_string(), secs))
        })
        .collect()
}

#[test]
fn a_killed_world_stops_every_node_cleanly_and_leaves_a_partial_output() {
    let scenario = root().join("tests/scenarios/fig9_lockstep.ron");
    let out = tmp("world_killed").join("fleet");
    let fleet = Proc::spawn(&[
        "fleet",
        scenario.to_str().unwrap(),
        "--realtime",
        "--duration",
        "60",
        "--out",
        out.to_str().unwrap(),
    ]);
    let mut seen = Vec::new();
    fleet
        .wait_line("world: t = 10.0 s", Duration::from_secs(90), &mut seen)
        .expect("the run reached 10 s");
    signal("-KILL", &pid_of("world", &seen));
    let killed = Instant::now();
    let st = fleet.finish(Duration::from_secs(60), &mut seen);
    assert!(!st.success(), "the fleet's status is the world's");
    let ends = ended_after_world(&seen);
    assert_eq!(ends.len(), 3, "{seen:?}");
    for (who, status, secs) in &ends {
        assert_eq!(status, "exit status 0", "node {who}");
        // docs/distributed.md: within the link lease (a killed process sends nothing more over
        // QUIC; its token goes when the lease runs out) and 1 s
        let bound = flotilla::distributed::LEASE_MS as f64 / 1000.0 + 1.0;
        assert!(*secs <= bound, "node {who} took {secs} s (bound {bound} s)");
    }
    assert!(killed.elapsed() < Duration::from_secs(30));
    let s = summary(&out);
    assert_eq!(s["interrupted"], true, "{s}");
    assert!(
        s["world_ended"].as_str().unwrap().contains("signal 9"),
        "{s}"
    );
    let t = s["duration_s"].as_f64().unwrap();
    assert!(t >= 4.0, "checkpoint at t = {t}");
    let log = String::from_utf8(read(&out.join("log.csv"))).unwrap();
    assert!(
        log.lines().count() > 3 * 40,
        "log.csv has {} lines",
        log.lines().count()
    );
}

#[test]
fn power_loss_under_fleet_is_the_simulators_run() {
    let scenario = root().join("examples/scenarios/power_loss_docking.ron");
    let d = tmp("power_loss");
    let (sim_out, fleet_out) = (d.join("run"), d.join("fleet"));
    run_sim(&scenario, &sim_out);
    fleet_to_end(&scenario, &fleet_out);
    // the lost module is reported `lost_after_s` after the event, as the simulator does
    assert_same(&sim_out, &fleet_out, "log.csv");
    assert_same(&sim_out, &fleet_out, "trace.ron");
    let s = summary(&fleet_out);
    let dead = s["distributed"]["dead_nodes"].as_array().unwrap();
    assert_eq!(dead.len(), 1, "{dead:?}");
    assert_eq!(dead[0]["module"], "m3");
}
