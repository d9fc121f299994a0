//! The secured fleet (mTLS and zenoh access control by certificate common name) against an
//! attacker inside the test: sessions without a certificate, with a certificate of another
//! fleet's CA, and with a valid certificate of another vessel (m3) publishing garbage,
//! oversize payloads, replays and forged bodies on every key. Real processes on 127.0.0.1 only;
//! every wait is bounded, every child is killed when its guard drops.
#![cfg(feature = "zenoh")]

use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

#[path = "common/procs.rs"]
mod procs;
use procs::*;
#[path = "common/attacker.rs"]
mod attacker;
use attacker::{Attacker, Creds};

fn keys_init(dir: &Path, scenario: &Path, fleet: &str) {
    let st = Command::new(exe())
        .args(["keys", "init"])
        .arg(dir)
        .arg(scenario)
        .args(["--fleet", fleet])
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success(), "keys init");
}

#[test]
fn secured_fleet_shuts_out_the_uncertified_and_refuses_the_wrong_identity() {
    let scenario = root().join("tests/scenarios/fig9_lockstep.ron");
    let d = tmp("secured");
    let (sim_out, fleet_out) = (d.join("run"), d.join("fleet"));
    let (keys, other) = (d.join("keys"), d.join("other_keys"));
    let fleet_name = "fig9_lockstep";
    keys_init(&keys, &scenario, fleet_name);
    keys_init(&other, &scenario, fleet_name); // same names, another CA
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(keys.join("m1.key"))
            .unwrap()
            .permissions()
            .mode();
        assert_eq!(mode & 0o077, 0, "a private key readable by others");
    }
    run_sim(&scenario, &sim_out);
    let fleet = Proc::spawn(&[
        "fleet",
        scenario.to_str().unwrap(),
        "--keys",
        keys.to_str().unwrap(),
        "--out",
        fleet_out.to_str().unwrap(),
    ]);
    let mut seen = Vec::new();
    fleet
        .wait_line("node(s) ready", Duration::from_secs(60), &mut seen)
        .expect("nodes ready over mTLS");
    let eps: Vec<String> = seen
        .iter()
        .filter(|l| l.starts_with("fleet: world pid "))
        .map(|l| world_endpoint(l))
        .collect();
    assert_eq!(eps.len(), 1, "only the world listens: {seen:?}");
    assert!(
        eps.iter().all(|e| e.starts_with("quic/127.0.0.1:")),
        "{eps:?}"
    );
    let modules = ["m1", "m2", "m3"];
    let everything = vec![format!("flotilla/{fleet_name}/**")];
    let uncertified = [
        Attacker::open(&eps, &Creds::Plain, fleet_name, &modules, &everything),
        Attacker::open(
            &eps,
            &Creds::TlsNoCert {
                ca: keys.join("ca.pem"),
            },
            fleet_name,
            &modules,
            &everything,
        ),
        Attacker::open(
            &eps,
            &Creds::Cert {
                dir: other.clone(),
                id: "world".into(),
            },
            fleet_name,
            &modules,
            &everything,
        ),
    ];
    // m3's own certificate: it may listen to what is addressed to m3 (and tries everything)
    let mut listen = everything.clone();
    listen.extend([
        format!("flotilla/{fleet_name}/m3/meas"),
        format!("flotilla/{fleet_name}/m3/msg/*"),
        format!("flotilla/{fleet_name}/m3/state/*"),
    ]);
    let wrong_identity = Attacker::open(
        &eps,
        &Creds::Cert {
            dir: keys.clone(),
            id: "m3".into(),
        },
        fleet_name,
        &modules,
        &listen,
    );
    let done = Arc::new(AtomicBool::new(false));
    let stop = done.clone();
    let attackers = std::thread::spawn(move || {
        let end = Instant::now() + Duration::from_secs(60);
        let mut sent = 0;
        while !stop.load(Ordering::SeqCst) && Instant::now() < end {
            for a in uncertified.iter().chain([&wrong_identity]) {
                sent += a.attack_until(
                    Instant::now() + Duration::from_millis(100),
                    Duration::from_millis(50),
                );
            }
        }
        let heard: Vec<u64> = uncertified
            .iter()
            .map(|a| a.received.load(Ordering::SeqCst))
            .collect();
        let m3_heard = wrong_identity.received.load(Ordering::SeqCst);
        (sent, heard, m3_heard)
    });
    let st = fleet.finish(Duration::from_secs(240), &mut seen);
    done.store(true, Ordering::SeqCst);
    let (sent, heard, m3_heard) = attackers.join().unwrap();
    assert!(st.success(), "fleet failed: {st:?}");
    assert!(sent > 500, "the attackers published only {sent} payloads");
    // no session without a certificate of the fleet's CA: not one sample
    assert_eq!(heard, [0, 0, 0], "an uncertified peer heard the fleet");
    // the wrong identity hears what is addressed to m3, nothing else is routed to it
    assert!(m3_heard > 0, "m3's certificate was refused a session");
    // nothing forged on another identity's keys reached a process: the run is `flotilla run`'s
    assert_same(&sim_out, &fleet_out, "log.csv");
    assert_same(&sim_out, &fleet_out, "trace.ron");
    let s = summary(&fleet_out);
    let dist = &s["distributed"];
    assert_eq!(dist["dead_nodes"].as_array().unwrap().len(), 0);
    // what our own checks would have counted had the access control let it through
    // (tests/distributed.rs counts these without it)
    let refused = &dist["refused_total"];
    for reason in [
        "implausible_command",
        "actuator_kind",
        "future_tick",
        "sender_mismatch",
        "link_window",
    ] {
        assert_eq!(
            refused[reason].as_u64().unwrap_or(0),
            0,
            "{reason} reached a process: {refused}"
        );
    }
}
