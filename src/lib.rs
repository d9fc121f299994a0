//! # Flotilla
//!
//! Supervising fleets of vessels that must manoeuvre together, after Girard & Hedrick,
//! *Formation control of multiple vehicles using dynamic surface control and hybrid systems*
//! (Int. J. Control 76(9/10), 2003). Equation numbers in the docs refer to that paper (see
//! `docs/paper-to-code.md`).
//!
//! The crate reads bottom-up as the paper's architecture:
//!
//! | layer | module |
//! |---|---|
//! | 3-DOF vessel, environment, sensors (eqs 1–3) | [`plant`] |
//! | dynamic surface control (eqs 5–41) | [`control`] |
//! | wave filtering, passive observer | [`estimation`] |
//! | azimuth thrust allocation | [`allocation`] |
//! | formation graphs and generators (eqs 17–19) | [`formation`] |
//! | manoeuvres: reference + conditions | [`manoeuvre`] |
//! | manoeuvre supervisor (statig HSM) | [`supervisor`] |
//! | protocol automata in RON | [`protocol`] |
//! | simulated lossy network | [`network`] |
//! | model checking the automata | [`verify`] |
//! | one vessel's onboard software (estimator → supervisor → protocol → DSC → allocation) | [`onboard`] |
//! | the world the vessels live in (hulls, environment, sensors, actuators) | [`world`] |
//! | scenarios, the simulation loop (world + N onboard stacks), logs, plots | [`sim`] |
//! | Monte-Carlo campaigns over seeds and parameters | [`campaign`] |
//! | each vessel its own process over zenoh (feature `zenoh`) | `distributed` |
//!
//! `docs/architecture.md` draws how they fit together.
//!
//! # Example
//!
//! One module in dynamic positioning, from a scenario written in code, run to the end:
//!
//! ```
//! use flotilla::prelude::*;
//! use std::path::Path;
//!
//! let text = r#"(
//!     name: "one_module",
//!     duration_s: 60.0,
//!     dt_s: 0.01,
//!     seed: 7,
//!     fleet: Modules(modules: [
//!         (name: "m1", start: (x_m: 0.5, y_m: -0.3, yaw_deg: 5.0), setpoint: (x_m: 0.0, y_m: 0.0)),
//!     ]),
//! )"#;
//! let mut loaded = LoadedScenario::from_str(text, Path::new("one_module.ron"))?;
//! // the parsed scenario is a plain struct; a duration is checked when it is made
//! loaded.scenario.duration_s = PositiveSeconds::new(90.0)?;
//! let out = Simulation::new(loaded)?.run(|_| {})?;
//! let m1 = &out.summary.modules[0];
//! assert!(m1.settle_time_s.is_some_and(|t| t < 40.0), "{m1:?}");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

#![warn(missing_docs)]
// `!(x > 0.0)` is deliberate throughout: it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod allocation;
pub mod campaign;
pub mod control;
#[cfg(feature = "zenoh")]
pub mod distributed;
pub mod estimation;
pub mod formation;
pub mod manoeuvre;
pub mod math;
pub mod network;
pub mod onboard;
pub mod plant;
pub(crate) mod prefetch;
pub mod protocol;
pub mod ronfile;
pub mod sim;
pub mod supervisor;
pub mod types;
pub mod units;
pub mod verify;
#[cfg(feature = "viewer")]
pub mod viewer;
pub mod world;

pub use math::{Mat3, Vec3};

/// The types most programs need: scenarios and the simulator, the onboard stack and its I/O,
/// the world's hulls, the control laws.
pub mod prelude {
    pub use crate::control::{Controller, ControllerSpec, Dsc, DscGains, DscLaw};
    pub use crate::math::{Mat3, Vec3};
    pub use crate::onboard::{ActuatorCommand, Inputs, OnboardStack, Outputs};
    pub use crate::sim::{LoadedScenario, RunOutput, Scenario, SimError, Simulation, Summary};
    pub use crate::types::{ManoeuvreCommand, Reference};
    pub use crate::units::{NonNegativeSeconds, PositiveSeconds, TimeStep};
    pub use crate::world::Hull;
}
