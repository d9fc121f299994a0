//! The six reference generators. Each turns the step context into a [`Reference`] (η_d, η̇_d,
//! η̈_d of eq. 4) for the DSC. Generators freeze what they read from other modules when a phase
//! starts (target pose, formation centroid), so peer noise does not jitter the reference.

use super::condition::compose;
use super::reference::{MinJerkScalar, MinJerkSegment, SegmentLimits};
use super::{ManoeuvreContext, ManoeuvreError};
use crate::math::{Vec3, pose_error, rotation, wrap_angle};
use crate::types::{ModuleId, Reference};
use serde::{Deserialize, Serialize};

/// The common interface of the generators.
pub trait Generate {
    /// The reference at `ctx.t_s` (may advance internal phases).
    fn reference(&mut self, ctx: &ManoeuvreContext<'_>) -> Reference;
    /// The goal pose: where the reference ends (m, m, rad).
    fn goal(&self) -> Vec3;
    /// Formation rotation θ (rad) this generator imposes at `t`, if it rotates the formation.
    fn theta(&self, _t: f64) -> Option<f64> {
        None
    }
}

/// Off: no thrust; the reference follows the vessel (η_d = η, η̇_d = J(ψ)ν, η̈_d = 0) so a later
/// blend starts from where the vessel is.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct OffGen {
    last: Vec3,
}

impl Generate for OffGen {
    fn reference(&mut self, ctx: &ManoeuvreContext<'_>) -> Reference {
        self.last = ctx.eta;
        Reference {
            eta: ctx.eta,
            eta_dot: rotation(ctx.eta.z) * ctx.nu,
            eta_ddot: Vec3::zeros(),
        }
    }
    fn goal(&self) -> Vec3 {
        self.last
    }
}

/// DP (and CoordinatedDp): hold a fixed pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HoldGen {
    /// The held pose (m, m, rad).
    pub pose: Vec3,
}

impl Generate for HoldGen {
    fn reference(&mut self, _ctx: &ManoeuvreContext<'_>) -> Reference {
        Reference::hold(self.pose)
    }
    fn goal(&self) -> Vec3 {
        self.pose
    }
}

/// Parameters of DP.
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DpParams {
    /// Explicit set point [x (m), y (m), ψ (rad)]; `None` = the pose at entry. A command's
    /// `offset` overrides it (absolute pose).
    #[serde(default)]
    pub pose: Option<[f64; 3]>,
}

/// Parameters of Assemble (docking to a berth relative to a target module).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AssembleParams {
    /// Default target peer (a command's `target` overrides it).
    #[serde(default)]
    pub target: Option<String>,
    /// Default berth [dx (m), dy (m), dψ (rad)] in the target's frame (a command's `offset`
    /// overrides it). Its planar part must be non-zero: it also gives the approach direction.
    #[serde(default)]
    pub berth_offset: Option<[f64; 3]>,
    /// Stand-off distance outward from the berth where the module aligns (m), > 0.
    pub standoff_m: f64,
    /// Limits of the approach to the stand-off point.
    pub approach: SegmentLimits,
    /// Peak closing speed of the final approach (m/s), > 0.
    pub close_speed_m_per_s: f64,
    /// Alignment tolerance at the stand-off point, position (m).
    pub align_pos_m: f64,
    /// Alignment tolerance at the stand-off point, heading (rad).
    pub align_yaw_rad: f64,
    /// How long the module must stay aligned before closing in (s), ≥ 0 (refused by the parser
    /// otherwise).
    pub align_hold_s: crate::units::NonNegativeSeconds,
}

/// Parameters of Separate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SeparateParams {
    /// Default peer to back away from (a command's `target` overrides it).
    #[serde(default)]
    pub target: Option<String>,
    /// Centre-to-centre distance to back away to (m), > 0.
    pub standoff_m: f64,
    /// Limits of the move.
    pub limits: SegmentLimits,
}

/// Parameters of RotateIntoWind.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RotateParams {
    /// Limits: `max_yaw_rate_rad_per_s` bounds θ̇, `max_speed_m_per_s` and
    /// `max_accel_m_per_s2` bound the slot's arc speed |o|·θ̇ and tangential acceleration.
    pub limits: SegmentLimits,
}

/// Assemble phase.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum AssemblePhase {
    /// Min-jerk to the stand-off point, then hold until aligned.
    Align,
    /// Close in slowly to the berth, then hold.
    Close,
}

/// Assemble: the paper's two steps, align at a stand-off, then close in slowly.
#[derive(Clone, Debug, PartialEq)]
pub struct AssembleGen {
    /// The target peer, by module (resolved once, when the manoeuvre is built).
    target: ModuleId,
    berth_offset: Vec3,
    standoff_m: f64,
    close: SegmentLimits,
    align_pos_m: f64,
    align_yaw_rad: f64,
    align_hold_s: f64,
    /// Current phase.
    pub phase: AssemblePhase,
    target_pose: Vec3,
    berth: Vec3,
    standoff: Vec3,
    segment: MinJerkSegment,
    aligned_s: f64,
}

/// Berth and stand-off poses for a target pose and berth offset (offset planar part ≠ 0).
fn berth_and_standoff(target: &Vec3, offset: &Vec3, standoff_m: f64) -> (Vec3, Vec3) {
    let berth = compose(target, offset);
    let out = rotation(target.z) * Vec3::new(offset.x, offset.y, 0.0);
    let n = out.x.hypot(out.y);
    let standoff = Vec3::new(
        berth.x + standoff_m * out.x / n,
        berth.y + standoff_m * out.y / n,
        berth.z,
    );
    (berth, standoff)
}

impl AssembleGen {
    /// Start the approach at `ctx.t_s` from the current pose, freezing the target's pose
    /// (`target` is the peer's module; phase 2 reads its state again, by module).
    pub fn new(
        ctx: &ManoeuvreContext<'_>,
        target: ModuleId,
        target_pose: Vec3,
        berth_offset: Vec3,
        p: &AssembleParams,
    ) -> Result<Self, ManoeuvreError> {
        if berth_offset.x.hypot(berth_offset.y) < 1e-9
            || !berth_offset.iter().all(|x| x.is_finite())
        {
            return Err(ManoeuvreError::Invalid(format!(
                "berth offset [{}, {}, {}] (planar part must be finite and non-zero)",
                berth_offset.x, berth_offset.y, berth_offset.z
            )));
        }
        let (berth, standoff) = berth_and_standoff(&target_pose, &berth_offset, p.standoff_m);
        let segment = MinJerkSegment::new(ctx.eta, standoff, ctx.t_s, &p.approach)?;
        let close = SegmentLimits {
            max_speed_m_per_s: p.close_speed_m_per_s,
            ..p.approach
        };
        close.validate().map_err(ManoeuvreError::Invalid)?;
        Ok(Self {
            target,
            berth_offset,
            standoff_m: p.standoff_m,
            close,
            align_pos_m: p.align_pos_m,
            align_yaw_rad: p.align_yaw_rad,
            align_hold_s: p.align_hold_s.get(),
            phase: AssemblePhase::Align,
            target_pose,
            berth,
            standoff,
            segment,
            aligned_s: 0.0,
        })
    }

    /// The stand-off pose of the current phase.
    pub fn standoff(&self) -> Vec3 {
        self.standoff
    }

    /// The current segment.
    pub fn segment(&self) -> &MinJerkSegment {
        &self.segment
    }
}

impl Generate for AssembleGen {
    fn reference(&mut self, ctx: &ManoeuvreContext<'_>) -> Reference {
        let t = ctx.t_s;
        if self.phase == AssemblePhase::Align && t >= self.segment.end_time() {
            let e = pose_error(&ctx.eta, &self.standoff);
            if e.x.hypot(e.y) < self.align_pos_m && e.z.abs() < self.align_yaw_rad {
                self.aligned_s += ctx.dt_s.get();
            } else {
                self.aligned_s = 0.0;
            }
            if self.aligned_s >= self.align_hold_s - 1e-6 * ctx.dt_s.get() {
                // Phase 2: freeze the target's pose afresh, close in from where the reference
                // is (the stand-off point, at rest) so the reference stays continuous.
                if let Some(s) = ctx.peer_module(self.target).and_then(|p| p.state) {
                    self.target_pose = s.eta;
                }
                let (berth, _) =
                    berth_and_standoff(&self.target_pose, &self.berth_offset, self.standoff_m);
                self.berth = berth;
                let from = self.segment.end();
                if let Ok(seg) = MinJerkSegment::new(from, berth, t, &self.close) {
                    self.segment = seg;
                    self.phase = AssemblePhase::Close;
                }
            }
        }
        self.segment.sample(t)
    }
    fn goal(&self) -> Vec3 {
        self.berth
    }
}

/// Separate: back away from a peer along the line between centres to a stand-off, then hold.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SeparateGen {
    segment: MinJerkSegment,
}

impl SeparateGen {
    /// Start at `ctx.t_s` from the current pose, away from `peer_pose` (frozen).
    pub fn new(
        ctx: &ManoeuvreContext<'_>,
        peer_pose: Vec3,
        p: &SeparateParams,
    ) -> Result<Self, ManoeuvreError> {
        let dx = ctx.eta.x - peer_pose.x;
        let dy = ctx.eta.y - peer_pose.y;
        let d = dx.hypot(dy);
        let goal = if d >= p.standoff_m {
            ctx.eta
        } else if d < 1e-9 {
            return Err(ManoeuvreError::Invalid(
                "separate: own centre coincides with the peer's, no direction to back away".into(),
            ));
        } else {
            Vec3::new(
                peer_pose.x + p.standoff_m * dx / d,
                peer_pose.y + p.standoff_m * dy / d,
                ctx.eta.z,
            )
        };
        Ok(Self {
            segment: MinJerkSegment::new(ctx.eta, goal, ctx.t_s, &p.limits)?,
        })
    }
}

impl Generate for SeparateGen {
    fn reference(&mut self, ctx: &ManoeuvreContext<'_>) -> Reference {
        self.segment.sample(ctx.t_s)
    }
    fn goal(&self) -> Vec3 {
        self.segment.end()
    }
}

/// RotateIntoWind: the formation frame turns about the (frozen) centroid c from heading ψ_f0 to
/// the wind direction, θ following a min-jerk law; the slot o stays fixed in the formation frame:
/// η_d = [c + R(ψ_f0 + Δ(t))·o_xy, ψ_f0 + Δ(t) + o_ψ], so relative offsets are kept.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RotateGen {
    centroid: Vec3,
    heading0: f64,
    offset: Vec3,
    theta0: f64,
    rot: MinJerkScalar,
}

impl RotateGen {
    /// Start at `ctx.t_s`; `theta0` is the formation rotation already applied (sticky θ).
    pub fn new(
        ctx: &ManoeuvreContext<'_>,
        theta0: f64,
        p: &RotateParams,
    ) -> Result<Self, ManoeuvreError> {
        let slot = ctx.slot.ok_or_else(|| {
            ManoeuvreError::Invalid("rotate_into_wind: module has no formation slot".into())
        })?;
        p.limits.validate().map_err(ManoeuvreError::Invalid)?;
        let delta = wrap_angle(ctx.wind_from_rad - slot.heading_rad);
        let radius = slot.offset.x.hypot(slot.offset.y);
        let duration = p.limits.duration(radius * delta.abs(), delta);
        Ok(Self {
            centroid: slot.centroid,
            heading0: slot.heading_rad,
            offset: slot.offset,
            theta0,
            rot: MinJerkScalar {
                start: 0.0,
                delta,
                t0: ctx.t_s,
                duration,
            },
        })
    }

    /// Duration of the rotation (s).
    pub fn duration(&self) -> f64 {
        self.rot.duration
    }
}

impl Generate for RotateGen {
    fn reference(&mut self, ctx: &ManoeuvreContext<'_>) -> Reference {
        let (d, dd, ddd) = self.rot.sample(ctx.t_s);
        let h = self.heading0 + d;
        let o = Vec3::new(self.offset.x, self.offset.y, 0.0);
        let ro = rotation(h) * o; // R(h)·o
        let rpo = Vec3::new(-ro.y, ro.x, 0.0); // dR/dh·o = R(h + π/2)·o
        Reference {
            eta: Vec3::new(
                self.centroid.x + ro.x,
                self.centroid.y + ro.y,
                wrap_angle(h + self.offset.z),
            ),
            eta_dot: Vec3::new(dd * rpo.x, dd * rpo.y, dd),
            eta_ddot: Vec3::new(
                ddd * rpo.x - dd * dd * ro.x,
                ddd * rpo.y - dd * dd * ro.y,
                ddd,
            ),
        }
    }
    fn goal(&self) -> Vec3 {
        let h = self.heading0 + self.rot.delta;
        compose(
            &Vec3::new(self.centroid.x, self.centroid.y, h),
            &self.offset,
        )
    }
    fn theta(&self, t: f64) -> Option<f64> {
        Some(self.theta0 + self.rot.sample(t).0)
    }
}

/// Any generator (what a blend keeps of the previous manoeuvre).
#[derive(Clone, Debug, PartialEq)]
pub enum Generator {
    /// Off.
    Off(OffGen),
    /// DP or CoordinatedDp hold.
    Hold(HoldGen),
    /// Assemble.
    Assemble(AssembleGen),
    /// Separate.
    Separate(SeparateGen),
    /// RotateIntoWind.
    Rotate(RotateGen),
}

impl Generate for Generator {
    fn reference(&mut self, ctx: &ManoeuvreContext<'_>) -> Reference {
        match self {
            Generator::Off(g) => g.reference(ctx),
            Generator::Hold(g) => g.reference(ctx),
            Generator::Assemble(g) => g.reference(ctx),
            Generator::Separate(g) => g.reference(ctx),
            Generator::Rotate(g) => g.reference(ctx),
        }
    }
    fn goal(&self) -> Vec3 {
        match self {
            Generator::Off(g) => g.goal(),
            Generator::Hold(g) => g.goal(),
            Generator::Assemble(g) => g.goal(),
            Generator::Separate(g) => g.goal(),
            Generator::Rotate(g) => g.goal(),
        }
    }
    fn theta(&self, t: f64) -> Option<f64> {
        match self {
            Generator::Rotate(g) => g.theta(t),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::manoeuvre::{FormationSlot, PeerView};
    use crate::types::PeerState;
    use std::f64::consts::FRAC_PI_2;

    fn limits(v: f64) -> SegmentLimits {
        SegmentLimits {
            max_speed_m_per_s: v,
            max_accel_m_per_s2: 0.1,
            max_yaw_rate_rad_per_s: 0.05,
            min_duration_s: crate::units::NonNegativeSeconds::new(1.0).unwrap(),
        }
    }

    fn ctx<'a>(t: f64, eta: Vec3, peers: &'a [PeerView<'a>]) -> ManoeuvreContext<'a> {
        ManoeuvreContext {
            t_s: t,
            dt_s: crate::units::TimeStep::new(0.1).unwrap(),
            eta,
            nu: Vec3::zeros(),
            peers,
            wind_from_rad: FRAC_PI_2,
            wind_speed_m_per_s: 8.0,
            slot: Some(FormationSlot {
                offset: Vec3::new(2.0, 0.0, 0.0),
                centroid: Vec3::new(10.0, 5.0, 0.0),
                heading_rad: 0.0,
            }),
        }
    }

    #[test]
    fn assemble_two_phases_no_overshoot_and_close_speed() {
        let target = PeerState {
            eta: Vec3::new(0.0, 0.0, 0.0),
            nu: Vec3::zeros(),
            stamp_s: 0.0,
        };
        let peers = [PeerView {
            module: ModuleId::new(1),
            name: "c",
            state: Some(target),
            lost: false,
        }];
        let p = AssembleParams {
            target: None,
            berth_offset: None,
            standoff_m: 2.0,
            approach: limits(0.3),
            close_speed_m_per_s: 0.02,
            align_pos_m: 0.05,
            align_yaw_rad: 0.02,
            align_hold_s: crate::units::NonNegativeSeconds::new(1.0).unwrap(),
        };
        // Berth 2.1 m astern (−2.1, 0), stand-off at (−4.1, 0); start at (−10, 1).
        let c0 = ctx(0.0, Vec3::new(-10.0, 1.0, 0.0), &peers);
        let mut g = AssembleGen::new(
            &c0,
            ModuleId::new(1),
            target.eta,
            Vec3::new(-2.1, 0.0, 0.0),
            &p,
        )
        .unwrap();
        assert!((g.standoff() - Vec3::new(-4.1, 0.0, 0.0)).norm() < 1e-12);
        let mut t = 0.0;
        let mut eta = c0.eta;
        let mut max_x: f64 = f64::NEG_INFINITY;
        let mut close_started = None;
        let mut peak_close_speed: f64 = 0.0;
        while t < 400.0 {
            let c = ctx(t, eta, &peers);
            let r = g.reference(&c);
            // Perfect tracking.
            eta = r.eta;
            max_x = max_x.max(r.eta.x);
            if g.phase == AssemblePhase::Close {
                close_started.get_or_insert(t);
                peak_close_speed = peak_close_speed.max(r.eta_dot.norm());
            }
            t += 0.1;
        }
        assert!(close_started.is_some());
        assert!(max_x <= -2.1 + 1e-12, "no overshoot of the berth: {max_x}");
        assert!((eta - Vec3::new(-2.1, 0.0, 0.0)).norm() < 1e-9);
        assert!(peak_close_speed <= 0.02 + 1e-9 && peak_close_speed > 0.019);
    }

    #[test]
    fn separate_backs_away_along_the_centre_line() {
        let peers: [PeerView; 0] = [];
        let p = SeparateParams {
            target: None,
            standoff_m: 5.0,
            limits: limits(0.2),
        };
        let c = ctx(3.0, Vec3::new(3.0, 4.0, 0.2), &peers);
        let mut g = SeparateGen::new(&c, Vec3::zeros(), &p).unwrap();
        assert!((g.goal() - Vec3::new(3.0, 4.0, 0.2) * (5.0 / 5.0)).norm() < 1e-12);
        let c = ctx(3.0, Vec3::new(0.6, 0.8, 0.2), &peers);
        g = SeparateGen::new(&c, Vec3::zeros(), &p).unwrap();
        assert!((g.goal() - Vec3::new(3.0, 4.0, 0.2)).norm() < 1e-12);
        let r = g.reference(&ctx(1000.0, Vec3::zeros(), &peers));
        assert_eq!(r, Reference::hold(Vec3::new(3.0, 4.0, 0.2)));
    }

    #[test]
    fn rotate_into_wind_keeps_the_offset_and_reports_theta() {
        let peers: [PeerView; 0] = [];
        let p = RotateParams {
            limits: limits(0.5),
        };
        let c = ctx(0.0, Vec3::new(12.0, 5.0, 0.0), &peers);
        let mut g = RotateGen::new(&c, 0.1, &p).unwrap();
        // Δ = π/2 at 0.05 rad/s: T = 15/8·(π/2)/0.05 = 58.9 s.
        assert!((g.duration() - 1.875 * FRAC_PI_2 / 0.05).abs() < 1e-9);
        let h = 1e-4;
        for k in 0..=20 {
            let t = g.duration() * k as f64 / 20.0;
            let r = g.reference(&ctx(t, c.eta, &peers));
            let rel = Vec3::new(r.eta.x - 10.0, r.eta.y - 5.0, 0.0);
            assert!((rel.norm() - 2.0).abs() < 1e-12, "radius kept");
            let rm = g.reference(&ctx(t - h, c.eta, &peers));
            let rp = g.reference(&ctx(t + h, c.eta, &peers));
            assert!(((rp.eta - rm.eta) / (2.0 * h) - r.eta_dot).norm() < 1e-6);
            assert!(((rp.eta_dot - rm.eta_dot) / (2.0 * h) - r.eta_ddot).norm() < 1e-6);
        }
        let end = g.reference(&ctx(100.0, c.eta, &peers));
        assert!((end.eta - Vec3::new(10.0, 7.0, FRAC_PI_2)).norm() < 1e-12);
        assert!((g.theta(100.0).unwrap() - (0.1 + FRAC_PI_2)).abs() < 1e-12);
        assert_eq!(g.goal(), end.eta);
    }

    #[test]
    fn off_follows_the_vessel() {
        let peers: [PeerView; 0] = [];
        let mut c = ctx(0.0, Vec3::new(1.0, 2.0, FRAC_PI_2), &peers);
        c.nu = Vec3::new(1.0, 0.0, 0.0);
        let r = OffGen::default().reference(&c);
        assert_eq!(r.eta, c.eta);
        assert!((r.eta_dot - Vec3::new(0.0, 1.0, 0.0)).norm() < 1e-12);
    }
}
