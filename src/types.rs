//! The types that cross layer boundaries: the set point the manoeuvre layer hands the DSC, the
//! neighbour state a module last received, the commands into the supervisor and the events out
//! of it (the seam the protocol automata use).

use crate::math::Vec3;
use serde::{Deserialize, Serialize};

/// Desired pose, velocity and acceleration in the Earth-fixed frame: η_d, η̇_d, η̈_d (eq. 4).
/// Units: m, m, rad; m/s, rad/s; m/s², rad/s².
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct Reference {
    /// η_d = [x_d, y_d, ψ_d] (m, m, rad).
    pub eta: Vec3,
    /// η̇_d (m/s, m/s, rad/s).
    pub eta_dot: Vec3,
    /// η̈_d (m/s², m/s², rad/s²).
    pub eta_ddot: Vec3,
}

impl Reference {
    /// A stationary set point at `eta`.
    pub fn hold(eta: Vec3) -> Self {
        Self {
            eta,
            eta_dot: Vec3::zeros(),
            eta_ddot: Vec3::zeros(),
        }
    }
}

/// A module of a fleet, by its index (0-based, the order of the scenario file's `fleet`): the
/// one module id of the crate (the protocol's bindings, the network's links, the onboard
/// stack's neighbours, commands' targets and lost notices all carry it). Names become ids once,
/// when a scenario is resolved; an id is turned back into a name only at the edge.
///
/// A `u32` (a fleet has at most [`crate::formation::MAX_FLEET_MODULES`] modules; the zenoh wire
/// carries module indices as `u32` too). It serializes as the bare number
/// (`#[serde(transparent)]`: postcard's varint, JSON and RON write the same bytes as for the
/// `usize` it replaced), and `Debug` and `Display` print the bare index, so every message,
/// trace and file that shows one reads as before.
#[repr(transparent)]
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default, Serialize, Deserialize)]
#[serde(transparent)]
pub struct ModuleId(u32);

impl ModuleId {
    /// The module at `index` in the fleet. `index` is below
    /// [`crate::formation::MAX_FLEET_MODULES`] wherever a fleet was validated (checked in debug
    /// builds; an index beyond `u32` saturates instead of wrapping).
    #[inline]
    pub fn new(index: usize) -> Self {
        debug_assert!(
            u32::try_from(index).is_ok(),
            "module index {index} beyond u32"
        );
        Self(u32::try_from(index).unwrap_or(u32::MAX))
    }

    /// The module's index in the fleet (what indexes per-module arrays).
    #[inline]
    pub const fn index(self) -> usize {
        self.0 as usize
    }

    /// The id as the `u32` the zenoh wire carries.
    #[inline]
    pub const fn get(self) -> u32 {
        self.0
    }

    /// The id of the `u32` the zenoh wire carries.
    #[inline]
    pub const fn from_u32(id: u32) -> Self {
        Self(id)
    }

    /// The largest id: a placeholder no fleet has (a fleet has at most
    /// [`crate::formation::MAX_FLEET_MODULES`] modules).
    pub const MAX: ModuleId = ModuleId(u32::MAX);
}

impl From<u8> for ModuleId {
    /// The module a protocol binding names (a system binds at most
    /// [`crate::protocol::semantics::MAX_SYSTEM_MODULES`] modules, by `u8`).
    fn from(m: u8) -> Self {
        Self(u32::from(m))
    }
}

impl std::fmt::Debug for ModuleId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        std::fmt::Debug::fmt(&self.0, f)
    }
}

impl std::fmt::Display for ModuleId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        std::fmt::Display::fmt(&self.0, f)
    }
}

/// What a module last received from a peer: its (estimated) pose and velocity and the send time.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct PeerState {
    /// η of the peer (m, m, rad), Earth-fixed.
    pub eta: Vec3,
    /// ν of the peer (m/s, m/s, rad/s), body-fixed.
    pub nu: Vec3,
    /// Simulation time at which the peer sent it (s).
    pub stamp_s: f64,
}

/// The six manoeuvre kinds of the paper's manoeuvre-coordination layer (§7).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum ManoeuvreKind {
    /// No thrust.
    Off,
    /// Individual dynamic positioning (hold a pose).
    Dp,
    /// Coordinated DP over the formation graph (eqs 17–19).
    CoordinatedDp,
    /// Approach a berth relative to a target module (docking).
    Assemble,
    /// Back away from a module to a stand-off, then hold.
    Separate,
    /// The formation turns about its centroid to head into the wind.
    RotateIntoWind,
}

impl ManoeuvreKind {
    /// All kinds, in declaration order.
    pub const ALL: [ManoeuvreKind; 6] = [
        ManoeuvreKind::Off,
        ManoeuvreKind::Dp,
        ManoeuvreKind::CoordinatedDp,
        ManoeuvreKind::Assemble,
        ManoeuvreKind::Separate,
        ManoeuvreKind::RotateIntoWind,
    ];

    /// Stable lower-case name used in traces and RON (`"dp"`, `"coordinated_dp"`, ...).
    pub fn name(self) -> &'static str {
        match self {
            ManoeuvreKind::Off => "off",
            ManoeuvreKind::Dp => "dp",
            ManoeuvreKind::CoordinatedDp => "coordinated_dp",
            ManoeuvreKind::Assemble => "assemble",
            ManoeuvreKind::Separate => "separate",
            ManoeuvreKind::RotateIntoWind => "rotate_into_wind",
        }
    }
}

/// A manoeuvre command as written in a file (a scenario event, an automaton's `Command`): by
/// name. [`crate::manoeuvre::ManoeuvreLibrary::resolve`] turns it into the [`ResolvedCommand`]
/// the supervisor takes; traces record it in this form.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManoeuvreCommand {
    /// Name of the manoeuvre spec to start (a file stem under `automata/manoeuvres/`, e.g.
    /// `"assemble"`), or the kind's default name.
    pub manoeuvre: String,
    /// Named peer the manoeuvre is relative to (Assemble, Separate), if any.
    #[serde(default)]
    pub target: Option<String>,
    /// Berth or set-point offset [dx (m), dy (m), dψ (rad)], relative to the target in the
    /// target's frame (Assemble), or an absolute pose (DP), if any.
    #[serde(default)]
    pub offset: Option<[f64; 3]>,
}

/// A manoeuvre spec of a module's library, by position: a name resolved once, when a scenario
/// is assembled or an automaton bound, never looked up again (only a
/// [`crate::manoeuvre::ManoeuvreLibrary`] hands them out).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct SpecId(u16);

impl SpecId {
    /// The spec's index in its library (sorted by name).
    pub fn index(self) -> usize {
        self.0 as usize
    }

    pub(crate) fn from_index(i: usize) -> Self {
        Self(i as u16)
    }
}

/// A manoeuvre command with its names resolved: what the supervisor takes. Built from a
/// [`ManoeuvreCommand`] (the file shape) by [`crate::manoeuvre::ManoeuvreLibrary::resolve`], or
/// straight from ids by a bound protocol automaton.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ResolvedCommand {
    /// The spec to start.
    pub spec: SpecId,
    /// The peer the manoeuvre is relative to (Assemble, Separate), if any.
    pub target: Option<ModuleId>,
    /// Berth or set-point offset [dx (m), dy (m), dψ (rad)] (see [`ManoeuvreCommand::offset`]).
    pub offset: Option<[f64; 3]>,
}

/// Why the active manoeuvre changed.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum SwitchCause {
    /// A command was accepted.
    Command,
    /// The previous manoeuvre's termination condition held; the spec named this one next.
    Completed,
    /// An invariant of the previous manoeuvre failed; fell back to DP at the current pose.
    InvariantViolated(String),
}

/// An event out of a module's supervisor: what protocol automata react to. Manoeuvres are
/// [`SpecId`]s of the module's [`crate::manoeuvre::ManoeuvreLibrary`]; their names are rendered
/// only at the edge (the refusal record, the CLI), through the library
/// ([`crate::manoeuvre::ManoeuvreLibrary::name`]). A protocol instance maps the id to its
/// automaton's own manoeuvre id, resolved once when it is built.
#[derive(Clone, Debug, PartialEq)]
pub enum SupervisorEvent {
    /// A command was refused because a pre-condition failed (the condition is named).
    Refused {
        /// Manoeuvre that was requested.
        spec: SpecId,
        /// Why: the failing pre-condition as the supervisor explains it (with the values it
        /// saw), or why the manoeuvre could not be built (e.g. an unknown target).
        condition: String,
    },
    /// An invariant of the active manoeuvre failed; the supervisor fell back to DP.
    InvariantViolated {
        /// Manoeuvre that was active.
        spec: SpecId,
        /// The failing invariant, explained.
        condition: String,
    },
    /// The active manoeuvre's termination condition held.
    Complete {
        /// Manoeuvre that completed.
        spec: SpecId,
    },
    /// The active manoeuvre changed.
    Switched {
        /// Previous manoeuvre.
        from: SpecId,
        /// New manoeuvre.
        to: SpecId,
        /// Why.
        cause: SwitchCause,
    },
    /// The active manoeuvre is still running at its contract's `max_s` (raised once per
    /// command): the run has left the assumption `flotilla check --timed` proved under.
    ContractExceeded {
        /// Manoeuvre that is over its contract.
        spec: SpecId,
        /// Time since it started (s).
        elapsed_s: f64,
    },
}
