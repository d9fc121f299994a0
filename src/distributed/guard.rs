//! Plausibility checks of wire input, pure functions and small per-link state: what a process
//! refuses before anything of a payload is applied ([`super::refusal::Reason`] says why).
//!
//! - [`check_command`]: an actuator command matches the hull's actuators (force or thrusters,
//!   and their count) and is within the vessel's limits (the force actuator's per-axis limit,
//!   each thruster's maximum thrust), finite;
//! - [`check_sent_to`]: the per-receiver message counts a command carries (the lock-step
//!   barrier's) never go down, never count messages to oneself, and grow at most
//!   [`MAX_SENDS_PER_TICK`] per receiver per tick;
//! - [`LinkGuard`]: per sender at a receiver, the per-link sequence of peer messages within a
//!   window of [`LINK_WINDOW`] above the next expected one, each accepted once (replays
//!   refused); the protocol message number at most [`NUMBER_WINDOW`] above the last accepted,
//!   so that one forged number cannot make the duplicate filter drop every later real message.

use crate::allocation::{MAX_THRUSTERS, ThrusterCommand};
use crate::math::all_finite;
use crate::onboard::ActuatorCommand;

use super::refusal::Reason;
use super::wire::WireActuator;

/// What a hull's actuators accept.
#[derive(Clone, Debug, PartialEq)]
pub enum ActuatorLimits {
    /// A force actuator with per-axis limits (N, N, N·m): `controller.force_limit`.
    Force([f64; 3]),
    /// Azimuth thrusters, each with its maximum thrust (N).
    Thrusters(Vec<f64>),
}

/// Relative slack on a limit (rounding of a saturated command).
const SLACK: f64 = 1e-9;

/// Largest |angle| of a thruster command (rad): four turns either way.
const MAX_ANGLE_RAD: f64 = 8.0 * std::f64::consts::PI;

fn within(x: f64, limit: f64) -> bool {
    x.is_finite() && x.abs() <= limit * (1.0 + SLACK) + 1e-12
}

/// The command, if it fits `limits`.
pub fn check_command(a: &WireActuator, limits: &ActuatorLimits) -> Result<ActuatorCommand, Reason> {
    match (a, limits) {
        (WireActuator::Force(t), ActuatorLimits::Force(l)) => {
            if !all_finite(t) {
                return Err(Reason::ImplausibleCommand);
            }
            if !(within(t.x, l[0]) && within(t.y, l[1]) && within(t.z, l[2])) {
                return Err(Reason::ImplausibleCommand);
            }
            Ok(ActuatorCommand::Force(*t))
        }
        (WireActuator::Thrusters(v), ActuatorLimits::Thrusters(max)) => {
            if v.len() != max.len() || v.len() > MAX_THRUSTERS {
                return Err(Reason::ActuatorKind);
            }
            let ok = v.iter().zip(max).all(|(c, &m)| {
                within(c.thrust_n, m)
                    && c.angle_rad.is_finite()
                    && c.angle_rad.abs() <= MAX_ANGLE_RAD
            });
            if !ok {
                return Err(Reason::ImplausibleCommand);
            }
            let mut commands = [ThrusterCommand::default(); MAX_THRUSTERS];
            commands[..v.len()].copy_from_slice(v);
            Ok(ActuatorCommand::Thrusters {
                count: v.len(),
                commands,
            })
        }
        _ => Err(Reason::ActuatorKind),
    }
}

/// The most messages (protocol messages, their duplicates, state broadcasts) a node publishes
/// to one receiver in one tick.
pub const MAX_SENDS_PER_TICK: u32 = 64;

/// Check node `me`'s new `sent_to` against the last accepted `prev`, `ticks` ticks later.
pub fn check_sent_to(prev: &[u32], new: &[u32], me: usize, ticks: u64) -> Result<(), Reason> {
    if new.len() != prev.len() {
        return Err(Reason::WrongLength);
    }
    let most = u64::from(MAX_SENDS_PER_TICK) * ticks.max(1);
    for (j, (&p, &q)) in prev.iter().zip(new).enumerate() {
        if (j == me && q != 0) || q < p || u64::from(q - p) > most {
            return Err(Reason::SentTo);
        }
    }
    Ok(())
}

/// How far above the next expected per-link sequence a peer message may be (reordering).
pub const LINK_WINDOW: u32 = 128;

/// How far above the last protocol number accepted from a sender the next may be.
pub const NUMBER_WINDOW: u64 = 256;

/// Per sender, at a receiver: the per-link sequences seen and the last protocol number.
#[derive(Clone, Debug, Default)]
pub struct LinkGuard {
    /// Every sequence below this has been accepted.
    next: u32,
    /// Bit i: `next + 1 + i` accepted (out of order).
    seen: u128,
    /// Largest protocol number accepted.
    number: u64,
}

impl LinkGuard {
    /// Accept a peer message with per-link sequence `seq` (and, for a protocol message, the
    /// sender's number for it).
    pub fn accept(&mut self, seq: u32, number: Option<u64>) -> Result<(), Reason> {
        if seq < self.next {
            return Err(Reason::Replay);
        }
        let off = seq - self.next;
        if off >= LINK_WINDOW {
            return Err(Reason::LinkWindow);
        }
        if off > 0 && self.seen & (1u128 << (off - 1)) != 0 {
            return Err(Reason::Replay);
        }
        if let Some(k) = number
            && k > self.number.saturating_add(NUMBER_WINDOW)
        {
            return Err(Reason::NumberWindow);
        }
        if off == 0 {
            self.next += 1;
            while self.seen & 1 != 0 {
                self.seen >>= 1;
                self.next += 1;
            }
            self.seen >>= 1;
        } else {
            self.seen |= 1u128 << (off - 1);
        }
        if let Some(k) = number {
            self.number = self.number.max(k);
        }
        Ok(())
    }

    /// The sender was lost: a restarted process numbers from the start again.
    pub fn reset(&mut self) {
        *self = LinkGuard::default();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::allocation::ThrusterState;
    use crate::math::Vec3;

    #[test]
    fn commands_beyond_the_limits_or_of_the_wrong_kind_are_refused() {
        let f = ActuatorLimits::Force([6.0, 6.0, 3.0]);
        let ok = WireActuator::Force(Vec3::new(6.0, -6.0, 3.0));
        assert!(check_command(&ok, &f).is_ok());
        for bad in [
            Vec3::new(50.0, 0.0, 0.0),
            Vec3::new(1e6, 0.0, 0.0),
            Vec3::new(0.0, 0.0, -3.1),
            Vec3::new(f64::NAN, 0.0, 0.0),
            Vec3::new(0.0, f64::INFINITY, 0.0),
        ] {
            assert_eq!(
                check_command(&WireActuator::Force(bad), &f),
                Err(Reason::ImplausibleCommand)
            );
        }
        assert_eq!(
            check_command(&WireActuator::Thrusters(vec![]), &f),
            Err(Reason::ActuatorKind)
        );
        let t = ActuatorLimits::Thrusters(vec![2.0, 2.0]);
        let c = |thrust_n: f64, angle_rad: f64| ThrusterState {
            thrust_n,
            angle_rad,
        };
        assert!(
            check_command(
                &WireActuator::Thrusters(vec![c(2.0, 1.0), c(-1.0, -3.0)]),
                &t
            )
            .is_ok()
        );
        assert_eq!(
            check_command(&WireActuator::Thrusters(vec![c(2.0, 1.0)]), &t),
            Err(Reason::ActuatorKind)
        );
        assert_eq!(
            check_command(&WireActuator::Thrusters(vec![c(2.5, 1.0), c(0.0, 0.0)]), &t),
            Err(Reason::ImplausibleCommand)
        );
        assert_eq!(
            check_command(&WireActuator::Thrusters(vec![c(0.0, 1e9), c(0.0, 0.0)]), &t),
            Err(Reason::ImplausibleCommand)
        );
        assert_eq!(check_command(&ok, &t), Err(Reason::ActuatorKind));
    }

    #[test]
    fn sent_to_never_goes_down_nor_jumps() {
        let prev = [0, 0, 5];
        assert!(check_sent_to(&prev, &[3, 0, 5], 1, 1).is_ok());
        assert_eq!(check_sent_to(&prev, &[3, 1, 5], 1, 1), Err(Reason::SentTo));
        assert_eq!(check_sent_to(&prev, &[0, 0, 4], 1, 1), Err(Reason::SentTo));
        assert_eq!(
            check_sent_to(&prev, &[1_000_000_000, 0, 5], 1, 1),
            Err(Reason::SentTo)
        );
        assert!(check_sent_to(&prev, &[640, 0, 5], 1, 10).is_ok());
        assert_eq!(
            check_sent_to(&prev, &[0, 0], 1, 1),
            Err(Reason::WrongLength)
        );
    }

    #[test]
    fn link_guard_refuses_replays_far_sequences_and_far_numbers() {
        let mut g = LinkGuard::default();
        assert!(g.accept(0, None).is_ok());
        assert_eq!(g.accept(0, None), Err(Reason::Replay));
        // out of order within the window, each once
        assert!(g.accept(2, Some(3)).is_ok());
        assert_eq!(g.accept(2, Some(3)), Err(Reason::Replay));
        assert!(g.accept(1, Some(2)).is_ok());
        assert_eq!(g.accept(1, None), Err(Reason::Replay));
        assert_eq!(g.accept(u32::MAX, None), Err(Reason::LinkWindow));
        assert_eq!(g.accept(3 + LINK_WINDOW, None), Err(Reason::LinkWindow));
        // one forged number far above is refused and does not move the window
        assert_eq!(g.accept(3, Some(u64::MAX)), Err(Reason::NumberWindow));
        assert_eq!(g.accept(3, Some(1_000_000)), Err(Reason::NumberWindow));
        assert!(g.accept(3, Some(4)).is_ok());
        assert!(g.accept(4, Some(4 + NUMBER_WINDOW)).is_ok());
        g.reset();
        assert!(g.accept(0, Some(1)).is_ok());
    }
}
