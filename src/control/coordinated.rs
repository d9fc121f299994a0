//! The coordinated first surface of eqs (17)–(19), generalised to any neighbour graph:
//!
//! s1_i = η_i − η_di + L_r Σ_{j∈N(i)} (η_i − η_j − δ_ij).
//!
//! This module computes the coupling sum from what module i last received of its neighbours
//! (never from the neighbours themselves); [`super::first_surface`] applies L_r.

use crate::math::{Vec3, pose_error};

/// Σ_j (η_i − η_j − δ_ij) over the neighbours for which a state has been received, heading
/// wrapped per term. `neighbours` yields (η_j as last received, δ_ij in the Earth frame).
#[inline]
pub fn coupling_sum<I>(eta_i: &Vec3, neighbours: I) -> Vec3
where
    I: IntoIterator<Item = (Vec3, Vec3)>,
{
    let mut acc = Vec3::zeros();
    for (eta_j, delta_ij) in neighbours {
        let rel = pose_error(eta_i, &eta_j);
        acc += pose_error(&rel, &delta_ij);
    }
    acc
}

#[cfg(test)]
mod tests {
    use super::*;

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
