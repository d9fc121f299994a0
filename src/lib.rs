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
//! | scenarios, the simulation loop, logs, plots | [`sim`] |
//! | each vessel its own process over zenoh (feature `zenoh`) | `distributed` |

#![warn(missing_docs)]
// `!(x > 0.0)` is deliberate throughout: it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod allocation;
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
pub mod protocol;
pub mod ronfile;
pub mod sim;
pub mod supervisor;
pub mod types;
pub mod verify;
pub mod world;

pub use math::{Mat3, Vec3};
