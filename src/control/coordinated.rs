//! The coordinated first surface of eqs (17)–(19), generalised to any neighbour graph:
//!
//! s1_i = η_i − η_di + L_r Σ_{j∈N(i)} (η_i − η_j − δ_ij).
//!
//! This module computes the coupling sum from what module i last received of its neighbours
//! (never from the neighbours themselves); [`super::first_surface`] applies L_r.

use super::ControlError;
use crate::math::{Vec3, pose_error};
use serde::{Deserialize, Serialize};

/// How the coupling sum c = Σ_j(η_i − η_j − δ_ij) of eqs (17)–(19) enters the first surface.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub enum CouplingWeighting {
    /// The paper's s1 = e_i + L_r c (eqs 17–19), e_i = η_i − η_di. With d neighbours the
    /// module's own error enters with weight 1 + L_r d (3e₂ − e₁ − e₃ for the middle of a
    /// three-module chain with L_r = 1), so its own estimation noise is amplified 1 + L_r d
    /// times: the "noise tax" of coordinated DP.
    #[default]
    Paper,
    /// Normalised, on filtered neighbour states (an extension, not in the paper):
    ///
    /// s1 = (e_i + L_r c)/(1 + L_r d), with the neighbours' part low-passed:
    /// s1 = e_i + L_r F(n)/(1 + L_r d),  n = c − d e_i = −Σ_j (η_j + δ_ij − η_di),
    ///
    /// F a first-order low-pass with time constant `neighbour_filter_s` (0 = none). The own error
    /// keeps weight 1, exactly as in individual DP (same loop, same own-noise gain); each
    /// neighbour's error enters with weight L_r/(1 + L_r d) < 1/d through F. The coordinated mode
    /// is e = W F T e with W the weighted adjacency (row sums L_r d/(1 + L_r d) < 1) and T the
    /// module's closed loop from an s1 offset to η; it is stable whenever ρ(W)·max|T F| < 1 (small
    /// gain; `examples/tune.rs --margins` prints the phase margins), for any L_r if |T| ≤ 1.
    Normalised {
        /// Time constant of F on the neighbours' part (s), finite and ≥ 0.
        neighbour_filter_s: f64,
    },
}

/// The state of a [`CouplingWeighting`]: the neighbour count of this step and F's state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CouplingShaper {
    weighting: CouplingWeighting,
    d: usize,
    state: Vec3,
    dt: f64,
    alpha: f64,
}

impl CouplingShaper {
    /// A shaper for `w` (refuses a negative or non-finite filter constant).
    pub fn new(w: CouplingWeighting) -> Result<Self, ControlError> {
        if let CouplingWeighting::Normalised { neighbour_filter_s } = w
            && !(neighbour_filter_s.is_finite() && neighbour_filter_s >= 0.0)
        {
            return Err(ControlError::BadGain {
                name: "coupling_weighting.neighbour_filter_s",
                value: neighbour_filter_s,
                why: "must be finite and ≥ 0",
            });
        }
        Ok(Self {
            weighting: w,
            ..Self::default()
        })
    }

    /// How many neighbours the coupling sum of the coming step covers.
    #[inline]
    pub fn set_neighbour_count(&mut self, d: usize) {
        self.d = d;
    }

    /// The coupling term c' such that the law's s1 = e_i + L_r c' (see [`CouplingWeighting`]):
    /// `c` itself for the paper's weighting.
    #[inline]
    pub fn shape(&mut self, c: &Vec3, eta: &Vec3, eta_d: &Vec3, l_r: &[f64; 3], dt: f64) -> Vec3 {
        let CouplingWeighting::Normalised { neighbour_filter_s } = self.weighting else {
            return *c;
        };
        if self.d == 0 {
            // not coordinated: F restarts from zero, so the coupling engages smoothly
            self.state = Vec3::zeros();
            return Vec3::zeros();
        }
        let d = self.d as f64;
        let n = c - d * pose_error(eta, eta_d);
        let nf = if neighbour_filter_s == 0.0 {
            n
        } else {
            if dt != self.dt {
                self.dt = dt;
                self.alpha = 1.0 - (-dt / neighbour_filter_s).exp();
            }
            self.state += self.alpha * (n - self.state);
            self.state
        };
        Vec3::new(
            nf.x / (1.0 + l_r[0] * d),
            nf.y / (1.0 + l_r[1] * d),
            nf.z / (1.0 + l_r[2] * d),
        )
    }
}

/// Σ_j (η_i − η_j − δ_ij) over the neighbours for which a state has been received, heading
/// wrapped per term. `neighbours` yields (η_j as last received, δ_ij in the Earth frame).
#[inline]
pub fn coupling_sum<I>(eta_i: &Vec3, neighbours: I) -> Vec3
where
    I: IntoIterator<Item = (Vec3, Vec3)>,
{
    coupling_sum_count(eta_i, neighbours).0
}

/// [`coupling_sum`] and the number of neighbours it covered.
#[inline]
pub fn coupling_sum_count<I>(eta_i: &Vec3, neighbours: I) -> (Vec3, usize)
where
    I: IntoIterator<Item = (Vec3, Vec3)>,
{
    let mut acc = Vec3::zeros();
    let mut d = 0;
    for (eta_j, delta_ij) in neighbours {
        let rel = pose_error(eta_i, &eta_j);
        acc += pose_error(&rel, &delta_ij);
        d += 1;
    }
    (acc, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalised_weighting_keeps_the_own_error_at_weight_one() {
        // middle module, L_r = 1: paper s1 = 3e₂ − e₁ − e₃; normalised s1 = e₂ − (e₁ + e₃)/3
        let (e1, e2, e3) = (0.01, 0.02, -0.005);
        let d21 = Vec3::new(2.1, 0.0, 0.0);
        let d23 = Vec3::new(-2.1, 0.0, 0.0);
        let ed2 = Vec3::new(10.0, 5.0, 0.0);
        let eta1 = ed2 - d21 + Vec3::new(e1, 0.0, 0.0);
        let eta2 = ed2 + Vec3::new(e2, 0.0, 0.0);
        let eta3 = ed2 - d23 + Vec3::new(e3, 0.0, 0.0);
        let c = coupling_sum(&eta2, [(eta1, d21), (eta3, d23)]);
        assert!((c.x - (2.0 * e2 - e1 - e3)).abs() < 1e-12);
        let mut p = CouplingShaper::new(CouplingWeighting::Paper).unwrap();
        assert_eq!(p.shape(&c, &eta2, &ed2, &[1.0; 3], 0.01), c);
        let mut n = CouplingShaper::new(CouplingWeighting::Normalised {
            neighbour_filter_s: 0.0,
        })
        .unwrap();
        n.set_neighbour_count(2);
        let s1 = e2 + n.shape(&c, &eta2, &ed2, &[1.0; 3], 0.01).x;
        assert!((s1 - (e2 - (e1 + e3) / 3.0)).abs() < 1e-12, "{s1}");
        // own-noise gain: a change of η₂ alone moves s1 one for one
        let bump = Vec3::new(1e-3, 0.0, 0.0);
        let c2 = coupling_sum(&(eta2 + bump), [(eta1, d21), (eta3, d23)]);
        let s1b = e2 + 1e-3 + n.shape(&c2, &(eta2 + bump), &ed2, &[1.0; 3], 0.01).x;
        assert!((s1b - s1 - 1e-3).abs() < 1e-12);
        // not coordinated: nothing
        n.set_neighbour_count(0);
        assert_eq!(n.shape(&c, &eta2, &ed2, &[1.0; 3], 0.01), Vec3::zeros());
        assert!(
            CouplingShaper::new(CouplingWeighting::Normalised {
                neighbour_filter_s: -1.0
            })
            .is_err()
        );
    }

    #[test]
    fn coupling_matches_eq_18_for_the_middle_module() {
        // η2 − η1 − δ21 + η2 − η3 − δ23
        let e1 = Vec3::new(0.0, 0.0, 0.0);
        let e2 = Vec3::new(2.15, 0.01, 0.02);
        let e3 = Vec3::new(4.2, -0.01, -0.01);
        let d21 = Vec3::new(2.1, 0.0, 0.0);
        let d23 = Vec3::new(-2.1, 0.0, 0.0);
        let c = coupling_sum(&e2, [(e1, d21), (e3, d23)]);
        let want = (e2 - e1 - d21) + (e2 - e3 - d23);
        assert!((c - want).norm() < 1e-12);
    }

    #[test]
    fn heading_terms_are_wrapped() {
        let ei = Vec3::new(0.0, 0.0, 3.1);
        let ej = Vec3::new(0.0, 0.0, -3.1);
        let c = coupling_sum(&ei, [(ej, Vec3::zeros())]);
        assert!((c.z - (6.2 - 2.0 * std::f64::consts::PI)).abs() < 1e-12);
    }
}
