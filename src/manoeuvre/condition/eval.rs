//! Evaluating a condition on one step's context: leaf tests, combinators, `HeldFor` timers.

use super::{Condition, MAX_HELD_FOR, PeerRef, Timers};
use crate::manoeuvre::{ManoeuvreContext, ManoeuvreError};
use crate::math::{Vec3, hypot_below, pose_error, rotation, wrap_angle};
use crate::types::{ModuleId, PeerState};

/// What a condition is evaluated against: the step context plus the manoeuvre's own data.
#[derive(Clone, Copy, Debug)]
pub struct EvalEnv<'a> {
    /// The step context.
    pub ctx: &'a ManoeuvreContext<'a>,
    /// Time since the manoeuvre was entered (s); 0 for pre-conditions.
    pub time_in_manoeuvre_s: f64,
    /// The manoeuvre's goal pose (m, m, rad).
    pub goal: Vec3,
    /// The manoeuvre's target peer, by module, if any (resolved when the manoeuvre was built).
    pub target: Option<ModuleId>,
    /// The manoeuvre's berth offset in the target's frame (m, m, rad).
    pub berth_offset: Vec3,
}

impl EvalEnv<'_> {
    /// The state last received from the peer `p` names, found by module (an id comparison,
    /// never a name lookup): the target, or a peer the resolve step turned into its module
    /// ([`Condition::resolve_peers`]).
    fn peer(&self, p: &PeerRef) -> Result<Option<PeerState>, ManoeuvreError> {
        let v = match p {
            PeerRef::Target => {
                let m = self.target.ok_or(ManoeuvreError::NoTarget)?;
                self.ctx
                    .peer_module(m)
                    .ok_or_else(|| ManoeuvreError::UnknownPeer(format!("module #{m}")))?
            }
            PeerRef::Named(n) => {
                // a file shape: the resolve step turned every name into its module before
                // anything ran, so a name here is a broken invariant
                debug_assert!(false, "peer '{n}' is not resolved to a module");
                return Err(ManoeuvreError::UnknownPeer(n.clone()));
            }
            PeerRef::Module { index, name } => self
                .ctx
                .peer_module(*index)
                .ok_or_else(|| ManoeuvreError::UnknownPeer(name.clone()))?,
        };
        Ok(v.state)
    }
}

/// Result of a leaf test: satisfied, and a measured value for the explanation.
pub(super) enum Measure {
    /// Nothing received from the named peer.
    NoPeer,
    /// One measured number.
    One(f64, &'static str),
    /// Two measured numbers.
    Two(f64, &'static str, f64, &'static str),
}

impl Condition {
    /// Evaluate, advancing `HeldFor` timers by `env.ctx.dt_s`. Errors: a peer the host does not
    /// list (or one still by name: [`Condition::resolve_peers`] was not run), or `Target` when
    /// the manoeuvre has none.
    pub fn evaluate(&self, env: &EvalEnv<'_>, timers: &mut Timers) -> Result<bool, ManoeuvreError> {
        let mut cursor = 0;
        self.eval(env, &mut timers.0, &mut cursor)
    }

    fn eval(
        &self,
        env: &EvalEnv<'_>,
        timers: &mut [f64; MAX_HELD_FOR],
        cursor: &mut usize,
    ) -> Result<bool, ManoeuvreError> {
        if !self.enabled() {
            let n = self.timer_count();
            for t in timers.iter_mut().skip(*cursor).take(n) {
                *t = 0.0;
            }
            *cursor += n;
            return Ok(true);
        }
        match self {
            Condition::HeldFor {
                condition,
                duration_s,
                ..
            } => {
                let me = *cursor;
                *cursor += 1;
                let inner = condition.eval(env, timers, cursor)?;
                let slot = timers.get_mut(me).ok_or_else(|| {
                    ManoeuvreError::Invalid(format!("more than {MAX_HELD_FOR} HeldFor timers"))
                })?;
                *slot = if inner {
                    *slot + env.ctx.dt_s.get()
                } else {
                    0.0
                };
                // Tolerance of a millionth of a step against float accumulation.
                Ok(*slot >= *duration_s - 1e-6 * env.ctx.dt_s.get())
            }
            Condition::All { of, .. } => {
                let mut all = true;
                for c in of {
                    all &= c.eval(env, timers, cursor)?;
                }
                Ok(all)
            }
            Condition::Any { of, .. } => {
                let mut any = false;
                for c in of {
                    any |= c.eval(env, timers, cursor)?;
                }
                Ok(any)
            }
            Condition::Not { condition, .. } => Ok(!condition.eval(env, timers, cursor)?),
            leaf => leaf.holds(env),
        }
    }

    /// A leaf's verdict alone, the per-step path: the same answer as `self.leaf(env)?.0`
    /// without building the measurement (and, for the distance tests, without `hypot`:
    /// [`hypot_below`] decides on the squares unless they are within 0.1 % of the bound).
    #[inline]
    pub(super) fn holds(&self, env: &EvalEnv<'_>) -> Result<bool, ManoeuvreError> {
        let ctx = env.ctx;
        Ok(match self {
            Condition::PoseErrorBelow { pos_m, yaw_rad, .. } => {
                let e = pose_error(&ctx.eta, &env.goal);
                hypot_below(e.x, e.y, *pos_m) && e.z.abs() < *yaw_rad
            }
            Condition::SpeedBelow {
                m_per_s,
                yaw_rate_rad_per_s,
                ..
            } => hypot_below(ctx.nu.x, ctx.nu.y, *m_per_s) && ctx.nu.z.abs() < *yaw_rate_rad_per_s,
            Condition::NeighboursFresherThan { s, .. } => {
                let oldest = oldest_neighbour_age_s(ctx);
                oldest.is_finite() && oldest < *s
            }
            other => other.leaf(env)?.0,
        })
    }

    /// Evaluate a leaf: (satisfied, measurement).
    pub(super) fn leaf(&self, env: &EvalEnv<'_>) -> Result<(bool, Measure), ManoeuvreError> {
        let ctx = env.ctx;
        Ok(match self {
            Condition::PoseErrorBelow { pos_m, yaw_rad, .. } => {
                let e = pose_error(&ctx.eta, &env.goal);
                let d = e.x.hypot(e.y);
                (
                    d < *pos_m && e.z.abs() < *yaw_rad,
                    Measure::Two(d, "m", e.z.abs(), "rad"),
                )
            }
            Condition::SpeedBelow {
                m_per_s,
                yaw_rate_rad_per_s,
                ..
            } => {
                let s = ctx.nu.x.hypot(ctx.nu.y);
                let r = ctx.nu.z.abs();
                (
                    s < *m_per_s && r < *yaw_rate_rad_per_s,
                    Measure::Two(s, "m/s", r, "rad/s"),
                )
            }
            Condition::TimeInManoeuvreAbove { s, .. } => (
                env.time_in_manoeuvre_s > *s,
                Measure::One(env.time_in_manoeuvre_s, "s"),
            ),
            Condition::TimeInManoeuvreBelow { s, .. } => (
                env.time_in_manoeuvre_s < *s,
                Measure::One(env.time_in_manoeuvre_s, "s"),
            ),
            Condition::SeparationFromPeerAbove { peer, m, .. } => match env.peer(peer)? {
                None => (false, Measure::NoPeer),
                Some(p) => {
                    let d = (ctx.eta.x - p.eta.x).hypot(ctx.eta.y - p.eta.y);
                    (d > *m, Measure::One(d, "m"))
                }
            },
            Condition::RelativePoseErrorBelow {
                peer,
                offset,
                pos_m,
                yaw_rad,
                ..
            } => match env.peer(peer)? {
                None => (false, Measure::NoPeer),
                Some(p) => {
                    let off = offset.map(Vec3::from).unwrap_or(env.berth_offset);
                    let desired = compose(&p.eta, &off);
                    let e = pose_error(&ctx.eta, &desired);
                    let d = e.x.hypot(e.y);
                    (
                        d < *pos_m && e.z.abs() < *yaw_rad,
                        Measure::Two(d, "m", e.z.abs(), "rad"),
                    )
                }
            },
            Condition::CommsFresherThan { peer, s, .. } => match env.peer(peer)? {
                None => (false, Measure::NoPeer),
                Some(p) => {
                    let age = ctx.t_s - p.stamp_s;
                    (age < *s, Measure::One(age, "s old"))
                }
            },
            Condition::NeighboursFresherThan { s, .. } => {
                let oldest = oldest_neighbour_age_s(ctx);
                if oldest.is_finite() {
                    (
                        oldest < *s,
                        Measure::One(oldest, "s old (oldest neighbour)"),
                    )
                } else {
                    (false, Measure::NoPeer)
                }
            }
            Condition::WindDirectionWithin { rad, .. } => {
                let a = wrap_angle(ctx.wind_from_rad - ctx.eta.z).abs();
                (a <= *rad, Measure::One(a, "rad off the bow"))
            }
            // Combinators are handled by `eval`; treated as satisfied here.
            _ => (true, Measure::One(0.0, "")),
        })
    }
}

/// The age (s) of the oldest neighbour state, infinite if one was never received; a neighbour
/// the host declared lost is out of the formation and not counted (`NeighboursFresherThan`).
fn oldest_neighbour_age_s(ctx: &ManoeuvreContext<'_>) -> f64 {
    ctx.peers
        .iter()
        .filter(|p| !p.lost)
        .map(|p| p.state.map_or(f64::INFINITY, |st| ctx.t_s - st.stamp_s))
        .fold(0.0, f64::max)
}

/// Compose a pose with an offset in its own frame: [p + R(ψ)·o_xy, ψ + o_ψ] (heading wrapped).
pub fn compose(pose: &Vec3, offset: &Vec3) -> Vec3 {
    let r = rotation(pose.z) * Vec3::new(offset.x, offset.y, 0.0);
    Vec3::new(pose.x + r.x, pose.y + r.y, wrap_angle(pose.z + offset.z))
}
