//! Every shipped manoeuvre with a termination condition (automata/manoeuvres/*.ron) finishes
//! under the default sensors (basin noise: 5 mm, 0.2°, 2 mm/s, 0.1°/s) and the default
//! estimator (the raw measurement), with the default controller: tried as a new user would,
//! from a scenario that names nothing but the fleet and the commands.
//!
//! A termination threshold below the noise of the signal it tests (a yaw-rate bound of
//! 0.0005 rad/s against 0.0017 rad/s of sensor noise, held 3 s) is never met, and the manoeuvre
//! never ends; this test fails on such a spec.

use flotilla::sim::{LoadedScenario, RunOutput, Simulation};
use std::path::Path;

fn run(text: &str, name: &str) -> RunOutput {
    let l = LoadedScenario::from_str(text, Path::new(name)).unwrap();
    assert!(
        matches!(
            l.scenario.estimator,
            flotilla::sim::scenario::EstimatorSpec::Raw
        ),
        "the default estimator is the raw measurement"
    );
    assert_eq!(
        l.scenario.sensors,
        flotilla::plant::sensor::SensorSpec::default()
    );
    Simulation::new(l).unwrap().run(|_| {}).unwrap()
}

/// Times at which `module` completed `manoeuvre` (switch cause `Completed`).
fn completions(out: &RunOutput, module: &str, manoeuvre: &str) -> Vec<f64> {
    out.switches
        .iter()
        .filter(|s| {
            s.module == module
                && s.switch.from == manoeuvre
                && format!("{:?}", s.switch.cause) == "Completed"
        })
        .map(|s| s.switch.t_s)
        .collect()
}

/// The shipped manoeuvres that have a termination condition.
fn terminating_specs() -> Vec<String> {
    let mut v = Vec::new();
    for (path, text) in flotilla::sim::library::BUILTIN_MANOEUVRES {
        let spec: flotilla::manoeuvre::ManoeuvreSpec =
            flotilla::ronfile::from_str(text, Path::new(path)).unwrap();
        if spec.termination.is_some() {
            v.push(spec.name.clone());
        }
    }
    v.sort();
    v
}

const ROTATE: &str = r#"(
    name: "rotate_default_sensors",
    description: "three modules in coordinated DP turn into a wind 0.5 rad off their heading",
    duration_s: 200.0,
    dt_s: 0.01,
    seed: 3,
    environment: (wind: (speed_m_per_s: 0.0, from_rad: 0.5, frontal_area_m2: 0.0, lateral_area_m2: 0.0, cx: 0.0, cy: 0.0, cn: 0.0)),
    fleet: Chain(count: 3, spacing_m: 2.1, origin: (x_m: 5.0, y_m: 5.0, yaw_deg: 0.0)),
    events: [
        (at_s: 20.0, action: Command((manoeuvre: "coordinated_dp"))),
        (at_s: 40.0, action: Command((manoeuvre: "rotate_into_wind"))),
    ],
)"#;

const ASSEMBLE_SEPARATE: &str = r#"(
    name: "assemble_separate_default_sensors",
    description: "m2 assembles on m1, then backs away from it",
    duration_s: 420.0,
    dt_s: 0.01,
    seed: 5,
    fleet: Modules(modules: [
        (name: "m1", start: (x_m: 10.0, y_m: 5.5, yaw_deg: 0.0), setpoint: (x_m: 10.0, y_m: 5.5, yaw_deg: 0.0)),
        (name: "m2", start: (x_m: 5.0, y_m: 5.5, yaw_deg: 0.0), setpoint: (x_m: 5.0, y_m: 5.5, yaw_deg: 0.0)),
    ]),
    events: [
        (at_s: 10.0, module: "m2", action: Command((manoeuvre: "assemble", target: "m1", offset: (-2.1, 0.0, 0.0)))),
        (at_s: 250.0, module: "m2", action: Command((manoeuvre: "separate", target: "m1"))),
    ],
)"#;

#[test]
fn every_shipped_termination_is_reached_with_the_default_sensors_and_estimator() {
    let specs = terminating_specs();
    assert_eq!(
        specs,
        ["assemble", "rotate_into_wind", "separate"],
        "a shipped manoeuvre with a termination was added: cover it here"
    );
    let rot = run(ROTATE, "rotate_default_sensors.ron");
    for m in ["m1", "m2", "m3"] {
        let done = completions(&rot, m, "rotate_into_wind");
        assert_eq!(done.len(), 1, "{m}: rotate_into_wind never completed");
        println!("{m}: rotate_into_wind completed at {:.2} s", done[0]);
    }
    let asm = run(ASSEMBLE_SEPARATE, "assemble_separate_default_sensors.ron");
    let a = completions(&asm, "m2", "assemble");
    assert_eq!(a.len(), 1, "assemble never completed");
    assert!(a[0] < 250.0, "assemble completed only at {} s", a[0]);
    let s = completions(&asm, "m2", "separate");
    assert_eq!(s.len(), 1, "separate never completed");
    println!(
        "m2: assemble completed at {:.2} s, separate at {:.2} s",
        a[0], s[0]
    );
}
