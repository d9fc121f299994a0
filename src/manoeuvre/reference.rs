//! Reference shaping: the minimum-jerk (quintic) point-to-point segment with speed, rate and
//! acceleration limits, and the C² blend between two references on every manoeuvre switch.
//!
//! Quintic: s(x) = 10x³ − 15x⁴ + 6x⁵ on x ∈ [0, 1], with s, s', s'' = 0 at both ends except
//! s(1) = 1. It is monotone, so a segment never overshoots its end point. Peak s' = 15/8 (at
//! x = ½), peak |s''| = 10/√3 (at x = ½ ∓ √3/6). A segment of length D over T has peak speed
//! 15/8·D/T and peak acceleration 10/√3·D/T².

use super::ManoeuvreError;
use crate::math::{Vec3, pose_error, wrap_angle};
use crate::types::Reference;
use serde::{Deserialize, Serialize};

/// Peak of s'(x) of the quintic: 15/8.
pub const QUINTIC_PEAK_RATE: f64 = 15.0 / 8.0;
/// Peak of |s''(x)| of the quintic: 10/√3.
pub const QUINTIC_PEAK_ACCEL: f64 = 5.773_502_691_896_258;

/// The quintic weight and its first two derivatives with respect to x, x clamped to [0, 1].
#[inline]
pub fn quintic(x: f64) -> (f64, f64, f64) {
    let x = x.clamp(0.0, 1.0);
    let x2 = x * x;
    let x3 = x2 * x;
    (
        x3 * (10.0 - 15.0 * x + 6.0 * x2),
        30.0 * x2 * (1.0 - 2.0 * x + x2),
        60.0 * x * (1.0 - 3.0 * x + 2.0 * x2),
    )
}

/// The quintic weight over a window of length `duration` started at `t0`: (w, ẇ, ẅ) in time.
#[inline]
pub fn quintic_in_time(t: f64, t0: f64, duration: f64) -> (f64, f64, f64) {
    if duration <= 0.0 {
        return (if t >= t0 { 1.0 } else { 0.0 }, 0.0, 0.0);
    }
    let x = (t - t0) / duration;
    if x >= 1.0 {
        return (1.0, 0.0, 0.0);
    }
    if x <= 0.0 {
        return (0.0, 0.0, 0.0);
    }
    let (s, ds, dds) = quintic(x);
    (s, ds / duration, dds / (duration * duration))
}

/// Limits that choose a segment's duration.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SegmentLimits {
    /// Peak planar speed (m/s), > 0.
    pub max_speed_m_per_s: f64,
    /// Peak planar acceleration (m/s²), > 0.
    pub max_accel_m_per_s2: f64,
    /// Peak yaw rate (rad/s), > 0.
    pub max_yaw_rate_rad_per_s: f64,
    /// Shortest segment (s), ≥ 0 (refused by the parser otherwise).
    pub min_duration_s: crate::units::NonNegativeSeconds,
}

impl SegmentLimits {
    /// Check every limit is finite and positive (`min_duration_s` ≥ 0 by its type); the error
    /// names it.
    pub fn validate(&self) -> Result<(), String> {
        for (n, v) in [
            ("max_speed_m_per_s", self.max_speed_m_per_s),
            ("max_accel_m_per_s2", self.max_accel_m_per_s2),
            ("max_yaw_rate_rad_per_s", self.max_yaw_rate_rad_per_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{n} = {v} (must be finite and > 0)"));
            }
        }
        Ok(())
    }

    /// Shortest duration that moves `distance_m` and turns `angle_rad` within the limits.
    pub fn duration(&self, distance_m: f64, angle_rad: f64) -> f64 {
        let d = distance_m.abs();
        let a = angle_rad.abs();
        (QUINTIC_PEAK_RATE * d / self.max_speed_m_per_s)
            .max((QUINTIC_PEAK_ACCEL * d / self.max_accel_m_per_s2).sqrt())
            .max(QUINTIC_PEAK_RATE * a / self.max_yaw_rate_rad_per_s)
            .max(self.min_duration_s.get())
    }
}

/// A minimum-jerk point-to-point move in pose space: η(t) = start + s((t − t0)/T)·Δ, with the
/// heading along the shortest angle (Δψ = wrap(ψ_end − ψ_start)). Before `t0` it holds `start`,
/// after `t0 + T` it holds `end`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MinJerkSegment {
    start: Vec3,
    delta: Vec3,
    t0: f64,
    duration: f64,
}

impl MinJerkSegment {
    /// The segment from `start` to `end` starting at `t0`, with the shortest duration the limits
    /// allow.
    pub fn new(
        start: Vec3,
        end: Vec3,
        t0: f64,
        limits: &SegmentLimits,
    ) -> Result<Self, ManoeuvreError> {
        for v in start.iter().chain(end.iter()).chain([&t0]) {
            if !v.is_finite() {
                return Err(ManoeuvreError::NonFinite {
                    what: "segment end point".into(),
                    value: *v,
                });
            }
        }
        limits.validate().map_err(ManoeuvreError::Invalid)?;
        let delta = pose_error(&end, &start);
        let duration = limits.duration(delta.x.hypot(delta.y), delta.z);
        Ok(Self {
            start,
            delta,
            t0,
            duration,
        })
    }

    /// Duration T (s).
    pub fn duration(&self) -> f64 {
        self.duration
    }

    /// Time the segment ends (s).
    pub fn end_time(&self) -> f64 {
        self.t0 + self.duration
    }

    /// End pose (heading wrapped).
    pub fn end(&self) -> Vec3 {
        let e = self.start + self.delta;
        Vec3::new(e.x, e.y, wrap_angle(e.z))
    }

    /// Reference at time `t`.
    pub fn sample(&self, t: f64) -> Reference {
        let (s, ds, dds) = quintic_in_time(t, self.t0, self.duration);
        let e = self.start + self.delta * s;
        Reference {
            eta: Vec3::new(e.x, e.y, wrap_angle(e.z)),
            eta_dot: self.delta * ds,
            eta_ddot: self.delta * dds,
        }
    }
}

/// A scalar minimum-jerk move (used for the formation rotation θ).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MinJerkScalar {
    /// Start value.
    pub start: f64,
    /// Change.
    pub delta: f64,
    /// Start time (s).
    pub t0: f64,
    /// Duration (s).
    pub duration: f64,
}

impl MinJerkScalar {
    /// (value, rate, acceleration) at `t`.
    pub fn sample(&self, t: f64) -> (f64, f64, f64) {
        let (s, ds, dds) = quintic_in_time(t, self.t0, self.duration);
        (
            self.start + self.delta * s,
            self.delta * ds,
            self.delta * dds,
        )
    }
}

/// Blend of two references with weight w and its time derivatives ẇ, ẅ:
/// p = p_old + w·(p_new − p_old), ṗ = ṗ_old + w·(ṗ_new − ṗ_old) + ẇ·(p_new − p_old),
/// p̈ = p̈_old + w·(p̈_new − p̈_old) + 2ẇ·(ṗ_new − ṗ_old) + ẅ·(p_new − p_old)
/// (the exact derivatives of the blended pose, so the result is C² when w is). Heading
/// differences are wrapped.
pub fn blend(old: &Reference, new: &Reference, w: (f64, f64, f64)) -> Reference {
    let (w, wd, wdd) = w;
    let dp = pose_error(&new.eta, &old.eta);
    let dv = new.eta_dot - old.eta_dot;
    let da = new.eta_ddot - old.eta_ddot;
    let p = old.eta + dp * w;
    Reference {
        eta: Vec3::new(p.x, p.y, wrap_angle(p.z)),
        eta_dot: old.eta_dot + dv * w + dp * wd,
        eta_ddot: old.eta_ddot + da * w + dv * (2.0 * wd) + dp * wdd,
    }
}

/// A blend window: started at `t0`, lasting `duration_s` (0 = hard switch).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Blend {
    /// Start time (s): the step of the switch, where the output still equals the old reference.
    pub t0: f64,
    /// Length (s).
    pub duration_s: f64,
}

impl Blend {
    /// True while `t` is inside the window (the old reference still has weight).
    pub fn active(&self, t: f64) -> bool {
        self.duration_s > 0.0 && t < self.t0 + self.duration_s
    }

    /// Blend `old` into `new` at time `t`.
    pub fn apply(&self, t: f64, old: &Reference, new: &Reference) -> Reference {
        if !self.active(t) {
            return *new;
        }
        blend(old, new, quintic_in_time(t, self.t0, self.duration_s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn limits() -> SegmentLimits {
        SegmentLimits {
            max_speed_m_per_s: 0.5,
            max_accel_m_per_s2: 0.2,
            max_yaw_rate_rad_per_s: 0.1,
            min_duration_s: crate::units::NonNegativeSeconds::new(1.0).unwrap(),
        }
    }

    #[test]
    fn quintic_end_values_and_peaks() {
        assert_eq!(quintic(0.0), (0.0, 0.0, 0.0));
        let (s, ds, dds) = quintic(1.0);
        assert!((s - 1.0).abs() < 1e-15 && ds.abs() < 1e-12 && dds.abs() < 1e-12);
        assert!((quintic(0.5).1 - 1.875).abs() < 1e-15);
        let x = 0.5 - 3f64.sqrt() / 6.0;
        assert!((quintic(x).2 - QUINTIC_PEAK_ACCEL).abs() < 1e-12);
    }

    #[test]
    fn segment_respects_speed_limit_and_does_not_overshoot() {
        // 10 m at 0.5 m/s: T = 15/8·10/0.5 = 37.5 s (accel: √(5.77·10/0.2) = 17 s).
        let seg =
            MinJerkSegment::new(Vec3::zeros(), Vec3::new(6.0, 8.0, 0.0), 2.0, &limits()).unwrap();
        assert!((seg.duration() - 37.5).abs() < 1e-12);
        let mut peak_v: f64 = 0.0;
        let mut last_d = 0.0;
        for k in 0..=500 {
            let t = 2.0 + k as f64 * 0.08;
            let r = seg.sample(t);
            let v = r.eta_dot.x.hypot(r.eta_dot.y);
            peak_v = peak_v.max(v);
            let d = r.eta.x.hypot(r.eta.y);
            assert!(
                d >= last_d - 1e-12 && d <= 10.0 + 1e-12,
                "monotone, no overshoot"
            );
            last_d = d;
        }
        assert!(peak_v <= 0.5 + 1e-9 && peak_v > 0.499, "{peak_v}");
        assert_eq!(seg.sample(100.0).eta, Vec3::new(6.0, 8.0, 0.0));
        assert_eq!(seg.sample(0.0).eta, Vec3::zeros());
    }

    #[test]
    fn segment_heading_takes_the_short_way() {
        let seg = MinJerkSegment::new(
            Vec3::new(0.0, 0.0, 3.0),
            Vec3::new(0.0, 0.0, -3.0),
            0.0,
            &limits(),
        )
        .unwrap();
        // Δψ = 2π − 6 = 0.283 rad, positive (through π).
        let mid = seg.sample(seg.duration() / 2.0);
        assert!(mid.eta_dot.z > 0.0);
        assert!((seg.duration() - 1.875 * (std::f64::consts::TAU - 6.0) / 0.1).abs() < 1e-9);
        assert!((seg.end().z + 3.0).abs() < 1e-12);
    }

    #[test]
    fn segment_rejects_nan_and_bad_limits() {
        assert!(
            MinJerkSegment::new(Vec3::new(f64::NAN, 0.0, 0.0), Vec3::zeros(), 0.0, &limits())
                .is_err()
        );
        let mut l = limits();
        l.max_speed_m_per_s = 0.0;
        let e = MinJerkSegment::new(Vec3::zeros(), Vec3::zeros(), 0.0, &l).unwrap_err();
        assert!(e.to_string().contains("max_speed_m_per_s = 0"));
    }

    #[test]
    fn segment_derivatives_match_finite_differences() {
        let seg = MinJerkSegment::new(
            Vec3::new(1.0, -2.0, 0.3),
            Vec3::new(4.0, 2.0, -0.2),
            0.0,
            &limits(),
        )
        .unwrap();
        let h = 1e-4;
        for k in 1..20 {
            let t = seg.duration() * k as f64 / 20.0;
            let (a, b, c) = (seg.sample(t - h), seg.sample(t), seg.sample(t + h));
            let v_fd = pose_error(&c.eta, &a.eta) / (2.0 * h);
            let a_fd = (c.eta_dot - a.eta_dot) / (2.0 * h);
            assert!((v_fd - b.eta_dot).norm() < 1e-6);
            assert!((a_fd - b.eta_ddot).norm() < 1e-6);
        }
    }

    /// A smooth (quadratic in time) reference for the property test.
    fn poly(p: Vec3, v: Vec3, a: Vec3, t: f64) -> Reference {
        Reference {
            eta: p + v * t + a * (0.5 * t * t),
            eta_dot: v + a * t,
            eta_ddot: a,
        }
    }

    fn v3() -> impl Strategy<Value = Vec3> {
        (-5.0..5.0f64, -5.0..5.0f64, -1.0..1.0f64).prop_map(|(a, b, c)| Vec3::new(a, b, c))
    }

    proptest! {
        #[test]
        fn blend_is_c2_continuous_at_both_ends(
            po in v3(), vo in v3(), ao in v3(), pn in v3(), vn in v3(), an in v3(),
            t0 in 0.0..10.0f64, dur in 0.5..20.0f64,
        ) {
            // Small yaw so no wrap crossings in the test signal.
            let old = |t: f64| poly(po * 0.1, vo * 0.01, ao * 0.001, t);
            let new = |t: f64| poly(pn * 0.1, vn * 0.01, an * 0.001, t);
            let b = Blend { t0, duration_s: dur };
            let out = |t: f64| b.apply(t, &old(t), &new(t));
            let eps = 1e-9;
            for (t_end, expect) in [(t0, old(t0)), (t0 + dur, new(t0 + dur))] {
                for t in [t_end - eps, t_end, t_end + eps] {
                    let r = out(t);
                    prop_assert!((r.eta - expect.eta).norm() < 1e-5);
                    prop_assert!((r.eta_dot - expect.eta_dot).norm() < 1e-5);
                    prop_assert!((r.eta_ddot - expect.eta_ddot).norm() < 1e-5);
                }
            }
            // Inside: the blended velocity and acceleration are the derivatives of the blend.
            let h = 1e-4;
            let tm = t0 + 0.37 * dur;
            let (a, m, c) = (out(tm - h), out(tm), out(tm + h));
            prop_assert!(((c.eta - a.eta) / (2.0 * h) - m.eta_dot).norm() < 1e-5);
            prop_assert!(((c.eta_dot - a.eta_dot) / (2.0 * h) - m.eta_ddot).norm() < 1e-5);
        }
    }

    #[test]
    fn hard_switch_is_the_new_reference() {
        let b = Blend {
            t0: 1.0,
            duration_s: 0.0,
        };
        let old = Reference::hold(Vec3::zeros());
        let new = Reference::hold(Vec3::new(1.0, 0.0, 0.0));
        assert_eq!(b.apply(1.0, &old, &new), new);
    }
}
