//! Explaining a condition readably: the first failing leaf with its measured values (for
//! `Refused` / `InvariantViolated` events), and a short rendering of any condition.

use super::eval::{EvalEnv, Measure};
use super::{Condition, MAX_HELD_FOR, PeerRef, Timers};
use crate::manoeuvre::ManoeuvreError;
use std::fmt::Write as _;

impl Condition {
    /// Render the first failing leaf readably (for `Refused` / `InvariantViolated` events), or
    /// `None` if the condition holds. Reads the timers without advancing them: call after
    /// [`Condition::evaluate`]. Allocates: use only when reporting.
    pub fn explain(
        &self,
        env: &EvalEnv<'_>,
        timers: &Timers,
    ) -> Result<Option<String>, ManoeuvreError> {
        let mut cursor = 0;
        let mut out = String::new();
        let ok = self.explain_into(env, &timers.0, &mut cursor, &mut out)?;
        Ok(if ok { None } else { Some(out) })
    }

    fn explain_into(
        &self,
        env: &EvalEnv<'_>,
        timers: &[f64; MAX_HELD_FOR],
        cursor: &mut usize,
        out: &mut String,
    ) -> Result<bool, ManoeuvreError> {
        if !self.enabled() {
            *cursor += self.timer_count();
            return Ok(true);
        }
        match self {
            Condition::HeldFor {
                condition,
                duration_s,
                ..
            } => {
                let held = timers.get(*cursor).copied().unwrap_or(0.0);
                *cursor += 1;
                let mut inner = String::new();
                let inner_ok = condition.explain_into(env, timers, cursor, &mut inner)?;
                let ok = held >= *duration_s - 1e-6 * env.ctx.dt_s.get();
                if !ok {
                    let _ = write!(out, "HeldFor(duration_s: {duration_s}): held {held:.3} s");
                    if !inner_ok {
                        let _ = write!(out, "; {inner}");
                    }
                }
                Ok(ok)
            }
            Condition::All { of, .. } => {
                let mut all = true;
                for c in of {
                    let mut s = String::new();
                    let ok = c.explain_into(env, timers, cursor, &mut s)?;
                    if !ok && all {
                        out.push_str(&s);
                    }
                    all &= ok;
                }
                Ok(all)
            }
            Condition::Any { of, .. } => {
                let mut any = false;
                let mut parts = Vec::new();
                for c in of {
                    let mut s = String::new();
                    let ok = c.explain_into(env, timers, cursor, &mut s)?;
                    any |= ok;
                    parts.push(s);
                }
                if !any {
                    let _ = write!(out, "Any: none of [{}]", parts.join("; "));
                }
                Ok(any)
            }
            Condition::Not { condition, .. } => {
                let mut s = String::new();
                let inner_ok = condition.explain_into(env, timers, cursor, &mut s)?;
                if inner_ok {
                    let _ = write!(out, "Not: {} holds", condition.render());
                }
                Ok(!inner_ok)
            }
            leaf => {
                let (ok, m) = leaf.leaf(env)?;
                if !ok {
                    out.push_str(&leaf.render_with_env(env));
                    match m {
                        Measure::NoPeer => out.push_str(": nothing received from the peer"),
                        Measure::One(a, ua) => {
                            let _ = write!(out, ": {a:.4} {ua}");
                        }
                        Measure::Two(a, ua, b, ub) => {
                            let _ = write!(out, ": {a:.4} {ua}, {b:.4} {ub}");
                        }
                    }
                }
                Ok(ok)
            }
        }
    }

    fn render_with_env(&self, env: &EvalEnv<'_>) -> String {
        let peer = |p: &PeerRef| match p {
            PeerRef::Target => format!(
                "Target({})",
                env.target
                    .and_then(|m| env.ctx.peer_module(m))
                    .map_or("?", |v| v.name)
            ),
            PeerRef::Named(n) | PeerRef::Module { name: n, .. } => format!("\"{n}\""),
        };
        match self {
            Condition::SeparationFromPeerAbove { peer: p, m, .. } => {
                format!("SeparationFromPeerAbove(peer: {}, m: {m})", peer(p))
            }
            Condition::RelativePoseErrorBelow {
                peer: p,
                pos_m,
                yaw_rad,
                ..
            } => format!(
                "RelativePoseErrorBelow(peer: {}, pos_m: {pos_m}, yaw_rad: {yaw_rad})",
                peer(p)
            ),
            Condition::CommsFresherThan { peer: p, s, .. } => {
                format!("CommsFresherThan(peer: {}, s: {s})", peer(p))
            }
            Condition::NeighboursFresherThan { s, .. } => {
                format!("NeighboursFresherThan(s: {s})")
            }
            other => other.render(),
        }
    }

    /// A short readable rendering of the condition (RON-like, without `enabled`).
    pub fn render(&self) -> String {
        match self {
            Condition::PoseErrorBelow { pos_m, yaw_rad, .. } => {
                format!("PoseErrorBelow(pos_m: {pos_m}, yaw_rad: {yaw_rad})")
            }
            Condition::SpeedBelow {
                m_per_s,
                yaw_rate_rad_per_s,
                ..
            } => {
                format!("SpeedBelow(m_per_s: {m_per_s}, yaw_rate_rad_per_s: {yaw_rate_rad_per_s})")
            }
            Condition::HeldFor {
                condition,
                duration_s,
                ..
            } => format!("HeldFor({}, duration_s: {duration_s})", condition.render()),
            Condition::TimeInManoeuvreAbove { s, .. } => format!("TimeInManoeuvreAbove(s: {s})"),
            Condition::TimeInManoeuvreBelow { s, .. } => format!("TimeInManoeuvreBelow(s: {s})"),
            Condition::SeparationFromPeerAbove { peer, m, .. } => {
                format!("SeparationFromPeerAbove(peer: {peer:?}, m: {m})")
            }
            Condition::RelativePoseErrorBelow {
                peer,
                pos_m,
                yaw_rad,
                ..
            } => format!(
                "RelativePoseErrorBelow(peer: {peer:?}, pos_m: {pos_m}, yaw_rad: {yaw_rad})"
            ),
            Condition::CommsFresherThan { peer, s, .. } => {
                format!("CommsFresherThan(peer: {peer:?}, s: {s})")
            }
            Condition::NeighboursFresherThan { s, .. } => {
                format!("NeighboursFresherThan(s: {s})")
            }
            Condition::WindDirectionWithin { rad, .. } => {
                format!("WindDirectionWithin(rad: {rad})")
            }
            Condition::All { of, .. } => format!(
                "All[{}]",
                of.iter()
                    .map(Condition::render)
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            Condition::Any { of, .. } => format!(
                "Any[{}]",
                of.iter()
                    .map(Condition::render)
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            Condition::Not { condition, .. } => format!("Not({})", condition.render()),
        }
    }
}
