//! Scenario events as the hosts run them: [`ResolvedEvent`], its module an index and its
//! action a [`ResolvedAction`] (no file shape left: manoeuvre commands resolved to specs and
//! modules, random thruster failures drawn, durations and loads as numbers). Each action splits
//! into what the world does with it ([`apply_to_hull`]: loads, thruster and sensor faults) and
//! what the module's onboard stack is told ([`onboard_part`]: commands, operator commands,
//! thruster health, power). The simulator and `flotilla world`/`flotilla node` share both
//! functions, so an event means the same in one process and in many.

use crate::math::Vec3;
use crate::plant::sensor::SensorFaultKind;
use crate::protocol::instance::OperatorCommand;
use crate::types::{ModuleId, ResolvedCommand};
use crate::world::{Hull, WorldError};

/// A scenario event resolved (`sim::resolve`): when, for which module, what.
#[derive(Clone, Debug)]
pub(crate) struct ResolvedEvent {
    /// When (s).
    pub at_s: f64,
    /// The module, or `None`: every module.
    pub module: Option<ModuleId>,
    /// What.
    pub action: ResolvedAction,
}

/// What a resolved event does (the file shape is `sim::scenario::EventAction`; its
/// `FailRandomThruster` becomes one `FailThruster` per module at resolve time).
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum ResolvedAction {
    /// A manoeuvre command, its spec and peer resolved.
    Command(ResolvedCommand),
    /// An extra Earth-fixed load [N, N, N·m] for `duration_s` (s).
    Disturbance {
        /// How long (s), ≥ 0.
        duration_s: f64,
        /// The load [N, N, N·m].
        load: Vec3,
    },
    /// Thruster `k` fails.
    FailThruster(usize),
    /// Thruster `k` is restored.
    RestoreThruster(usize),
    /// Thruster `k` jams at its present thrust and angle.
    StuckThruster(usize),
    /// A sensor fault for `duration_s` (s).
    SensorFault {
        /// What the sensor does.
        kind: SensorFaultKind,
        /// How long (s), ≥ 0.
        duration_s: f64,
    },
    /// An operator command to the module's automaton, resolved against it (one event per
    /// module: an event for every module is split at resolve time).
    Operator(OperatorCommand),
    /// The module's computer stops for good.
    PowerLoss,
}

impl ResolvedAction {
    /// Whether [`apply_to_hull`] does anything with it (the zenoh world keeps only these).
    pub fn touches_hull(&self) -> bool {
        match self {
            Self::Disturbance { .. }
            | Self::FailThruster(_)
            | Self::RestoreThruster(_)
            | Self::StuckThruster(_)
            | Self::SensorFault { .. } => true,
            // the host stops actuating the hull (`Hull::actuate_unpowered`): not the hull's event
            Self::PowerLoss | Self::Command(_) | Self::Operator(_) => false,
        }
    }
}

/// The onboard part of an event: what the module's stack (its host) receives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum OnboardPart<'a> {
    /// Nothing onboard (a world-only event).
    None,
    /// A manoeuvre command, its names resolved at assembly.
    Command(ResolvedCommand),
    /// An operator command for the automaton.
    Operator(&'a OperatorCommand),
    /// Thruster `index` failed (`true`) or restored.
    Thruster(usize, bool),
    /// The module's computer stops.
    PowerLoss,
}

/// Apply the world's part of `action` at time `t_s` to `hull` (nothing where
/// [`ResolvedAction::touches_hull`] is false).
pub(crate) fn apply_to_hull(
    action: &ResolvedAction,
    hull: &mut Hull,
    t_s: f64,
) -> Result<(), WorldError> {
    match action {
        ResolvedAction::Disturbance { duration_s, load } => hull.add_load(t_s + duration_s, *load),
        ResolvedAction::FailThruster(k) => hull.set_thruster_failed(*k, true)?,
        ResolvedAction::RestoreThruster(k) => hull.set_thruster_failed(*k, false)?,
        ResolvedAction::StuckThruster(k) => hull.set_thruster_stuck(*k)?,
        ResolvedAction::SensorFault { kind, duration_s } => {
            hull.sensor_fault(*kind, t_s + duration_s)
        }
        ResolvedAction::PowerLoss | ResolvedAction::Command(_) | ResolvedAction::Operator(_) => {}
    }
    Ok(())
}

/// The onboard part of an event.
pub(crate) fn onboard_part(event: &ResolvedEvent) -> OnboardPart<'_> {
    match &event.action {
        ResolvedAction::Command(c) => OnboardPart::Command(*c),
        ResolvedAction::Operator(o) => OnboardPart::Operator(o),
        ResolvedAction::FailThruster(k) => OnboardPart::Thruster(*k, true),
        ResolvedAction::RestoreThruster(k) => OnboardPart::Thruster(*k, false),
        // the health monitor reports the jammed thruster as failed: allocate around it
        ResolvedAction::StuckThruster(k) => OnboardPart::Thruster(*k, true),
        ResolvedAction::PowerLoss => OnboardPart::PowerLoss,
        ResolvedAction::Disturbance { .. } | ResolvedAction::SensorFault { .. } => {
            OnboardPart::None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every action is the world's or the stack's (or both, thruster health): none is lost.
    #[test]
    fn every_action_has_a_world_or_an_onboard_part() {
        let command = ResolvedCommand {
            spec: crate::types::SpecId::from_index(0),
            target: None,
            offset: None,
        };
        let all = [
            ResolvedAction::Command(command),
            ResolvedAction::Disturbance {
                duration_s: 1.0,
                load: Vec3::new(1.0, 0.0, 0.0),
            },
            ResolvedAction::FailThruster(0),
            ResolvedAction::RestoreThruster(0),
            ResolvedAction::StuckThruster(0),
            ResolvedAction::SensorFault {
                kind: SensorFaultKind::Dropout,
                duration_s: 1.0,
            },
            ResolvedAction::Operator(OperatorCommand::Unknown("go".into())),
            ResolvedAction::PowerLoss,
        ];
        for a in all {
            let event = ResolvedEvent {
                at_s: 0.0,
                module: None,
                action: a.clone(),
            };
            let onboard = onboard_part(&event);
            assert!(
                a.touches_hull() || onboard != OnboardPart::None,
                "{a:?} does nothing"
            );
        }
    }
}
