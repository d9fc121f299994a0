//! The typed condition vocabulary of manoeuvre specs (pre-conditions, invariants, termination).
//!
//! Every condition carries an `enabled` switch (default `true`); **a disabled condition is
//! treated as satisfied** (it evaluates to `true` and its sub-conditions are not evaluated; their
//! `HeldFor` timers are reset). So `Not(condition: X(enabled: false))` is *false*, and disabling
//! a whole `All`/`Any` switches the group off.
//!
//! Evaluation walks the whole tree without short-circuiting, so every `HeldFor` timer advances
//! each step. `HeldFor` timers live outside the tree, in a fixed-size [`Timers`] array owned by
//! the active manoeuvre (its state-local data), numbered in pre-order.

use super::ManoeuvreError;
use crate::types::ModuleId;
use serde::{Deserialize, Serialize};

/// Maximum number of `HeldFor` nodes in one condition list (validated on load).
pub const MAX_HELD_FOR: usize = 8;

/// `HeldFor` timers of one condition list (s held so far), numbered in pre-order.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Timers(pub [f64; MAX_HELD_FOR]);

/// The peer a condition is about. `Debug` prints the file form (a resolved peer as the
/// `Named` it was written as), so explanations read the same before and after resolving.
#[derive(Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum PeerRef {
    /// The manoeuvre's target peer (from the command or the spec's parameters).
    Target,
    /// A peer by name: the file shape only. [`Condition::resolve_peers`] turns it into
    /// [`PeerRef::Module`] when the scenario is resolved, before anything runs; evaluation
    /// never looks a name up (a `Named` left at run time is an error, and a debug assertion).
    Named(String),
    /// A named peer resolved to its module once, when the scenario was assembled
    /// ([`Condition::resolve_peers`]): found among the peer views by module, not by name. Not
    /// written in files.
    #[serde(skip)]
    Module {
        /// The peer's module index.
        index: ModuleId,
        /// Its name (explanations and errors say it).
        name: String,
    },
}

impl std::fmt::Debug for PeerRef {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PeerRef::Target => f.write_str("Target"),
            PeerRef::Named(n) | PeerRef::Module { name: n, .. } => {
                f.debug_tuple("Named").field(n).finish()
            }
        }
    }
}

fn yes() -> bool {
    true
}

/// One condition of the vocabulary. All thresholds are strict (`<`, `>`) unless said otherwise.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Condition {
    /// Own pose within `pos_m` (planar distance) and `yaw_rad` of the manoeuvre's goal pose (the
    /// end point of its reference: the DP set point, the berth, the slot, ...).
    PoseErrorBelow {
        /// Position tolerance (m).
        pos_m: f64,
        /// Heading tolerance (rad).
        yaw_rad: f64,
        /// Switch; disabled = satisfied.
        #[serde(default = "yes")]
        enabled: bool,
    },
    /// Own planar speed √(u²+v²) below `m_per_s` and |r| below `yaw_rate_rad_per_s`.
    SpeedBelow {
        /// Planar speed bound (m/s).
        m_per_s: f64,
        /// Yaw-rate bound (rad/s).
        yaw_rate_rad_per_s: f64,
        /// Switch; disabled = satisfied.
        #[serde(default = "yes")]
        enabled: bool,
    },
    /// `condition` has held continuously for at least `duration_s` (≥). The timer advances by
    /// `dt` while the inner condition holds and resets to 0 when it does not.
    HeldFor {
        /// The inner condition.
        condition: Box<Condition>,
        /// Required duration (s).
        duration_s: f64,
        /// Switch; disabled = satisfied.
        #[serde(default = "yes")]
        enabled: bool,
    },
    /// Time since the manoeuvre was entered is above `s`.
    TimeInManoeuvreAbove {
        /// Time (s).
        s: f64,
        /// Switch; disabled = satisfied.
        #[serde(default = "yes")]
        enabled: bool,
    },
    /// Time since the manoeuvre was entered is below `s`.
    TimeInManoeuvreBelow {
        /// Time (s).
        s: f64,
        /// Switch; disabled = satisfied.
        #[serde(default = "yes")]
        enabled: bool,
    },
    /// Planar distance between own centre and the peer's last received centre above `m`.
    /// False when nothing was received from the peer.
    SeparationFromPeerAbove {
        /// The peer.
        peer: PeerRef,
        /// Distance (m).
        m: f64,
        /// Switch; disabled = satisfied.
        #[serde(default = "yes")]
        enabled: bool,
    },
    /// Own pose within `pos_m` / `yaw_rad` of the peer's pose composed with `offset` (in the
    /// peer's frame): desired = [p + R(ψ_p)·offset_xy, ψ_p + offset_ψ]. `offset` defaults to the
    /// manoeuvre's berth offset. False when nothing was received from the peer.
    RelativePoseErrorBelow {
        /// The peer.
        peer: PeerRef,
        /// Offset [dx (m), dy (m), dψ (rad)] in the peer's frame; `None` = the berth offset.
        #[serde(default)]
        offset: Option<[f64; 3]>,
        /// Position tolerance (m).
        pos_m: f64,
        /// Heading tolerance (rad).
        yaw_rad: f64,
        /// Switch; disabled = satisfied.
        #[serde(default = "yes")]
        enabled: bool,
    },
    /// The last state received from the peer is younger than `s` (t − stamp < s). False when
    /// nothing was received.
    CommsFresherThan {
        /// The peer.
        peer: PeerRef,
        /// Age bound (s).
        s: f64,
        /// Switch; disabled = satisfied.
        #[serde(default = "yes")]
        enabled: bool,
    },
    /// Every neighbour's last received state is younger than `s` (t − stamp < s); false if a
    /// neighbour was never heard from, true for a module without neighbours. The comms-loss
    /// invariant of coordinated DP (issue 12).
    NeighboursFresherThan {
        /// Age bound (s).
        s: f64,
        /// Switch; disabled = satisfied.
        #[serde(default = "yes")]
        enabled: bool,
    },
    /// The wind comes from within `rad` of own heading: |wrap(wind_from − ψ)| ≤ `rad` (heading
    /// into the wind).
    WindDirectionWithin {
        /// Angle bound (rad).
        rad: f64,
        /// Switch; disabled = satisfied.
        #[serde(default = "yes")]
        enabled: bool,
    },
    /// Every condition of `of` holds (empty: true).
    All {
        /// The conditions.
        of: Vec<Condition>,
        /// Switch; disabled = satisfied.
        #[serde(default = "yes")]
        enabled: bool,
    },
    /// At least one condition of `of` holds (empty: false).
    Any {
        /// The conditions.
        of: Vec<Condition>,
        /// Switch; disabled = satisfied.
        #[serde(default = "yes")]
        enabled: bool,
    },
    /// `condition` does not hold.
    Not {
        /// The negated condition.
        condition: Box<Condition>,
        /// Switch; disabled = satisfied.
        #[serde(default = "yes")]
        enabled: bool,
    },
}

impl Condition {
    /// The `enabled` switch.
    pub fn enabled(&self) -> bool {
        match self {
            Condition::PoseErrorBelow { enabled, .. }
            | Condition::SpeedBelow { enabled, .. }
            | Condition::HeldFor { enabled, .. }
            | Condition::TimeInManoeuvreAbove { enabled, .. }
            | Condition::TimeInManoeuvreBelow { enabled, .. }
            | Condition::SeparationFromPeerAbove { enabled, .. }
            | Condition::RelativePoseErrorBelow { enabled, .. }
            | Condition::CommsFresherThan { enabled, .. }
            | Condition::NeighboursFresherThan { enabled, .. }
            | Condition::WindDirectionWithin { enabled, .. }
            | Condition::All { enabled, .. }
            | Condition::Any { enabled, .. }
            | Condition::Not { enabled, .. } => *enabled,
        }
    }

    /// Number of `HeldFor` nodes in this tree (timers it needs).
    pub fn timer_count(&self) -> usize {
        match self {
            Condition::HeldFor { condition, .. } => 1 + condition.timer_count(),
            Condition::Not { condition, .. } => condition.timer_count(),
            Condition::All { of, .. } | Condition::Any { of, .. } => {
                of.iter().map(Condition::timer_count).sum()
            }
            _ => 0,
        }
    }

    /// True if the tree contains a `HeldFor` node.
    pub fn has_timer(&self) -> bool {
        self.timer_count() > 0
    }

    /// Resolve every [`PeerRef::Named`] in the tree to its module with `module_of` (the fleet's
    /// names), once, before anything runs: evaluation then finds the peer by module. A name
    /// `module_of` does not know is an error naming it.
    pub fn resolve_peers(
        &mut self,
        module_of: &impl Fn(&str) -> Option<ModuleId>,
    ) -> Result<(), ManoeuvreError> {
        match self {
            Condition::SeparationFromPeerAbove { peer, .. }
            | Condition::RelativePoseErrorBelow { peer, .. }
            | Condition::CommsFresherThan { peer, .. } => {
                if let PeerRef::Named(n) = peer {
                    let index =
                        module_of(n).ok_or_else(|| ManoeuvreError::UnknownPeer(n.clone()))?;
                    *peer = PeerRef::Module {
                        index,
                        name: std::mem::take(n),
                    };
                }
                Ok(())
            }
            Condition::HeldFor { condition, .. } | Condition::Not { condition, .. } => {
                condition.resolve_peers(module_of)
            }
            Condition::All { of, .. } | Condition::Any { of, .. } => {
                of.iter_mut().try_for_each(|c| c.resolve_peers(module_of))
            }
            _ => Ok(()),
        }
    }

    /// True if the tree refers to [`PeerRef::Target`].
    pub fn uses_target(&self) -> bool {
        match self {
            Condition::SeparationFromPeerAbove { peer, .. }
            | Condition::RelativePoseErrorBelow { peer, .. }
            | Condition::CommsFresherThan { peer, .. } => *peer == PeerRef::Target,
            Condition::HeldFor { condition, .. } | Condition::Not { condition, .. } => {
                condition.uses_target()
            }
            Condition::All { of, .. } | Condition::Any { of, .. } => {
                of.iter().any(Condition::uses_target)
            }
            _ => false,
        }
    }

    /// Check the values (finite, non-negative, at most [`MAX_HELD_FOR`] timers). `at` names the
    /// position in the file (e.g. `invariants[0]`); the error message names the value.
    pub fn validate(&self, at: &str) -> Result<(), String> {
        if self.timer_count() > MAX_HELD_FOR {
            return Err(format!(
                "{at}: {} HeldFor nodes (at most {MAX_HELD_FOR})",
                self.timer_count()
            ));
        }
        self.validate_values(at)
    }

    fn validate_values(&self, at: &str) -> Result<(), String> {
        let nonneg = |field: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(format!(
                    "{at}.{}.{field} = {v} (must be finite and ≥ 0)",
                    self.tag()
                ))
            }
        };
        let peer_ok = |p: &PeerRef| match p {
            PeerRef::Named(n) if n.trim().is_empty() => {
                Err(format!("{at}.{}.peer: empty peer name", self.tag()))
            }
            _ => Ok(()),
        };
        match self {
            Condition::PoseErrorBelow { pos_m, yaw_rad, .. } => {
                nonneg("pos_m", *pos_m)?;
                nonneg("yaw_rad", *yaw_rad)
            }
            Condition::SpeedBelow {
                m_per_s,
                yaw_rate_rad_per_s,
                ..
            } => {
                nonneg("m_per_s", *m_per_s)?;
                nonneg("yaw_rate_rad_per_s", *yaw_rate_rad_per_s)
            }
            Condition::HeldFor {
                condition,
                duration_s,
                ..
            } => {
                nonneg("duration_s", *duration_s)?;
                condition.validate_values(&format!("{at}.HeldFor.condition"))
            }
            Condition::TimeInManoeuvreAbove { s, .. }
            | Condition::TimeInManoeuvreBelow { s, .. } => nonneg("s", *s),
            Condition::SeparationFromPeerAbove { peer, m, .. } => {
                peer_ok(peer)?;
                nonneg("m", *m)
            }
            Condition::RelativePoseErrorBelow {
                peer,
                offset,
                pos_m,
                yaw_rad,
                ..
            } => {
                peer_ok(peer)?;
                if let Some(o) = offset
                    && let Some(x) = o.iter().find(|x| !x.is_finite())
                {
                    return Err(format!(
                        "{at}.RelativePoseErrorBelow.offset contains {x} (must be finite)"
                    ));
                }
                nonneg("pos_m", *pos_m)?;
                nonneg("yaw_rad", *yaw_rad)
            }
            Condition::CommsFresherThan { peer, s, .. } => {
                peer_ok(peer)?;
                nonneg("s", *s)
            }
            Condition::NeighboursFresherThan { s, .. } => nonneg("s", *s),
            Condition::WindDirectionWithin { rad, .. } => nonneg("rad", *rad),
            Condition::All { of, .. } | Condition::Any { of, .. } => {
                for (i, c) in of.iter().enumerate() {
                    c.validate_values(&format!("{at}.{}.of[{i}]", self.tag()))?;
                }
                Ok(())
            }
            Condition::Not { condition, .. } => {
                condition.validate_values(&format!("{at}.Not.condition"))
            }
        }
    }

    fn tag(&self) -> &'static str {
        match self {
            Condition::PoseErrorBelow { .. } => "PoseErrorBelow",
            Condition::SpeedBelow { .. } => "SpeedBelow",
            Condition::HeldFor { .. } => "HeldFor",
            Condition::TimeInManoeuvreAbove { .. } => "TimeInManoeuvreAbove",
            Condition::TimeInManoeuvreBelow { .. } => "TimeInManoeuvreBelow",
            Condition::SeparationFromPeerAbove { .. } => "SeparationFromPeerAbove",
            Condition::RelativePoseErrorBelow { .. } => "RelativePoseErrorBelow",
            Condition::CommsFresherThan { .. } => "CommsFresherThan",
            Condition::NeighboursFresherThan { .. } => "NeighboursFresherThan",
            Condition::WindDirectionWithin { .. } => "WindDirectionWithin",
            Condition::All { .. } => "All",
            Condition::Any { .. } => "Any",
            Condition::Not { .. } => "Not",
        }
    }
}

mod eval;
mod explain;

pub use eval::{EvalEnv, compose};

#[cfg(test)]
mod tests {
    use super::*;
    use crate::manoeuvre::{ManoeuvreContext, ManoeuvreError, PeerView};
    use crate::math::Vec3;
    use crate::types::{ModuleId, PeerState};

    /// The fleet the test peers belong to (m2 and m3 are this module's peers).
    const FLEET: [&str; 4] = ["m1", "m2", "m3", "m4"];
    fn module_of(n: &str) -> Option<ModuleId> {
        FLEET.iter().position(|m| *m == n).map(ModuleId::new)
    }
    /// `c` with its named peers resolved to modules of [`FLEET`], as the config stage does.
    fn resolved(mut c: Condition) -> Condition {
        c.resolve_peers(&module_of).unwrap();
        c
    }

    fn ctx<'a>(peers: &'a [PeerView<'a>]) -> ManoeuvreContext<'a> {
        ManoeuvreContext {
            t_s: 10.0,
            dt_s: crate::units::TimeStep::new(0.1).unwrap(),
            eta: Vec3::new(1.0, 2.0, 0.1),
            nu: Vec3::new(0.03, 0.04, 0.002),
            peers,
            wind_from_rad: 0.3,
            wind_speed_m_per_s: 5.0,
            slot: None,
        }
    }
    fn env<'a>(c: &'a ManoeuvreContext<'a>) -> EvalEnv<'a> {
        EvalEnv {
            ctx: c,
            time_in_manoeuvre_s: 4.0,
            goal: Vec3::new(1.0, 2.03, 0.1),
            target: Some(ModuleId::new(1)), // m2
            berth_offset: Vec3::new(-2.0, 0.0, 0.0),
        }
    }
    fn eval1(c: &Condition, e: &EvalEnv<'_>) -> bool {
        c.evaluate(e, &mut Timers::default()).unwrap()
    }
    fn peers() -> Vec<PeerView<'static>> {
        vec![
            PeerView {
                module: ModuleId::new(1),
                name: "m2",
                // Peer at (4, 2) heading π/2: berth offset (−2, 0) in its frame is (4, 0).
                state: Some(PeerState {
                    eta: Vec3::new(4.0, 2.0, std::f64::consts::FRAC_PI_2),
                    nu: Vec3::zeros(),
                    stamp_s: 9.5,
                }),
                lost: false,
            },
            PeerView {
                module: ModuleId::new(2),
                name: "m3",
                state: None,
                lost: false,
            },
        ]
    }

    /// The per-step verdict (`holds`, decided on squares) is the explaining path's (`leaf`,
    /// with `hypot`) for the leaves it has a fast path for: bounds swept across the measured
    /// values, down to one ulp either side, and peers fresh, stale, never heard and lost.
    #[test]
    fn the_fast_verdict_is_the_explained_one() {
        let mut bounds = Vec::new();
        for centre in [0.03_f64, 0.05, 0.5, 0.002] {
            for k in -40..=40 {
                bounds.push(centre * (1.0 + k as f64 * 2.5e-5));
            }
            bounds.push(f64::from_bits(centre.to_bits() - 1));
            bounds.push(centre);
            bounds.push(f64::from_bits(centre.to_bits() + 1));
        }
        bounds.extend([0.0, 1e-300, 1e300, f64::INFINITY]);
        let mut peer_sets = vec![peers()];
        let mut lost = peers();
        lost[1].lost = true; // the never-heard neighbour lost: only m2 counts
        peer_sets.push(lost);
        peer_sets.push(Vec::new());
        let mut checked = 0;
        for p in &peer_sets {
            let c = ctx(p);
            let e = env(&c);
            for &b in &bounds {
                for cond in [
                    Condition::PoseErrorBelow {
                        pos_m: b,
                        yaw_rad: b,
                        enabled: true,
                    },
                    Condition::PoseErrorBelow {
                        pos_m: b,
                        yaw_rad: 1.0,
                        enabled: true,
                    },
                    Condition::SpeedBelow {
                        m_per_s: b,
                        yaw_rate_rad_per_s: 1.0,
                        enabled: true,
                    },
                    Condition::SpeedBelow {
                        m_per_s: 1.0,
                        yaw_rate_rad_per_s: b,
                        enabled: true,
                    },
                    Condition::NeighboursFresherThan {
                        s: b,
                        enabled: true,
                    },
                    Condition::NeighboursFresherThan {
                        s: b * 10.0,
                        enabled: true,
                    },
                ] {
                    assert_eq!(
                        cond.holds(&e).unwrap(),
                        cond.leaf(&e).unwrap().0,
                        "{cond:?} with {} peers",
                        p.len()
                    );
                    checked += 1;
                }
            }
        }
        assert!(checked > 1000);
    }

    #[test]
    fn pose_error_below() {
        let p = peers();
        let c = ctx(&p);
        let e = env(&c);
        // Error to goal is 0.03 m, 0 rad.
        let on = |pos_m| Condition::PoseErrorBelow {
            pos_m,
            yaw_rad: 0.01,
            enabled: true,
        };
        assert!(eval1(&on(0.031), &e));
        assert!(!eval1(&on(0.029), &e));
        let s = on(0.02).explain(&e, &Timers::default()).unwrap().unwrap();
        assert!(
            s.contains("PoseErrorBelow") && s.contains("0.0300 m"),
            "{s}"
        );
    }

    #[test]
    fn speed_below() {
        let p = peers();
        let c = ctx(&p);
        let e = env(&c);
        // Speed √(0.03² + 0.04²) = 0.05 m/s, r = 0.002.
        let on = |v, r| Condition::SpeedBelow {
            m_per_s: v,
            yaw_rate_rad_per_s: r,
            enabled: true,
        };
        assert!(eval1(&on(0.051, 0.003), &e));
        assert!(!eval1(&on(0.049, 0.003), &e));
        assert!(!eval1(&on(0.051, 0.001), &e));
    }

    #[test]
    fn held_for_needs_continuous_holding() {
        let p = peers();
        let mut c = ctx(&p);
        let c_ok = Condition::HeldFor {
            condition: Box::new(Condition::SpeedBelow {
                m_per_s: 0.1,
                yaw_rate_rad_per_s: 0.1,
                enabled: true,
            }),
            duration_s: 0.35,
            enabled: true,
        };
        let mut t = Timers::default();
        // dt 0.1: held 0.1, 0.2, 0.3 → false, then 0.4 ≥ 0.35 → true.
        for k in 0..3 {
            assert!(!c_ok.evaluate(&env(&c), &mut t).unwrap(), "step {k}");
        }
        assert!(c_ok.evaluate(&env(&c), &mut t).unwrap());
        let s = c_ok.explain(&env(&c), &t).unwrap();
        assert_eq!(s, None);
        // A fast step resets the timer.
        c.nu = Vec3::new(1.0, 0.0, 0.0);
        assert!(!c_ok.evaluate(&env(&c), &mut t).unwrap());
        assert_eq!(t.0[0], 0.0);
        c.nu = Vec3::zeros();
        assert!(!c_ok.evaluate(&env(&c), &mut t).unwrap());
        assert!((t.0[0] - 0.1).abs() < 1e-12);
        let s = c_ok.explain(&env(&c), &t).unwrap().unwrap();
        assert!(s.contains("held 0.100 s"), "{s}");
    }

    #[test]
    fn time_in_manoeuvre() {
        let p = peers();
        let c = ctx(&p);
        let e = env(&c); // 4 s in
        let above = |s| Condition::TimeInManoeuvreAbove { s, enabled: true };
        let below = |s| Condition::TimeInManoeuvreBelow { s, enabled: true };
        assert!(eval1(&above(3.9), &e));
        assert!(!eval1(&above(4.1), &e));
        assert!(eval1(&below(4.1), &e));
        assert!(!eval1(&below(3.9), &e));
    }

    #[test]
    fn separation_from_peer() {
        let p = peers();
        let c = ctx(&p);
        let e = env(&c);
        // Own (1, 2), m2 at (4, 2): 3 m.
        let sep = |peer: PeerRef, m| Condition::SeparationFromPeerAbove {
            peer,
            m,
            enabled: true,
        };
        assert!(eval1(&sep(PeerRef::Target, 2.9), &e));
        assert!(!eval1(&resolved(sep(PeerRef::Named("m2".into()), 3.1)), &e));
        // Nothing received from m3: false, explained.
        let c3 = resolved(sep(PeerRef::Named("m3".into()), 1.0));
        assert!(!eval1(&c3, &e));
        let s = c3.explain(&e, &Timers::default()).unwrap().unwrap();
        assert!(s.contains("m3") && s.contains("nothing received"), "{s}");
        // Unknown peer: refused when resolving, naming it.
        let err = sep(PeerRef::Named("zz".into()), 1.0)
            .resolve_peers(&module_of)
            .unwrap_err();
        assert!(err.to_string().contains("zz"));
        // Target without a target: error.
        let mut e2 = e;
        e2.target = None;
        assert!(matches!(
            sep(PeerRef::Target, 1.0).evaluate(&e2, &mut Timers::default()),
            Err(ManoeuvreError::NoTarget)
        ));
    }

    #[test]
    fn named_peers_resolved_to_modules_evaluate_by_module_and_read_as_written() {
        let p = peers();
        let c = ctx(&p);
        let e = env(&c);
        let sep = |peer: PeerRef, m| Condition::SeparationFromPeerAbove {
            peer,
            m,
            enabled: true,
        };
        // nested, so the walk reaches every level
        let tree = |peer: PeerRef, m| Condition::All {
            of: vec![Condition::Not {
                condition: Box::new(sep(peer, m)),
                enabled: true,
            }],
            enabled: true,
        };
        // the environment's target is m2: a resolved `Named("m2")` is the same peer, found by
        // module
        for m in [3.1, 2.9] {
            let named = tree(PeerRef::Named("m2".into()), m);
            let by_module = resolved(named.clone());
            assert_ne!(by_module, named);
            assert!(matches!(
                &by_module,
                Condition::All { of, .. } if matches!(&of[0], Condition::Not { condition, .. }
                    if matches!(&**condition, Condition::SeparationFromPeerAbove {
                        peer: PeerRef::Module { index, .. }, ..
                    } if *index == ModuleId::new(1)))
            ));
            let (mut t1, mut t2) = (Timers::default(), Timers::default());
            assert_eq!(
                by_module.evaluate(&e, &mut t1).unwrap(),
                tree(PeerRef::Target, m).evaluate(&e, &mut t2).unwrap(),
                "{m}"
            );
            // explanations and renderings say the peer as it was written
            assert_eq!(format!("{by_module:?}"), format!("{named:?}"));
            assert_eq!(by_module.render(), named.render());
            if let Some(s) = by_module.explain(&e, &t1).unwrap() {
                assert!(s.contains("peer: Named(\"m2\")"), "{s}");
            }
        }
        // a module of the fleet that is not among this module's peers: an error naming it
        let m4 = resolved(sep(PeerRef::Named("m4".into()), 1.0));
        let err = m4.evaluate(&e, &mut Timers::default()).unwrap_err();
        assert!(err.to_string().contains("m4"), "{err}");
        // a name the fleet does not have: refused when resolving, naming it
        let err = tree(PeerRef::Named("zz".into()), 1.0)
            .resolve_peers(&module_of)
            .unwrap_err();
        assert!(err.to_string().contains("zz"), "{err}");
    }

    /// Evaluation never looks a name up: a peer left by name (the resolve step skipped) is a
    /// broken invariant, a debug assertion.
    #[test]
    #[cfg(debug_assertions)]
    #[should_panic(expected = "not resolved to a module")]
    fn an_unresolved_name_is_not_looked_up() {
        let p = peers();
        let c = ctx(&p);
        let e = env(&c);
        let _ = Condition::CommsFresherThan {
            peer: PeerRef::Named("m2".into()),
            s: 1.0,
            enabled: true,
        }
        .evaluate(&e, &mut Timers::default());
    }

    #[test]
    fn relative_pose_error() {
        let p = peers();
        let mut c = ctx(&p);
        // Berth: m2 at (4, 2, π/2) ⊕ (−2, 0, 0) = (4, 0, π/2).
        c.eta = Vec3::new(4.01, 0.0, std::f64::consts::FRAC_PI_2 + 0.005);
        let e = env(&c);
        let rel = |offset, pos_m| Condition::RelativePoseErrorBelow {
            peer: PeerRef::Target,
            offset,
            pos_m,
            yaw_rad: 0.01,
            enabled: true,
        };
        assert!(eval1(&rel(None, 0.011), &e));
        assert!(!eval1(&rel(None, 0.009), &e));
        // Explicit offset (0, 2, 0) in m2's frame → (2, 2): far away.
        assert!(!eval1(&rel(Some([0.0, 2.0, 0.0]), 0.5), &e));
    }

    #[test]
    fn comms_fresher_than() {
        let p = peers();
        let c = ctx(&p);
        let e = env(&c);
        // t 10, stamp 9.5: 0.5 s old.
        let f = |s| Condition::CommsFresherThan {
            peer: PeerRef::Target,
            s,
            enabled: true,
        };
        assert!(eval1(&f(0.6), &e));
        assert!(!eval1(&f(0.4), &e));
    }

    #[test]
    fn wind_direction_within() {
        let p = peers();
        let c = ctx(&p);
        let e = env(&c);
        // Wind from 0.3, heading 0.1: 0.2 off the bow.
        let w = |rad| Condition::WindDirectionWithin { rad, enabled: true };
        assert!(eval1(&w(0.21), &e));
        assert!(!eval1(&w(0.19), &e));
        // Wrapping: wind from −3.1, heading 3.1 → 0.083 off.
        let mut c2 = c;
        c2.wind_from_rad = -3.1;
        c2.eta.z = 3.1;
        assert!(eval1(&w(0.09), &env(&c2)));
    }

    #[test]
    fn combinators_and_enabled_switch() {
        let p = peers();
        let c = ctx(&p);
        let e = env(&c);
        let t = Condition::TimeInManoeuvreAbove {
            s: 1.0,
            enabled: true,
        };
        let f = Condition::TimeInManoeuvreAbove {
            s: 100.0,
            enabled: true,
        };
        let f_off = Condition::TimeInManoeuvreAbove {
            s: 100.0,
            enabled: false,
        };
        let all = |of: Vec<Condition>| Condition::All { of, enabled: true };
        let any = |of: Vec<Condition>| Condition::Any { of, enabled: true };
        let not = |c: Condition| Condition::Not {
            condition: Box::new(c),
            enabled: true,
        };
        assert!(eval1(&all(vec![t.clone(), t.clone()]), &e));
        assert!(!eval1(&all(vec![t.clone(), f.clone()]), &e));
        assert!(eval1(&all(vec![]), &e));
        assert!(eval1(&any(vec![f.clone(), t.clone()]), &e));
        assert!(!eval1(&any(vec![f.clone(), f.clone()]), &e));
        assert!(!eval1(&any(vec![]), &e));
        assert!(eval1(&not(f.clone()), &e));
        assert!(!eval1(&not(t.clone()), &e));
        // Disabled = satisfied.
        assert!(eval1(&f_off, &e));
        assert!(eval1(&all(vec![t.clone(), f_off.clone()]), &e));
        assert!(!eval1(&not(f_off), &e));
        let g_off = Condition::All {
            of: vec![f.clone()],
            enabled: false,
        };
        assert!(eval1(&g_off, &e));
        // Explanations name the failing leaf.
        let s = all(vec![t.clone(), f.clone()])
            .explain(&e, &Timers::default())
            .unwrap()
            .unwrap();
        assert_eq!(s, "TimeInManoeuvreAbove(s: 100): 4.0000 s");
        let s = not(t).explain(&e, &Timers::default()).unwrap().unwrap();
        assert!(s.starts_with("Not: TimeInManoeuvreAbove(s: 1)"), "{s}");
    }

    #[test]
    fn timers_numbered_in_preorder_and_disabled_subtrees_reset() {
        let p = peers();
        let c = ctx(&p);
        let e = env(&c);
        let held = |enabled| Condition::HeldFor {
            condition: Box::new(Condition::TimeInManoeuvreAbove {
                s: 0.0,
                enabled: true,
            }),
            duration_s: 1.0,
            enabled,
        };
        let tree = Condition::All {
            of: vec![held(true), held(false), held(true)],
            enabled: true,
        };
        assert_eq!(tree.timer_count(), 3);
        let mut t = Timers::default();
        t.0[1] = 5.0;
        tree.evaluate(&e, &mut t).unwrap();
        assert!((t.0[0] - 0.1).abs() < 1e-12);
        assert_eq!(t.0[1], 0.0);
        assert!((t.0[2] - 0.1).abs() < 1e-12);
    }

    #[test]
    fn ron_round_trip_and_validation() {
        let text = "All(of: [HeldFor(condition: RelativePoseErrorBelow(peer: Target, pos_m: 0.02, yaw_rad: 0.01), duration_s: 5.0), SpeedBelow(m_per_s: 0.1, yaw_rate_rad_per_s: 0.01, enabled: false)])";
        let c: Condition = crate::ronfile::from_str(text, std::path::Path::new("x.ron")).unwrap();
        assert!(c.uses_target());
        assert_eq!(c.timer_count(), 1);
        assert!(c.validate("termination").is_ok());
        let bad: Condition = crate::ronfile::from_str(
            "SpeedBelow(m_per_s: -1.0, yaw_rate_rad_per_s: 0.1)",
            std::path::Path::new("x.ron"),
        )
        .unwrap();
        let msg = bad.validate("invariants[0]").unwrap_err();
        assert!(
            msg.contains("invariants[0].SpeedBelow.m_per_s = -1"),
            "{msg}"
        );
        let unknown = crate::ronfile::from_str::<Condition>(
            "SpeedBelow(m_per_s: 1.0, yaw_rate_rad_per_s: 0.1, bogus: 1)",
            std::path::Path::new("x.ron"),
        );
        assert!(unknown.is_err());
    }
}
