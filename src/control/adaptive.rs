//! The adaptive DSC law, eqs (5), (10), (11), (14), (21), (25):
//!
//! τ = Y(ν, ż, ψ) â − K_D s2 (21),   â̇ = −Γ Yᵀ s2 (25),
//!
//! with the regressor of eq (22) extended by a linear-damping group (only with damping
//! feed-forward on) and an Earth-fixed bias b (so a constant environmental load is estimated and
//! rejected: the robust law alone leaves the offset τ_env/(λ1 k_D)). The model written linearly in
//! a = [m11, m22, m23, m33, d11, d22, d33, b_N, b_E, b_ψ] is
//!
//! C(ν)ν + M ż [+ diag(d) ν] − Jᵀ(ψ) b = Y(ν, ż, ψ) a,
//!
//! with C(ν) built from M (see `plant::vessel::coriolis`):
//!
//! ```text
//!        m11   m22    m23        m33  d11 d22 d33   b (3 columns)
//! Y = [ ż1   −v r    −r²         0    u   0   0 ] [        ]
//!     [ u r   ż2     ż3          0    0   v   0 ] [ −Jᵀ(ψ) ]
//!     [ −u v  u v    ż2 + u r    ż3   0   0   r ] [        ]
//! ```
//!
//! â is kept in a box by projection (masses within [0.1, 10] × nominal, damping ≥ 0, |b̂| ≤
//! `bias_limit`), which keeps V̇ ≤ −s2ᵀ K_D s2 of eq (26) and â bounded under noise.

use super::filter::FilterBank;
use super::robust::dsc_surfaces;
use super::{
    AdaptationGains, ControlError, ControlInput, Controller, ControllerModel, DscGains, Surfaces,
    check_input, check_positive,
};
use crate::math::{Vec3, rotation};
use crate::units::TimeStep;
use nalgebra::{SMatrix, SVector};

/// Number of adapted parameters.
pub const P: usize = 10;
/// The parameter vector a of eq (22).
pub type Params = SVector<f64, P>;
/// The regressor Y of eq (22).
pub type Regressor = SMatrix<f64, 3, P>;

/// Index of b̂ in â.
pub const BIAS: usize = 7;

/// The regressor Y(ν, ż, ψ) of eq (22) (see the module docs); `with_damping` fills the damping
/// group (else those columns are zero and d̂ stays at its initial value).
#[inline]
pub fn regressor(nu: &Vec3, zdot: &Vec3, psi: f64, with_damping: bool) -> Regressor {
    let (u, v, r) = (nu.x, nu.y, nu.z);
    let mut y = Regressor::zeros();
    y[(0, 0)] = zdot.x;
    y[(0, 1)] = -v * r;
    y[(0, 2)] = -r * r;
    y[(1, 0)] = u * r;
    y[(1, 1)] = zdot.y;
    y[(1, 2)] = zdot.z;
    y[(2, 0)] = -u * v;
    y[(2, 1)] = u * v;
    y[(2, 2)] = zdot.y + u * r;
    y[(2, 3)] = zdot.z;
    if with_damping {
        y[(0, 4)] = u;
        y[(1, 5)] = v;
        y[(2, 6)] = r;
    }
    let jt = rotation(psi).transpose();
    for i in 0..3 {
        for j in 0..3 {
            y[(i, BIAS + j)] = -jt[(i, j)];
        }
    }
    y
}

/// Adaptive DSC, eqs (21), (25).
#[derive(Clone, Debug)]
pub struct AdaptiveDsc {
    /// Shared by the clones of one law (a class's modules): read-only per step.
    gains: std::sync::Arc<DscGains>,
    adapt: AdaptationGains,
    with_damping: bool,
    /// The controller's model D (for the reference damping feed-forward D(ν_r)ν_r).
    /// The believed model, shared by every module of a class (read-only per step).
    model: std::sync::Arc<ControllerModel>,
    filter: FilterBank,
    a_hat: Params,
    gamma: Params,
    lo: Params,
    hi: Params,
    surfaces: Surfaces,
    coupling_lp: super::CouplingFilter,
    saturated: bool,
}

impl AdaptiveDsc {
    /// Low-pass the coupling sum before L_r (see [`super::CouplingFilter`]); default off.
    pub fn set_coupling_filter(&mut self, f: super::CouplingFilter) {
        self.coupling_lp = f;
    }

    /// The coupling filter and weighting (see [`super::CouplingFilter`]).
    pub fn coupling_filter_mut(&mut self) -> &mut super::CouplingFilter {
        &mut self.coupling_lp
    }

    /// An adaptive DSC starting from the controller's model as â(0) and b̂(0) = 0.
    pub fn new(
        gains: DscGains,
        adapt: AdaptationGains,
        model: impl Into<std::sync::Arc<ControllerModel>>,
        damping_ff: bool,
    ) -> Result<Self, ControlError> {
        let model = model.into();
        let gains = std::sync::Arc::new(gains);
        gains.validate()?;
        for (name, v) in [
            ("gamma_mass", adapt.gamma_mass),
            ("gamma_damping", adapt.gamma_damping),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ControlError::BadGain {
                    name,
                    value: v,
                    why: "must be finite and ≥ 0",
                });
            }
        }
        check_positive("bias_limit", &adapt.bias_limit)?;
        for &v in &adapt.gamma_bias {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ControlError::BadGain {
                    name: "gamma_bias",
                    value: v,
                    why: "must be finite and ≥ 0",
                });
            }
        }
        let m = &model.m;
        let d = &model.damping;
        let a0 = Params::from_column_slice(&[
            m[(0, 0)],
            m[(1, 1)],
            m[(1, 2)],
            m[(2, 2)],
            -d.x_u,
            -d.y_v,
            -d.n_r,
            0.0,
            0.0,
            0.0,
        ]);
        let m23_span = 5.0 * m[(1, 2)].abs().max(0.01 * m[(1, 1)]);
        let lo = Params::from_column_slice(&[
            0.1 * m[(0, 0)],
            0.1 * m[(1, 1)],
            m[(1, 2)] - m23_span,
            0.1 * m[(2, 2)],
            0.0,
            0.0,
            0.0,
            -adapt.bias_limit[0],
            -adapt.bias_limit[1],
            -adapt.bias_limit[2],
        ]);
        let hi = Params::from_column_slice(&[
            10.0 * m[(0, 0)],
            10.0 * m[(1, 1)],
            m[(1, 2)] + m23_span,
            10.0 * m[(2, 2)],
            10.0 * a0[4].max(1.0),
            10.0 * a0[5].max(1.0),
            10.0 * a0[6].max(1.0),
            adapt.bias_limit[0],
            adapt.bias_limit[1],
            adapt.bias_limit[2],
        ]);
        let gd = if damping_ff { adapt.gamma_damping } else { 0.0 };
        let gamma = Params::from_column_slice(&[
            adapt.gamma_mass,
            adapt.gamma_mass,
            adapt.gamma_mass,
            adapt.gamma_mass,
            gd,
            gd,
            gd,
            adapt.gamma_bias[0],
            adapt.gamma_bias[1],
            adapt.gamma_bias[2],
        ]);
        Ok(Self {
            filter: FilterBank::new(gains.t_filter_s),
            gains,
            adapt,
            with_damping: damping_ff,
            model,
            a_hat: a0,
            gamma,
            lo,
            hi,
            surfaces: Surfaces::default(),
            coupling_lp: super::CouplingFilter::default(),
            saturated: false,
        })
    }

    /// The current estimate â.
    pub fn estimate(&self) -> &Params {
        &self.a_hat
    }

    /// The estimated Earth-fixed bias b̂ [N, N, N·m].
    pub fn bias_estimate(&self) -> Vec3 {
        Vec3::new(self.a_hat[BIAS], self.a_hat[BIAS + 1], self.a_hat[BIAS + 2])
    }

    /// The gains.
    pub fn gains(&self) -> &DscGains {
        &self.gains
    }

    /// The adaptation gains.
    pub fn adaptation(&self) -> &AdaptationGains {
        &self.adapt
    }
}

impl Controller for AdaptiveDsc {
    fn compute(&mut self, input: &ControlInput, dt: TimeStep) -> Result<Vec3, ControlError> {
        check_input(input)?;
        let dt = dt.get();
        let filtered = ControlInput {
            coupling: self.coupling_lp.shape(input, &self.gains.l_r, dt),
            ..*input
        };
        let input = &filtered;
        let g = &self.gains;
        let (s1, zdot, s2, nu_r) = dsc_surfaces(input, g, &mut self.filter, dt);
        let y = regressor(&input.nu, &zdot, input.eta.z, self.with_damping);
        // eq (21)
        let mut tau = y * self.a_hat - Vec3::from(g.kd).component_mul(&s2) + input.feedforward;
        if g.reference_feedforward && !self.with_damping {
            // the model's D(ν_r)ν_r (reference feed-forward, see `robust::dsc_surfaces`)
            tau += self.model.damping_force(&nu_r);
        }
        // eq (25), explicit Euler, then projection onto the box; frozen while the actuators
        // saturate (conditional integration: the error then is not the model's fault).
        if !self.saturated {
            let da = (y.transpose() * s2).component_mul(&self.gamma);
            self.a_hat -= da * dt;
            for i in 0..P {
                self.a_hat[i] = self.a_hat[i].clamp(self.lo[i], self.hi[i]);
            }
        }
        self.surfaces = Surfaces { s1, s2 };
        Ok(tau)
    }

    fn surfaces(&self) -> Surfaces {
        self.surfaces
    }

    fn name(&self) -> &'static str {
        "adaptive"
    }

    fn actuator_saturated(&mut self, saturated: bool) {
        self.saturated = saturated;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::vessel::{VesselParams, coriolis};

    #[test]
    fn regressor_reproduces_the_model_linearly() {
        // eq (22): Y(ν, ż) a = C(ν)ν + M ż (+ diag(d)ν − Jᵀ b)
        let p = VesselParams::module_6ft();
        let m = p.mass_matrix();
        let nu = Vec3::new(0.21, -0.13, 0.07);
        let zdot = Vec3::new(0.02, -0.05, 0.01);
        let psi = 0.4;
        let b = Vec3::new(0.3, -0.2, 0.05);
        let d = Vec3::new(1.5, 2.5, 0.8);
        let a = Params::from_column_slice(&[
            m[(0, 0)],
            m[(1, 1)],
            m[(1, 2)],
            m[(2, 2)],
            d.x,
            d.y,
            d.z,
            b.x,
            b.y,
            b.z,
        ]);
        let lhs = regressor(&nu, &zdot, psi, true) * a;
        let rhs = coriolis(&m, &nu) * nu + m * zdot + d.component_mul(&nu)
            - rotation(psi).transpose() * b;
        assert!((lhs - rhs).norm() < 1e-12, "{lhs:?} vs {rhs:?}");
    }
}
