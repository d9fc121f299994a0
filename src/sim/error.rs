//! Why a run failed: every layer's typed error, with the module it happened on.

use super::library::LibraryError;
use crate::allocation::AllocError;
use crate::control::ControlError;
use crate::estimation::EstimationError;
use crate::formation::FormationError;
use crate::manoeuvre::ManoeuvreError;
use crate::network::NetworkError;
use crate::onboard::OnboardError;
use crate::plant::environment::EnvironmentError;
use crate::plant::sensor::SensorError;
use crate::protocol::semantics::BindError;
use crate::supervisor::SupervisorError;
use crate::world::WorldError;

/// A run failed.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// Bad fleet.
    #[error("fleet: {0}")]
    Formation(#[from] FormationError),
    /// Bad controller gains or a non-finite controller input.
    #[error("module '{module}': {source}")]
    Control {
        /// Module name.
        module: String,
        /// Cause.
        #[source]
        source: ControlError,
    },
    /// Bad environment.
    #[error(transparent)]
    Environment(#[from] EnvironmentError),
    /// Bad sensor spec.
    #[error(transparent)]
    Sensor(#[from] SensorError),
    /// Bad vessel.
    #[error(transparent)]
    Vessel(#[from] crate::plant::vessel::VesselError),
    /// Manoeuvre specs or automata failed to load.
    #[error(transparent)]
    Library(#[from] LibraryError),
    /// Protocol instances do not bind to the fleet.
    #[error("protocol: {0}")]
    Bind(#[from] BindError),
    /// Bad network spec.
    #[error("network: {0}")]
    Network(#[from] NetworkError),
    /// Supervisor failure (a spec or caller bug, not a refusal).
    #[error("module '{module}': supervisor: {source}")]
    Supervisor {
        /// Module name.
        module: String,
        /// Cause.
        #[source]
        source: SupervisorError,
    },
    /// Thrusters or allocation failed.
    #[error("module '{module}': {source}")]
    Alloc {
        /// Module name.
        module: String,
        /// Cause.
        #[source]
        source: AllocError,
    },
    /// Waves or observer failed (e.g. a NaN measurement).
    #[error("module '{module}': {source}")]
    Estimation {
        /// Module name.
        module: String,
        /// Cause.
        #[source]
        source: EstimationError,
    },
    /// An event is inconsistent with the fleet (names the event).
    #[error("event at {at_s} s: {what}")]
    BadEvent {
        /// Event time.
        at_s: f64,
        /// What is wrong.
        what: String,
    },
    /// A named protocol condition could not be evaluated.
    #[error("module '{module}': protocol condition: {source}")]
    Condition {
        /// Module name.
        module: String,
        /// Cause.
        #[source]
        source: ManoeuvreError,
    },
    /// The onboard stack of a module failed.
    #[error("module '{module}': {source}")]
    Onboard {
        /// Module name.
        module: String,
        /// Cause.
        #[source]
        source: OnboardError,
    },
    /// The world side of a module (actuators, waves) failed.
    #[error("module '{module}': {source}")]
    World {
        /// Module name.
        module: String,
        /// Cause.
        #[source]
        source: WorldError,
    },
    /// The thread pool for parallel stepping could not be built.
    #[error("thread pool: {0}")]
    Threads(String),
    /// The state diverged (NaN), e.g. from an impossible set point.
    #[error("module '{module}' state became non-finite at t = {t} s")]
    Diverged {
        /// Module name.
        module: String,
        /// Time.
        t: f64,
    },
}
