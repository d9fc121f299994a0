//! Small numeric helpers shared by every layer: the rotation J(ψ) of eq. (3), angle wrapping.

use nalgebra::{Matrix3, Vector3};

/// A 3-vector over (surge, sway, yaw) or (x, y, ψ).
pub type Vec3 = Vector3<f64>;
/// A 3×3 matrix over (surge, sway, yaw).
pub type Mat3 = Matrix3<f64>;

/// Wrap an angle to (−π, π] (rad).
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    if a > -PI && a <= PI {
        return a;
    }
    let w = (a + PI).rem_euclid(TAU) - PI;
    if w <= -PI { w + TAU } else { w }
}

/// Pose difference η_a − η_b with the heading component wrapped to (−π, π].
#[inline]
pub fn pose_error(a: &Vec3, b: &Vec3) -> Vec3 {
    Vec3::new(a.x - b.x, a.y - b.y, wrap_angle(a.z - b.z))
}

/// The kinematic rotation J(ψ) of eqs (2)–(3): η̇ = J(ψ) ν.
#[inline]
pub fn rotation(psi: f64) -> Mat3 {
    let (s, c) = psi.sin_cos();
    Mat3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// dJ/dt = J(ψ) S(r), S(r) = [[0, −r, 0], [r, 0, 0], [0, 0, 0]].
#[inline]
pub fn rotation_dot(psi: f64, r: f64) -> Mat3 {
    let (s, c) = psi.sin_cos();
    Mat3::new(-s * r, -c * r, 0.0, c * r, -s * r, 0.0, 0.0, 0.0, 0.0)
}

/// Rotate a planar offset [dx, dy, dψ] by angle `theta` (the ψ component is unchanged).
#[inline]
pub fn rotate_offset(offset: &Vec3, theta: f64) -> Vec3 {
    rotation(theta) * offset
}

/// True when every component is finite.
#[inline]
pub fn all_finite(v: &Vec3) -> bool {
    all_finite_slice(v.as_slice())
}

/// True when every value is finite, without a branch per value: the sum of x − x over the
/// slice is 0 exactly when every x is finite (NaN otherwise). The per-step input checks use it as their fast path and search
/// for the offending value only when it fails.
#[inline]
pub fn all_finite_slice(xs: &[f64]) -> bool {
    // x − x: +0 for a finite x, NaN for ±∞ and NaN (see `non_finite_probe`)
    xs.iter().fold(0.0, |acc, &x| acc + nan_unless_finite(x)) == 0.0
}

/// NaN when some component of `v` is ±∞ or NaN, else 0: x − x is +0 for every finite x and
/// NaN otherwise, so a sum of these over a step's inputs is 0 exactly when all of them are
/// finite (two instructions a value, no branch, no copy). The per-step input checks use it.
#[inline]
pub fn non_finite_probe(v: &Vec3) -> f64 {
    nan_unless_finite(v.x) + nan_unless_finite(v.y) + nan_unless_finite(v.z)
}

/// x − x: +0 for a finite x, NaN for ±∞ and NaN (the one-value [`non_finite_probe`]).
#[inline]
#[allow(
    clippy::eq_op,
    reason = "x − x is the test: NaN exactly when x is not finite"
)]
pub fn nan_unless_finite(x: f64) -> f64 {
    x - x
}

/// The squared distance `x² + y²` against `r²` with a 0.1 % margin either side, when that
/// decides how `x.hypot(y)` compares with `r`: `Some(true)` if surely below, `Some(false)`
/// if surely above, `None` when too close to call (or `r` is not a positive normal radius, or
/// a value is NaN). The squares' rounding error is ~1e-16 relative and `hypot`'s below one ulp,
/// far inside the margin, so the answer is the one `hypot` would give.
#[inline]
fn hypot_vs(x: f64, y: f64, r: f64) -> Option<bool> {
    let (s, r2) = (x * x + y * y, r * r);
    if !(r > 0.0 && r2.is_finite() && r2 >= 1e-200) {
        return None;
    }
    if s < r2 * 0.999 {
        Some(true)
    } else if s > r2 * 1.001 {
        Some(false)
    } else {
        None
    }
}

/// `x.hypot(y) < r`, exactly, without the libm call unless the squares are within 0.1 % of
/// `r²` (the per-step gate and condition tests).
#[inline]
pub fn hypot_below(x: f64, y: f64, r: f64) -> bool {
    match hypot_vs(x, y, r) {
        Some(below) => below,
        None => x.hypot(y) < r,
    }
}

/// `x.hypot(y) > r`, exactly, without the libm call unless the squares are within 0.1 % of
/// `r²`.
#[inline]
pub fn hypot_above(x: f64, y: f64, r: f64) -> bool {
    match hypot_vs(x, y, r) {
        Some(below) => !below,
        None => x.hypot(y) > r,
    }
}

/// `peak.max(x.hypot(y))`, exactly, without the libm call unless the squares are within 0.1 %
/// of `peak²` or above it (a running peak rises rarely: most samples are surely below).
#[inline]
pub fn hypot_max(peak: f64, x: f64, y: f64) -> f64 {
    if hypot_below(x, y, peak) {
        peak
    } else {
        peak.max(x.hypot(y))
    }
}

/// A rotation J(ψ) kept for the last angle it was asked for: a value that changes rarely (the
/// formation heading) is rotated by without a `sin_cos` per step. The matrix is the one
/// [`rotation`] returns for that angle, bit for bit.
#[derive(Clone, Copy, Debug)]
pub struct RotationCache {
    psi_bits: u64,
    sin: f64,
    cos: f64,
}

impl Default for RotationCache {
    fn default() -> Self {
        // NaN bits no angle compares equal to as a value; the first `get` fills the cache
        Self {
            psi_bits: f64::NAN.to_bits(),
            sin: f64::NAN,
            cos: f64::NAN,
        }
    }
}

impl RotationCache {
    /// J(ψ), from the cache when `psi` is the last angle (bit for bit).
    #[inline]
    pub fn get(&mut self, psi: f64) -> Mat3 {
        if psi.to_bits() != self.psi_bits || psi.is_nan() {
            let (s, c) = psi.sin_cos();
            *self = Self {
                psi_bits: psi.to_bits(),
                sin: s,
                cos: c,
            };
        }
        let (s, c) = (self.sin, self.cos);
        Mat3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
    }
}

/// The SplitMix64 finaliser: a bijective mix of 64 bits, used to derive independent seeds from
/// a scenario seed and indices.
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn wrap_is_in_half_open_interval() {
        for k in -20..=20 {
            let a = 0.37 + k as f64 * 1.1;
            let w = wrap_angle(a);
            assert!(w > -PI && w <= PI, "{a} -> {w}");
            assert!(
                ((a - w) / (2.0 * PI)).fract().abs() < 1e-9
                    || ((a - w) / (2.0 * PI)).fract().abs() > 1.0 - 1e-9
            );
        }
        assert_eq!(wrap_angle(PI), PI);
        assert_eq!(wrap_angle(-PI), PI);
    }

    #[test]
    fn rotation_is_orthogonal() {
        for k in 0..50 {
            let j = rotation(k as f64 * 0.31 - 7.0);
            let e = j.transpose() * j - Mat3::identity();
            assert!(e.norm() < 1e-14);
            assert!((j.determinant() - 1.0).abs() < 1e-14);
        }
    }

    #[test]
    fn hypot_comparisons_agree_with_hypot() {
        let r = 0.5;
        for i in -300..=300 {
            for j in [
                -0.7,
                -0.3,
                0.0,
                1e-170,
                0.2,
                0.35355339059327373,
                0.499,
                0.5,
            ] {
                let x = i as f64 * 0.0021;
                assert_eq!(hypot_below(x, j, r), x.hypot(j) < r, "{x} {j}");
                assert_eq!(hypot_above(x, j, r), x.hypot(j) > r, "{x} {j}");
            }
        }
        for (x, y, r) in [
            (f64::NAN, 0.0, 1.0),
            (f64::INFINITY, 0.0, 1.0),
            (3.0, 4.0, 5.0),
            (3.0, 4.0, -1.0),
            (1e200, 1e200, 1e300),
            (1e-160, 0.0, 1e-160),
        ] {
            assert_eq!(hypot_below(x, y, r), x.hypot(y) < r, "{x} {y} {r}");
            assert_eq!(hypot_above(x, y, r), x.hypot(y) > r, "{x} {y} {r}");
        }
    }

    #[test]
    fn hypot_max_is_the_running_max_of_hypot_bit_for_bit() {
        // a running peak over a sweep that rises, hovers at the peak and falls, and over the
        // edge values: the same bits as `peak.max(x.hypot(y))` at every sample
        let (mut fast, mut slow) = (0.0_f64, 0.0_f64);
        for i in 0..20_000 {
            let t = i as f64 * 1e-3;
            let (x, y) = (
                (3.0 * t).sin() * t.min(5.0),
                (1.7 * t).cos() * (0.5 + 1e-4 * t),
            );
            fast = hypot_max(fast, x, y);
            slow = slow.max(x.hypot(y));
            assert_eq!(fast.to_bits(), slow.to_bits(), "{x} {y}");
        }
        for (peak, x, y) in [
            (0.0, 0.0, 0.0),
            (0.0, 1e-170, 0.0),
            (5.0, 3.0, 4.0),
            (5.0, 3.0, 4.000_000_000_000_001),
            (1.0, f64::NAN, 0.0),
            (f64::NAN, 3.0, 4.0),
            (1.0, f64::INFINITY, 0.0),
            (1e300, 1e200, 1e200),
            (-1.0, 0.5, 0.0),
        ] {
            assert_eq!(
                hypot_max(peak, x, y).to_bits(),
                peak.max(x.hypot(y)).to_bits(),
                "{peak} {x} {y}"
            );
        }
    }

    #[test]
    fn rotation_cache_is_rotation_bit_for_bit() {
        let mut c = RotationCache::default();
        for psi in [0.3, 0.3, -2.0, f64::NAN, 0.0, -0.0, 1e9] {
            let (a, b) = (c.get(psi), rotation(psi));
            for k in 0..9 {
                assert_eq!(a[k].to_bits(), b[k].to_bits(), "{psi}");
            }
        }
        assert_eq!(non_finite_probe(&Vec3::new(1.0, -2.0, f64::MAX)), 0.0);
        assert!(non_finite_probe(&Vec3::new(1.0, f64::NAN, 3.0)).is_nan());
        assert!(non_finite_probe(&Vec3::new(1.0, 2.0, f64::NEG_INFINITY)).is_nan());
        assert!(all_finite_slice(&[0.0, -0.0, 1e308, -5e-324]));
        assert!(!all_finite_slice(&[0.0, f64::INFINITY]));
        assert!(!all_finite_slice(&[f64::NAN, 1.0]));
    }

    #[test]
    fn rotation_dot_matches_finite_difference() {
        let (psi, r, h) = (0.7, 0.3, 1e-6);
        let fd = (rotation(psi + r * h) - rotation(psi - r * h)) / (2.0 * h);
        assert!((fd - rotation_dot(psi, r)).norm() < 1e-8);
    }
}
