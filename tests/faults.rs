//! Faults as scenario events, each with its fallback, in closed loop (issue 12,
//! `docs/reliability.md`): a random thruster failure, sensor dropout / frozen / wild readings
//! (detected by the onboard gate, the estimator coasts, thrust stays finite), and comms loss in
//! coordinated DP (the `NeighboursFresherThan` invariant of `coordinated_dp.ron` falls back to
//! DP within one state period plus one control period of the freshness bound).

use flotilla::plant::sensor::SensorFaultKind;
use flotilla::sim::scenario::{AutomataSource, EventAction, ProtocolSetup, TimedEvent};
use flotilla::sim::{LoadedScenario, RunOutput, Simulation};
use std::path::Path;

fn load(name: &str) -> LoadedScenario {
    let p = format!("{}/examples/scenarios/{name}", env!("CARGO_MANIFEST_DIR"));
    LoadedScenario::load(Path::new(&p)).unwrap()
}

fn recheck(l: LoadedScenario) -> LoadedScenario {
    LoadedScenario::from_scenario(l.scenario, &l.origin).unwrap()
}

/// Worst |(surge, sway)| error (m) and |yaw| error (deg) of module `m` over log rows t ≥ from.
fn peak_error(out: &RunOutput, m: u32, from: f64) -> (f64, f64) {
    out.log
        .module_rows(m)
        .filter(|r| r.t >= from)
        .fold((0.0, 0.0), |(p, y), r| {
            (
                f64::max(p, r.err.x.hypot(r.err.y)),
                f64::max(y, r.err.z.abs().to_degrees()),
            )
        })
}

#[test]
fn random_thruster_failure_is_drawn_from_the_seed_and_dp_holds() {
    // which thruster fails, and when, comes from the seed: over 24 seeds all four are drawn,
    // each run fails exactly one, and the same seed draws the same one
    let mut seen = [0usize; 4];
    for seed in 0..24u64 {
        let failed = |seed: u64| {
            let mut l = load("thruster_failure_random.ron");
            l.scenario.seed = seed;
            l.scenario.duration_s = 1.2.try_into().unwrap();
            l.scenario.events[0].action = EventAction::FailRandomThruster {
                from_s: 0.0,
                to_s: 1.0,
            };
            let mut sim = Simulation::new(recheck(l)).unwrap();
            for _ in 0..110 {
                sim.step().unwrap();
            }
            let t = sim.hull(0).unwrap().thrusters().unwrap();
            (0..4).filter(|&k| t.is_failed(k)).collect::<Vec<_>>()
        };
        let f = failed(seed);
        assert_eq!(f.len(), 1, "seed {seed}: {f:?}");
        assert_eq!(failed(seed), f, "seed {seed} not reproducible");
        seen[f[0]] += 1;
    }
    assert!(seen.iter().all(|&n| n > 0), "{seen:?}");
    // closed loop, one seed: DP holds within 5 cm / 2° through the failure
    let mut l = load("thruster_failure_random.ron");
    l.scenario.seed = 7;
    let out = Simulation::new(l).unwrap().run(|_| {}).unwrap();
    let (p, y) = peak_error(&out, 0, 40.0);
    assert!(p <= 0.05 && y <= 2.0, "peak error {p} m, {y} deg");
}

fn with_sensor_faults(name: &str, faults: &[(f64, SensorFaultKind)], duration: f64) -> RunOutput {
    let mut l = load(name);
    l.scenario.duration_s = duration.try_into().unwrap();
    for &(at_s, kind) in faults {
        l.scenario.events.push(TimedEvent {
            at_s,
            module: None,
            action: EventAction::SensorFault {
                kind,
                duration_s: 2.0.try_into().unwrap(),
            },
        });
    }
    let sim = Simulation::new(recheck(l)).unwrap();
    let out = sim.run(|_| {}).unwrap();
    for r in &out.log.rows {
        assert!(
            r.tau.iter().chain(r.eta.iter()).all(|x| x.is_finite()),
            "t = {}: {r:?}",
            r.t
        );
    }
    out
}

#[test]
fn sensor_faults_are_gated_and_the_estimator_coasts() {
    let faults = [
        (60.0, SensorFaultKind::Dropout),
        (80.0, SensorFaultKind::Frozen),
        (
            100.0,
            SensorFaultKind::Wild {
                offset: [3.0, -2.0, 0.5],
            },
        ),
    ];
    // raw measurement (fig. 4 DP): 2 s of each fault costs under 5 cm / 2°
    let out = with_sensor_faults("fig4_single_dp.ron", &faults, 120.0);
    let (p, y) = peak_error(&out, 0, 55.0);
    assert!(p <= 0.05 && y <= 2.0, "raw: peak error {p} m, {y} deg");
    // the passive observer (thruster_failure case without its failure)
    let out = with_sensor_faults("waves_observer.ron", &faults, 120.0);
    let (p, y) = peak_error(&out, 0, 55.0);
    assert!(p <= 0.05 && y <= 2.0, "observer: peak error {p} m, {y} deg");
}

#[test]
fn the_gate_counts_rejections_and_releases_after_the_fault() {
    let mut l = load("fig4_single_dp.ron");
    l.scenario.duration_s = 30.0.try_into().unwrap();
    l.scenario.events.push(TimedEvent {
        at_s: 20.0,
        module: None,
        action: EventAction::SensorFault {
            kind: SensorFaultKind::Dropout,
            duration_s: 1.0.try_into().unwrap(),
        },
    });
    let mut sim = Simulation::new(recheck(l)).unwrap();
    while sim.t < 20.5 {
        sim.step().unwrap();
    }
    let g = sim.stack(0).unwrap().measurement_gate();
    assert!(g.coasting_s() > 0.4, "coasting {}", g.coasting_s());
    while sim.t < 22.0 {
        sim.step().unwrap();
    }
    let g = sim.stack(0).unwrap().measurement_gate();
    // 1 s at 100 Hz rejected, then accepted again
    assert_eq!(g.coasting_s(), 0.0);
    assert!((99..=101).contains(&g.rejected), "{}", g.rejected);
}

#[test]
fn comms_loss_in_coordinated_dp_falls_back_to_dp() {
    // fig. 5 coordinated DP with its neighbour states over a network that partitions at 100 s
    let mut l = load("fig5_coordinated_dp.ron");
    l.scenario.duration_s = 110.0.try_into().unwrap();
    // edge errors from 60 s: the formation settled, then the partition and the fallback
    l.scenario.metrics.relative_from_s = 60.0;
    let mut network = flotilla::network::NetworkSpec::default();
    network.default.latency_s = 0.1;
    network.default.jitter_s = 0.02;
    network.default.partitions = vec![(100.0, 1000.0)];
    l.scenario.protocol = Some(ProtocolSetup {
        automata: AutomataSource::BuiltinDocking,
        instances: vec![],
        network,
        state_period_s: 0.1.try_into().unwrap(),
        lost_after_s: 3.0.try_into().unwrap(),
        conditions: Default::default(),
    });
    let out = Simulation::new(recheck(l)).unwrap().run(|_| {}).unwrap();
    let leaves: Vec<_> = out
        .switches
        .iter()
        .filter(|s| s.switch.from == "coordinated_dp" && s.switch.t_s > 50.0)
        .collect();
    assert_eq!(leaves.len(), 3, "{leaves:#?}");
    for s in &leaves {
        assert_eq!(s.switch.to, "dp", "{s:?}");
        // the last state sent before the partition is at most 0.1 s + jitter old at 100 s;
        // the invariant trips once it is 2 s old, within one control period
        let t = s.switch.t_s;
        assert!(
            (101.7..=102.0 + 0.1 + 0.01 + 1e-9).contains(&t),
            "{} left at {t}",
            s.module
        );
    }
    let times: Vec<f64> = leaves.iter().map(|s| s.switch.t_s).collect();
    println!(
        "comms loss at 100 s: DP fallback at {times:?} s; peak relative position error from 60 s {:.4} m, at the end {:.4} m",
        out.summary.peak_relative_pos_error_m, out.summary.final_spacing_error_m
    );
    // the formation held to the partition and the DP fallback keeps each module on station
    assert!(
        out.summary.peak_relative_pos_error_m < 0.1,
        "{}",
        out.summary.peak_relative_pos_error_m
    );
}
