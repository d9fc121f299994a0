//! Manoeuvres: reference generator + pre-conditions + invariants + termination (§7 of the paper:
//! "A trajectory/reference generator, pre-conditions, invariants and termination conditions form
//! a basic manoeuvre. All these conditions can be enabled or disabled.").
//!
//! - [`condition`]: the typed RON condition vocabulary and its evaluation;
//! - [`reference`](mod@reference): minimum-jerk segments and the C² set-point blend;
//! - [`generators`]: the six reference generators (Off, Dp, CoordinatedDp, Assemble, Separate,
//!   RotateIntoWind);
//! - [`spec`]: manoeuvre specs in RON (`automata/manoeuvres/*.ron`) and the validated library;
//! - [`library`]: the shipped specs, embedded.
//!
//! The supervisor that runs them is [`crate::supervisor`]. See `docs/manoeuvres.md`.

pub mod condition;
pub mod generators;
pub mod library;
pub mod reference;
pub mod spec;
pub mod transitions;

pub use condition::{Condition, EvalEnv, PeerRef, Timers};
pub use generators::{Generate, Generator};
pub use reference::{Blend, MinJerkSegment, SegmentLimits};
pub use spec::{ManoeuvreLibrary, ManoeuvreSpec, Parameters};

use crate::math::Vec3;
use crate::types::PeerState;
use crate::units::TimeStep;
use std::path::PathBuf;

/// What a module last received from one named peer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PeerView<'a> {
    /// The peer's module.
    pub module: crate::types::ModuleId,
    /// The peer's name (as in the scenario / protocol automata).
    pub name: &'a str,
    /// Its last received state, `None` if nothing was received yet (or it was declared lost).
    pub state: Option<PeerState>,
    /// Declared lost by the host's failure detector (power loss, process gone): its state is
    /// `None` and `NeighboursFresherThan` leaves it out.
    pub lost: bool,
}

/// The module's slot in its formation, as given by the host (used by CoordinatedDp and
/// RotateIntoWind).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct FormationSlot {
    /// Desired offset of this module from the formation centroid, in the formation frame
    /// [dx (m), dy (m), dψ (rad)].
    pub offset: Vec3,
    /// Current estimate of the formation centroid [x (m), y (m), unused], Earth-fixed.
    pub centroid: Vec3,
    /// Current estimate of the heading of the formation frame in NED (rad).
    pub heading_rad: f64,
}

/// Everything the manoeuvre layer reads in one control step. Built by the host each step; it
/// borrows, it does not own (no per-step allocation).
#[derive(Clone, Copy, Debug)]
pub struct ManoeuvreContext<'a> {
    /// Simulation time (s).
    pub t_s: f64,
    /// Control step (checked when built: finite and > 0).
    pub dt_s: TimeStep,
    /// Own pose estimate η̂ = [x (m), y (m), ψ (rad)], Earth-fixed.
    pub eta: Vec3,
    /// Own velocity estimate ν̂ = [u (m/s), v (m/s), r (rad/s)], body-fixed.
    pub nu: Vec3,
    /// State last received from each named peer.
    pub peers: &'a [PeerView<'a>],
    /// Direction the wind comes FROM (rad, NED).
    pub wind_from_rad: f64,
    /// Wind speed (m/s).
    pub wind_speed_m_per_s: f64,
    /// The module's formation slot, if it belongs to a formation.
    pub slot: Option<FormationSlot>,
}

impl<'a> ManoeuvreContext<'a> {
    /// The peer entry named `name`, if the host lists it.
    pub fn peer(&self, name: &str) -> Option<&PeerView<'a>> {
        self.peers.iter().find(|p| p.name == name)
    }

    /// The peer entry of module `module`, if the host lists it.
    pub fn peer_module(&self, module: crate::types::ModuleId) -> Option<&PeerView<'a>> {
        self.peers.iter().find(|p| p.module == module)
    }

    /// Check every number is finite (`dt_s` is a [`TimeStep`], checked when it was built).
    pub fn validate(&self) -> Result<(), ManoeuvreError> {
        // fast path (every step): all finite, checked without a branch per value
        use crate::math::non_finite_probe as nf;
        let scalars = Vec3::new(self.t_s, self.wind_from_rad, self.wind_speed_m_per_s);
        let slot = self.slot.map_or(0.0, |s| {
            nf(&s.offset) + nf(&s.centroid) + crate::math::nan_unless_finite(s.heading_rad)
        });
        if nf(&scalars) + nf(&self.eta) + nf(&self.nu) + slot == 0.0 {
            return Ok(());
        }
        let bad = |what: &str, v: f64| ManoeuvreError::NonFinite {
            what: what.to_string(),
            value: v,
        };
        for (what, v) in [
            ("t_s", self.t_s),
            ("wind_from_rad", self.wind_from_rad),
            ("wind_speed_m_per_s", self.wind_speed_m_per_s),
        ] {
            if !v.is_finite() {
                return Err(bad(what, v));
            }
        }
        for (what, v) in [("eta", &self.eta), ("nu", &self.nu)] {
            if let Some(x) = v.iter().find(|x| !x.is_finite()) {
                return Err(bad(what, *x));
            }
        }
        if let Some(s) = &self.slot {
            for x in s
                .offset
                .iter()
                .chain(s.centroid.iter())
                .chain([&s.heading_rad])
            {
                if !x.is_finite() {
                    return Err(bad("slot", *x));
                }
            }
        }
        Ok(())
    }
}

/// Errors of the manoeuvre layer.
#[derive(Debug, thiserror::Error)]
pub enum ManoeuvreError {
    /// A RON file failed to parse (file:line:col).
    #[error(transparent)]
    Ron(#[from] crate::ronfile::RonError),
    /// Reading a directory failed.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A spec file holds a bad value (names file and value).
    #[error("{file}: {message}")]
    Spec {
        /// The file.
        file: PathBuf,
        /// What is wrong, naming the value.
        message: String,
    },
    /// A number in the step context is NaN or infinite.
    #[error("non-finite {what} = {value}")]
    NonFinite {
        /// Which input.
        what: String,
        /// Its value.
        value: f64,
    },
    /// A condition names a peer the host does not list.
    #[error("unknown peer '{0}'")]
    UnknownPeer(String),
    /// A condition refers to the manoeuvre's target peer but the manoeuvre has none.
    #[error("condition refers to the target peer, but the manoeuvre has no target")]
    NoTarget,
    /// Anything else out of range (names the value).
    #[error("invalid value: {0}")]
    Invalid(String),
}
