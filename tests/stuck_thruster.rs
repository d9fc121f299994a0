//! A thruster that jams (`StuckThruster`): it keeps producing the force it had when it stuck,
//! the health monitor reports it failed, the allocator carries on with the other three and the
//! DSC absorbs the stuck one's force as a disturbance (issue 12's faults).

#[path = "common/shipped.rs"]
mod shipped;

use flotilla::sim::scenario::EventAction;
use flotilla::sim::{LoadedScenario, RunOutput, Simulation};

fn thruster_failure() -> LoadedScenario {
    shipped::scenario("thruster_failure")
}

use shipped::run;

/// Largest position (m) and yaw (rad) error from `from_s` on.
fn worst(out: &RunOutput, from_s: f64) -> (f64, f64) {
    out.log
        .rows
        .iter()
        .filter(|r| r.t >= from_s)
        .fold((0.0, 0.0), |(p, y), r| {
            (p.max(r.err.xy().norm()), y.max(r.err.z.abs()))
        })
}

#[test]
fn a_stuck_thruster_is_allocated_around_and_the_module_holds_station() {
    let mut l = thruster_failure();
    for e in &mut l.scenario.events {
        if let EventAction::FailThruster(k) = e.action {
            e.action = EventAction::StuckThruster(k);
        }
    }
    let out = run(l);
    // the jammed thruster keeps pushing: the module is disturbed but holds within 5 cm / 2°
    let (pos, yaw) = worst(&out, 60.0);
    eprintln!(
        "stuck thruster: worst error from 60 s {:.2} cm / {:.3}°",
        pos * 100.0,
        yaw.to_degrees()
    );
    assert!(
        pos < 0.05 && yaw < 2f64.to_radians(),
        "worst {pos} m, {yaw} rad"
    );
    assert!(
        out.log
            .rows
            .iter()
            .all(|r| r.tau.iter().all(|x| x.is_finite()))
    );
    // and it really is a different fault from a failed (zero-thrust) one
    let failed = run(thruster_failure());
    let differs = out
        .log
        .rows
        .iter()
        .zip(&failed.log.rows)
        .any(|(a, b)| a.t > 60.5 && a.tau != b.tau);
    assert!(
        differs,
        "a stuck thruster behaved exactly like a failed one"
    );
}

#[test]
fn a_stuck_thruster_index_out_of_range_is_refused_at_assembly() {
    let mut l = thruster_failure();
    for e in &mut l.scenario.events {
        e.action = EventAction::StuckThruster(9);
    }
    let err = Simulation::new(l).err().expect("refused").to_string();
    assert!(err.contains("thruster index 9 out of range"), "{err}");
}
