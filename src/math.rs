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

/// True when every value is finite, without a branch per value: a value is ±∞ or NaN exactly
/// when its exponent bits are all ones, and the test is an integer OR over the slice (which
/// the compiler vectorises). The per-step input checks use it as their fast path and search
/// for the offending value only when it fails.
#[inline]
pub fn all_finite_slice(xs: &[f64]) -> bool {
    const EXPONENT: u64 = 0x7FF0_0000_0000_0000;
    xs.iter().fold(0u64, |acc, x| {
        acc | u64::from(x.to_bits() & EXPONENT == EXPONENT)
    }) == 0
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
    fn rotation_dot_matches_finite_difference() {
        let (psi, r, h) = (0.7, 0.3, 1e-6);
        let fd = (rotation(psi + r * h) - rotation(psi - r * h)) / (2.0 * h);
        assert!((fd - rotation_dot(psi, r)).norm() < 1e-8);
    }
}
