//! The first-order filter bank of eqs (9)–(10): T ż + z = ν_d, ż = T⁻¹(ν_d − z).
//!
//! Discretised exactly for a ν_d held over the step: z⁺ = z + (1 − e^{−h/T})(ν_d − z). The
//! derivative used by the law is the continuous ż = T⁻¹(ν_d − z) at the start of the step, so no
//! model quantity is ever differentiated (the point of DSC).

use crate::math::Vec3;

/// A bank of three first-order low-pass filters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilterBank {
    t: Vec3,
    z: Vec3,
    initialised: bool,
    /// The step the factors below were computed for (s); 0 at first (factors 0, as
    /// 1 − e⁰ = 0).
    h: f64,
    /// 1 − e^{−h/T} per filter, for `h`.
    a: Vec3,
}

impl FilterBank {
    /// Filters with time constants `t_s` (s, each > 0). The state is initialised to the first
    /// input (so ż = 0 at start-up instead of a kick).
    pub fn new(t_s: [f64; 3]) -> Self {
        Self {
            t: Vec3::from(t_s),
            z: Vec3::zeros(),
            initialised: false,
            h: 0.0,
            a: Vec3::zeros(),
        }
    }

    /// The state z.
    pub fn z(&self) -> Vec3 {
        self.z
    }

    /// Return (z, ż) for the input ν_d (eq 10), then advance z by `h` (eq 9).
    #[inline]
    pub fn step(&mut self, nu_d: &Vec3, h: f64) -> (Vec3, Vec3) {
        if !self.initialised {
            self.z = *nu_d;
            self.initialised = true;
        }
        let z = self.z;
        let zdot = (nu_d - z).component_div(&self.t);
        if h != self.h {
            // the factors depend on the step only: computed once for a fixed step
            for i in 0..3 {
                self.a[i] = 1.0 - (-h / self.t[i]).exp();
            }
            self.h = h;
        }
        for i in 0..3 {
            self.z[i] += self.a[i] * (nu_d[i] - self.z[i]);
        }
        (z, zdot)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_response_is_exact_first_order() {
        let mut f = FilterBank::new([0.2, 0.5, 1.0]);
        f.step(&Vec3::zeros(), 0.01);
        let u = Vec3::new(1.0, 2.0, -1.0);
        for _ in 0..100 {
            f.step(&u, 0.01);
        }
        // after 1 s: z = u (1 − e^{−1/T})
        let want = Vec3::new(
            1.0 - (-5.0f64).exp(),
            2.0 * (1.0 - (-2.0f64).exp()),
            -(1.0 - (-1.0f64).exp()),
        );
        assert!((f.z() - want).norm() < 1e-12, "{:?}", f.z());
        let (_, zdot) = f.step(&u, 0.01);
        assert!((zdot.x - (1.0 - f.z().x) / 0.2).abs() < 0.1);
    }
}
