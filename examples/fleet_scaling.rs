//! How the cost of a coordinated chain grows with its size: real-time factor and ns per module
//! step for 10, 100 and 1000 modules at 100 Hz (robust DSC, coordinated DP, per-axis saturation).
//!
//! Run: `cargo run --release --example fleet_scaling`

use flotilla::formation::{FleetSpec, PoseSpec};
use flotilla::sim::{LoadedScenario, Simulation};
use std::path::Path;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let base = include_str!("scenarios/chain_1000.ron");
    println!(
        "{:>8} {:>8} {:>10} {:>12} {:>14}",
        "modules", "edges", "wall_s", "real_time×", "ns/module-step"
    );
    for count in [10usize, 100, 1000] {
        let mut l = LoadedScenario::from_str(base, Path::new("examples/scenarios/chain_1000.ron"))?;
        l.scenario.duration_s = 20.0.try_into().unwrap();
        l.scenario.fleet = FleetSpec::Chain {
            count,
            spacing_m: 2.1,
            origin: PoseSpec::default(),
            start_offset: PoseSpec {
                x_m: 0.05,
                y_m: -0.05,
                yaw_deg: 1.0,
            },
        };
        let sim = Simulation::new(l)?;
        let edges = sim.formation.edge_count();
        let out = sim.run(|_| {})?;
        let s = &out.summary;
        let ns = s.wall_s * 1e9 / (s.steps as f64 * count as f64);
        println!(
            "{count:>8} {edges:>8} {:>10.3} {:>12.1} {ns:>14.0}",
            s.wall_s, s.real_time_factor
        );
    }
    Ok(())
}
