//! A scenario event split into what the world does with it (the hull: loads, thruster and
//! sensor faults, power) and what the module's onboard stack is told (commands, operator
//! commands, thruster health). The simulator and `flotilla world`/`flotilla node` share it, so
//! an event means the same in one process and in many.

use crate::math::Vec3;
use crate::sim::assemble::ResolvedEvent;
use crate::sim::scenario::EventAction;
use crate::types::ResolvedCommand;
use crate::world::{Hull, WorldError};

/// The onboard part of an event: what the module's stack (its host) receives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum OnboardPart<'a> {
    /// Nothing onboard (a world-only event).
    None,
    /// A manoeuvre command, its names resolved at assembly.
    Command(ResolvedCommand),
    /// An operator command for the automaton.
    Operator(&'a str),
    /// Thruster `index` failed (`true`) or restored.
    Thruster(usize, bool),
    /// The module's computer stops.
    PowerLoss,
}

/// Apply the world's part of `action` at time `t_s` to `hull`.
pub(crate) fn apply_to_hull(
    action: &EventAction,
    hull: &mut Hull,
    t_s: f64,
) -> Result<(), WorldError> {
    match action {
        EventAction::Disturbance { duration_s, load } => {
            hull.add_load(t_s + duration_s.get(), Vec3::from(*load));
        }
        EventAction::FailThruster(k) => hull.set_thruster_failed(*k, true)?,
        EventAction::RestoreThruster(k) => hull.set_thruster_failed(*k, false)?,
        EventAction::StuckThruster(k) => hull.set_thruster_stuck(*k)?,
        EventAction::SensorFault { kind, duration_s } => hull.sensor_fault(*kind, t_s + duration_s.get()),
        // the host stops actuating the hull (`Hull::actuate_unpowered`)
        EventAction::PowerLoss
        | EventAction::Command(_)
        | EventAction::Operator(_)
        // resolved into FailThruster events at assembly
        | EventAction::FailRandomThruster { .. } => {}
    }
    Ok(())
}

/// The onboard part of an event.
pub(crate) fn onboard_part(event: &ResolvedEvent) -> OnboardPart<'_> {
    match &event.action {
        EventAction::Command(_) => match event.command {
            Some(c) => OnboardPart::Command(c),
            None => OnboardPart::None, // never: assembly resolves every command
        },
        EventAction::Operator(o) => OnboardPart::Operator(o),
        EventAction::FailThruster(k) => OnboardPart::Thruster(*k, true),
        EventAction::RestoreThruster(k) => OnboardPart::Thruster(*k, false),
        // the health monitor reports the jammed thruster as failed: allocate around it
        EventAction::StuckThruster(k) => OnboardPart::Thruster(*k, true),
        EventAction::PowerLoss => OnboardPart::PowerLoss,
        EventAction::Disturbance { .. }
        | EventAction::SensorFault { .. }
        | EventAction::FailRandomThruster { .. } => OnboardPart::None,
    }
}
