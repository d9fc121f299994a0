//! Scenarios and the simulation loop: load a scenario file, run it, log, plot, summarise.

pub(crate) mod assemble;
pub mod counterexample;
mod error;
pub(crate) mod events;
pub mod floats;
pub mod library;
pub mod log;
pub mod output;
#[cfg(feature = "plots")]
pub mod plot;
pub(crate) mod resolve;
pub mod runner;
pub mod scenario;
pub(crate) mod stepper;
pub(crate) mod summary;

pub use error::SimError;
pub use runner::{RunOutput, Simulation};
pub use scenario::{LoadedScenario, Scenario, ScenarioError};
pub use summary::{
    EdgeSummary, ErrorStats, ModuleSummary, Summary, finite_or_null, opt_finite_or_null,
};
