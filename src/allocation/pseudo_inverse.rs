//! Extended thrust configuration with a weighted pseudo-inverse, saturation and
//! redistribution (vessel-data.md E).
//!
//! Per thruster i the components (F_xi, F_yi) enter τ linearly through the 3×2 block
//! T_i = [[1, 0], [0, 1], [−l_yi, l_xi]]. With W = diag(w_i I₂) the minimum of Σ w_i‖f_i‖²
//! subject to T f = τ is f = W⁻¹Tᵀ(T W⁻¹Tᵀ)⁻¹ τ; per thruster f_i = w_i⁻¹ T_iᵀ G⁻¹ τ with
//! G = Σ w_i⁻¹ T_i T_iᵀ. The 2×3 gains w_i⁻¹ T_iᵀ G⁻¹ are precomputed whenever the weights or the
//! failure set change, so the unsaturated path is one 2×3 product per thruster.
//!
//! Saturation: thrusters whose ‖f_i‖ exceeds F_max are fixed at F_max along their direction and
//! the remaining τ is solved for by the others (repeated until nothing new saturates). If that
//! cannot reach τ, the demand is infeasible for this heuristic and the **axis priority** applies:
//! the yaw moment N is kept as fully as possible (scaled by s_N ∈ [0, 1]), then the horizontal
//! force (X, Y) is scaled by one common factor s_F ∈ [0, 1] (its direction kept), both the
//! largest values for which no thruster exceeds F_max.

// Index loops over the fixed-capacity arrays read more clearly than zipped iterators here.
#![allow(clippy::needless_range_loop)]

use super::AllocError;
use super::thruster::{MAX_THRUSTERS, ThrusterSpec};
use crate::math::{Mat3, Vec3};
use nalgebra::{Matrix2x3, Vector2};

/// Cartesian thrust per thruster (N).
pub(crate) type Cart = [Vector2<f64>; MAX_THRUSTERS];

/// Relative tolerance on F_max before a thruster counts as saturated.
const SAT_TOL: f64 = 1e-12;

/// The weighted pseudo-inverse allocator (see the module docs for the algorithm).
#[derive(Clone, Debug)]
pub struct PseudoInverseAllocator {
    count: usize,
    specs: [ThrusterSpec; MAX_THRUSTERS],
    inv_weights: [f64; MAX_THRUSTERS],
    active: [bool; MAX_THRUSTERS],
    gains: [Matrix2x3<f64>; MAX_THRUSTERS],
    /// Null-space bias pattern (N), largest thruster at `bias_n`; zeros when `bias_n` = 0.
    bias: Cart,
    bias_n: f64,
}

/// Result of one pseudo-inverse allocation in Cartesian form.
#[derive(Clone, Copy, Debug)]
pub(crate) struct PiOutcome {
    /// Per-thruster (F_x, F_y) (N); zero for failed thrusters.
    pub f: Cart,
    /// True when any thruster hit F_max or τ could not be reached.
    pub saturated: bool,
}

#[inline]
fn block(spec: &ThrusterSpec) -> nalgebra::Matrix3x2<f64> {
    nalgebra::Matrix3x2::new(1.0, 0.0, 0.0, 1.0, -spec.y_m, spec.x_m)
}

impl PseudoInverseAllocator {
    /// Build for `specs` (already validated) with per-thruster weights w_i (> 0; empty = all 1).
    pub fn new(specs: &[ThrusterSpec], weights: &[f64]) -> Result<Self, AllocError> {
        let spec_arr = super::thruster::spec_array(specs)?;
        let mut inv_weights = [0.0; MAX_THRUSTERS];
        if !weights.is_empty() && weights.len() != specs.len() {
            return Err(AllocError::InvalidConfig {
                field: "weights",
                value: weights.len() as f64,
                reason: "length must equal the number of thrusters (or be empty)",
            });
        }
        for (i, iw) in inv_weights.iter_mut().enumerate().take(specs.len()) {
            let w = weights.get(i).copied().unwrap_or(1.0);
            if !(w.is_finite() && w > 0.0) {
                return Err(AllocError::InvalidConfig {
                    field: "weights",
                    value: w,
                    reason: "each weight must be finite and > 0",
                });
            }
            *iw = 1.0 / w;
        }
        let mut active = [false; MAX_THRUSTERS];
        active[..specs.len()].fill(true);
        let mut a = Self {
            count: specs.len(),
            specs: spec_arr,
            inv_weights,
            active,
            gains: [Matrix2x3::zeros(); MAX_THRUSTERS],
            bias: [Vector2::zeros(); MAX_THRUSTERS],
            bias_n: 0.0,
        };
        a.rebuild();
        Ok(a)
    }

    /// Set the thrust bias (N, finite, ≥ 0, below the smallest F_max): a null-space pattern
    /// added to every unsaturated allocation so that small, sign-changing demands change the
    /// thrusters' magnitudes instead of swinging their angles. 0 = no bias.
    pub fn set_bias(&mut self, bias_n: f64) -> Result<(), AllocError> {
        let fmin = self.specs[..self.count]
            .iter()
            .map(|s| s.max_thrust_n)
            .fold(f64::INFINITY, f64::min);
        if !(bias_n.is_finite() && bias_n >= 0.0 && bias_n < fmin) {
            return Err(AllocError::InvalidConfig {
                field: "bias_n",
                value: bias_n,
                reason: "must be finite, >= 0 and below the smallest max_thrust_n",
            });
        }
        self.bias_n = bias_n;
        self.rebuild();
        Ok(())
    }

    /// The null-space bias pattern per thruster (N); T·bias = 0 (vessel-data.md E).
    pub fn bias_pattern(&self) -> &[Vector2<f64>] {
        &self.bias[..self.count]
    }

    /// Mark thruster `i` failed (removed from the allocation) or back in service; recomputes
    /// the pseudo-inverse.
    pub fn set_failed(&mut self, i: usize, failed: bool) -> Result<(), AllocError> {
        if i >= self.count {
            return Err(AllocError::IndexOutOfRange {
                index: i,
                count: self.count,
            });
        }
        self.active[i] = !failed;
        self.rebuild();
        Ok(())
    }

    fn rebuild(&mut self) {
        let active = self.active;
        self.gains = self.subset_gains(&active);
        self.bias = [Vector2::zeros(); MAX_THRUSTERS];
        if self.bias_n <= 0.0 {
            return;
        }
        // Start from every working thruster pointing radially outwards (T·f = 0 for a layout
        // symmetric about the origin), then remove what T still sees (needed when a thruster
        // has failed): b = f_r − W⁻¹Tᵀ G⁻¹ T f_r, so T b = 0 exactly. Scale the largest to bias_n.
        let n = self.count;
        let mut tau_r = Vec3::zeros();
        for i in 0..n {
            if active[i] {
                let r = Vector2::new(self.specs[i].x_m, self.specs[i].y_m);
                let norm = r.norm();
                self.bias[i] = if norm > 0.0 {
                    r / norm
                } else {
                    Vector2::zeros()
                };
                tau_r += block(&self.specs[i]) * self.bias[i];
            }
        }
        let mut largest: f64 = 0.0;
        for i in 0..n {
            if active[i] {
                self.bias[i] -= self.gains[i] * tau_r;
                largest = largest.max(self.bias[i].norm());
            }
        }
        let scale = if largest > 1e-9 {
            self.bias_n / largest
        } else {
            0.0
        };
        for b in self.bias.iter_mut().take(n) {
            *b *= scale;
        }
    }

    /// Add s·bias with the largest s ∈ [0, 1] that keeps every thruster within F_max.
    fn add_bias(&self, f: &mut Cart) {
        let mut s: f64 = 1.0;
        for i in 0..self.count {
            let b = self.bias[i];
            let bb = b.norm_squared();
            if bb > 0.0 {
                // |f + s b|² ≤ F_max²: bb s² + 2 (f·b) s + (|f|² − F_max²) ≤ 0
                let fmax = self.specs[i].max_thrust_n;
                let fb = f[i].dot(&b);
                let c = (f[i].norm_squared() - fmax * fmax).min(0.0);
                let root = (-fb + (fb * fb - bb * c).max(0.0).sqrt()) / bb;
                s = s.min(root.max(0.0));
            }
        }
        for i in 0..self.count {
            f[i] += s * self.bias[i];
        }
    }

    /// Gains w_i⁻¹ T_iᵀ G⁻¹ for the thrusters in `set` (zero for the others). When G is singular
    /// (e.g. only one thruster left) a slightly damped inverse gives the least-squares effort.
    fn subset_gains(&self, set: &[bool; MAX_THRUSTERS]) -> [Matrix2x3<f64>; MAX_THRUSTERS] {
        let mut g = Mat3::zeros();
        for i in 0..self.count {
            if set[i] {
                let t = block(&self.specs[i]);
                g += self.inv_weights[i] * t * t.transpose();
            }
        }
        let ginv = invert_psd(&g);
        let mut out = [Matrix2x3::zeros(); MAX_THRUSTERS];
        for i in 0..self.count {
            if set[i] {
                out[i] = self.inv_weights[i] * block(&self.specs[i]).transpose() * ginv;
            }
        }
        out
    }

    /// Allocate τ (body frame, N, N, N·m) to per-thruster Cartesian thrust.
    pub(crate) fn solve(&self, tau: &Vec3) -> PiOutcome {
        let n = self.count;
        let mut f: Cart = [Vector2::zeros(); MAX_THRUSTERS];
        for i in 0..n {
            f[i] = self.gains[i] * tau;
        }
        if (0..n).all(|i| !self.over(i, &f[i])) {
            if self.bias_n > 0.0 {
                self.add_bias(&mut f);
            }
            return PiOutcome {
                f,
                saturated: false,
            };
        }
        if let Some(f) = self.redistribute(tau, f) {
            return PiOutcome { f, saturated: true };
        }
        PiOutcome {
            f: self.prioritised(tau),
            saturated: true,
        }
    }

    #[inline]
    fn over(&self, i: usize, f: &Vector2<f64>) -> bool {
        f.norm() > self.specs[i].max_thrust_n * (1.0 + SAT_TOL)
    }

    /// Fix saturated thrusters at F_max, solve the rest for the remaining τ; `None` when τ
    /// cannot be reached this way.
    fn redistribute(&self, tau: &Vec3, mut f: Cart) -> Option<Cart> {
        let n = self.count;
        let mut free = self.active;
        for _ in 0..n {
            let mut fixed_tau = Vec3::zeros();
            for i in 0..n {
                if free[i] && self.over(i, &f[i]) {
                    f[i] *= self.specs[i].max_thrust_n / f[i].norm();
                    free[i] = false;
                }
                if self.active[i] && !free[i] {
                    fixed_tau += block(&self.specs[i]) * f[i];
                }
            }
            if !full_rank(&self.specs, &free, n) {
                return None;
            }
            let gains = self.subset_gains(&free);
            let rest = tau - fixed_tau;
            for i in 0..n {
                if free[i] {
                    f[i] = gains[i] * rest;
                }
            }
            if (0..n).all(|i| !free[i] || !self.over(i, &f[i])) {
                return Some(f);
            }
        }
        None
    }

    /// Axis priority for an infeasible τ: keep N (scaled by s_N), then scale (X, Y) by s_F.
    fn prioritised(&self, tau: &Vec3) -> Cart {
        let n = self.count;
        let yaw = Vec3::new(0.0, 0.0, tau.z);
        let force = Vec3::new(tau.x, tau.y, 0.0);
        let mut s_n: f64 = 1.0;
        for i in 0..n {
            let a = (self.gains[i] * yaw).norm();
            if a > 0.0 {
                s_n = s_n.min(self.specs[i].max_thrust_n / a);
            }
        }
        let mut s_f: f64 = 1.0;
        for i in 0..n {
            let a = s_n * (self.gains[i] * yaw);
            let b = self.gains[i] * force;
            let (bb, ab) = (b.norm_squared(), a.dot(&b));
            if bb > 0.0 {
                let fmax = self.specs[i].max_thrust_n;
                let c = (a.norm_squared() - fmax * fmax).min(0.0);
                let s = (-ab + (ab * ab - bb * c).max(0.0).sqrt()) / bb;
                s_f = s_f.min(s.max(0.0));
            }
        }
        let mut f: Cart = [Vector2::zeros(); MAX_THRUSTERS];
        for i in 0..n {
            f[i] = self.gains[i] * Vec3::new(s_f * tau.x, s_f * tau.y, s_n * tau.z);
            // Guard the last ulp so the result never exceeds F_max.
            let fmax = self.specs[i].max_thrust_n;
            let norm = f[i].norm();
            if norm > fmax {
                f[i] *= fmax / norm;
            }
        }
        f
    }

    #[cfg(test)]
    /// The extended thrust configuration T (3 × 2n) times f: the τ the Cartesian thrusts give.
    pub(crate) fn tau_of(&self, f: &Cart) -> Vec3 {
        (0..self.count)
            .filter(|&i| self.active[i])
            .map(|i| block(&self.specs[i]) * f[i])
            .sum()
    }
}

/// True when the thrusters in `set` span all three DOF.
fn full_rank(specs: &[ThrusterSpec; MAX_THRUSTERS], set: &[bool; MAX_THRUSTERS], n: usize) -> bool {
    let mut g = Mat3::zeros();
    for i in 0..n {
        if set[i] {
            let t = block(&specs[i]);
            g += t * t.transpose();
        }
    }
    well_conditioned(&g)
}

fn well_conditioned(g: &Mat3) -> bool {
    let tr = g.trace();
    tr > 0.0 && g.determinant() > 1e-10 * tr * tr * tr
}

/// Inverse of a symmetric positive semi-definite 3×3; damped when (nearly) singular.
fn invert_psd(g: &Mat3) -> Mat3 {
    if well_conditioned(g)
        && let Some(inv) = g.try_inverse()
    {
        return inv;
    }
    let mu = 1e-9 * g.trace().max(1e-12);
    (g + mu * Mat3::identity())
        .try_inverse()
        .unwrap_or_else(Mat3::zeros)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn corners() -> PseudoInverseAllocator {
        PseudoInverseAllocator::new(&ThrusterSpec::module_corners(), &[]).unwrap()
    }

    fn max_norm(f: &Cart) -> f64 {
        f.iter().map(|v| v.norm()).fold(0.0, f64::max)
    }

    #[test]
    fn achievable_tau_is_reproduced() {
        let a = corners();
        for tau in [
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.3, -0.8, 0.2),
            Vec3::new(-2.0, 1.0, -0.5),
            Vec3::new(0.0, 0.0, 1.0),
        ] {
            let out = a.solve(&tau);
            assert!(!out.saturated);
            assert!((a.tau_of(&out.f) - tau).norm() < 1e-9, "{tau}");
        }
    }

    #[test]
    fn pure_surge_by_hand() {
        // Symmetric layout, equal weights: 4 N surge = 1 N surge from each thruster.
        let a = corners();
        let out = a.solve(&Vec3::new(4.0, 0.0, 0.0));
        for v in &out.f[..4] {
            assert!((v - Vector2::new(1.0, 0.0)).norm() < 1e-12, "{v}");
        }
    }

    #[test]
    fn redistribution_reaches_tau_min_norm_cannot() {
        // Surge + sway + yaw: the min-norm solution overloads two thrusters, the others take the rest.
        let a = corners();
        let tau = Vec3::new(4.5, 4.5, 1.8);
        let unsat: f64 = a.gains.iter().map(|g| (g * tau).norm()).fold(0.0, f64::max);
        assert!(
            unsat > 2.0,
            "test demand must saturate the min-norm solution: {unsat}"
        );
        let out = a.solve(&tau);
        assert!(out.saturated);
        assert!(max_norm(&out.f) <= 2.0 + 1e-9);
        assert!((a.tau_of(&out.f) - tau).norm() < 1e-9);
    }

    #[test]
    fn infeasible_keeps_yaw_then_scales_force() {
        let a = corners();
        // 4 × 2 N = 8 N is the most surge there is; ask 20 N surge, 10 N sway, 0.5 N·m yaw.
        let tau = Vec3::new(20.0, 10.0, 0.5);
        let out = a.solve(&tau);
        assert!(out.saturated);
        assert!(max_norm(&out.f) <= 2.0 + 1e-9);
        let got = a.tau_of(&out.f);
        assert!((got.z - 0.5).abs() < 1e-9, "yaw not kept: {got}");
        let s = got.x / tau.x;
        assert!(s > 0.05 && s < 1.0, "{got}");
        assert!(
            (got.y / tau.y - s).abs() < 1e-9,
            "force direction not kept: {got}"
        );
        // Best effort: at least one thruster at its limit.
        assert!(max_norm(&out.f) > 2.0 - 1e-9);
    }

    #[test]
    fn infeasible_yaw_alone_is_scaled_and_force_dropped() {
        let a = corners();
        let tau = Vec3::new(1.0, 0.0, 50.0);
        let out = a.solve(&tau);
        let got = a.tau_of(&out.f);
        assert!(max_norm(&out.f) <= 2.0 + 1e-9);
        assert!(got.z > 0.0 && got.z < 50.0);
        assert!(got.x.abs() < 1e-9 && got.y.abs() < 1e-9, "{got}");
    }

    #[test]
    fn one_failed_of_four_still_reproduces() {
        let mut a = corners();
        a.set_failed(1, true).unwrap();
        for tau in [Vec3::new(1.0, 0.5, 0.1), Vec3::new(-0.5, 1.0, -0.3)] {
            let out = a.solve(&tau);
            assert_eq!(out.f[1], Vector2::zeros());
            assert!((a.tau_of(&out.f) - tau).norm() < 1e-9, "{tau}");
        }
        a.set_failed(1, false).unwrap();
        assert!(a.set_failed(7, true).is_err());
    }

    #[test]
    fn weights_shift_effort() {
        let a = PseudoInverseAllocator::new(&ThrusterSpec::module_corners(), &[1.0, 1.0, 4.0, 4.0])
            .unwrap();
        let tau = Vec3::new(1.0, 0.0, 0.0);
        let out = a.solve(&tau);
        assert!((a.tau_of(&out.f) - tau).norm() < 1e-9);
        assert!(out.f[0].norm() > 3.0 * out.f[2].norm());
        assert!(PseudoInverseAllocator::new(&ThrusterSpec::module_corners(), &[1.0]).is_err());
        assert!(
            PseudoInverseAllocator::new(&ThrusterSpec::module_corners(), &[1.0, 0.0, 1.0, 1.0])
                .is_err()
        );
    }
}
