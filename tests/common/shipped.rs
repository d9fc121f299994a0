//! Shipped scenarios for the closed-loop tests: load one by its file stem, run it to the end.

use flotilla::sim::{LoadedScenario, RunOutput, Simulation};
use std::path::Path;

/// `examples/scenarios/<stem>.ron`, loaded and validated.
pub fn scenario(stem: &str) -> LoadedScenario {
    LoadedScenario::load(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("examples/scenarios")
            .join(format!("{stem}.ron")),
    )
    .unwrap()
}

/// Run to the end.
pub fn run(l: LoadedScenario) -> RunOutput {
    Simulation::new(l).unwrap().run(|_| {}).unwrap()
}
