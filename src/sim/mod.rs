//! Scenarios and the simulation loop: load a scenario file, run it, log, plot, summarise.

pub(crate) mod assemble;
pub mod counterexample;
pub mod error;
pub(crate) mod events;
pub mod floats;
pub mod library;
pub mod log;
#[cfg(feature = "plots")]
pub mod plot;
pub mod runner;
pub mod scenario;
pub mod summary;

pub use error::SimError;
pub use runner::{RunOutput, Simulation};
pub use scenario::{LoadedScenario, Scenario, ScenarioError};
pub use summary::{ModuleSummary, Summary};
