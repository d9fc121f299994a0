//! DSC with nonlinear damping for the general class of eqs (27), (33)–(35), applied to the vessel
//! with x1 = η, x2 = η̇ (Earth-fixed), feedback-linearised by eq (28):
//!
//! S1 = x1 − x1d (36) [+ L_r Σ(η_i − η_j − δ_ij)];
//! τ2 x̄̇2d + x̄2d = −K1 S1 − S1 ρ1²/(2ε) + ẋ1d (38), (40);
//! S2 = x2 − x̄2d (39);
//! v_syn = x̄̇2d − K2 S2 − S2 ρ2²/(2ε) (41) (f2 = 0 after feedback linearisation);
//! τ = M Jᵀ(ψ)(v_syn − J̇ ν) + C(ν)ν [+ D(ν)ν] (28), since η̈ = J ν̇ + J̇ ν.
//!
//! Theorem 1: the ultimate tracking error shrinks with ε (tested).

use super::{
    ControlError, ControlInput, Controller, ControllerModel, NonlinearDampingGains, Surfaces,
    check_input, first_surface,
};
use crate::math::{Vec3, rotation, rotation_dot};
use crate::plant::vessel::coriolis;
use crate::units::TimeStep;

/// Nonlinear-damping DSC, eqs (36)–(41).
#[derive(Clone, Debug)]
pub struct NonlinearDampingDsc {
    /// Shared by the clones of one law (a class's modules): read-only per step.
    gains: std::sync::Arc<NonlinearDampingGains>,
    /// The believed model, shared by every module of a class (read-only per step).
    model: std::sync::Arc<ControllerModel>,
    damping_ff: bool,
    x2d_bar: Vec3,
    initialised: bool,
    surfaces: Surfaces,
    coupling_lp: super::CouplingFilter,
}

impl NonlinearDampingDsc {
    /// Low-pass the coupling sum before L_r (see [`super::CouplingFilter`]); default off.
    pub fn set_coupling_filter(&mut self, f: super::CouplingFilter) {
        self.coupling_lp = f;
    }

    /// The coupling filter and weighting (see [`super::CouplingFilter`]).
    pub fn coupling_filter_mut(&mut self) -> &mut super::CouplingFilter {
        &mut self.coupling_lp
    }

    /// A nonlinear-damping DSC.
    pub fn new(
        gains: NonlinearDampingGains,
        model: impl Into<std::sync::Arc<ControllerModel>>,
        damping_ff: bool,
    ) -> Result<Self, ControlError> {
        let model = model.into();
        let gains = std::sync::Arc::new(gains);
        gains.validate()?;
        Ok(Self {
            gains,
            model,
            damping_ff,
            x2d_bar: Vec3::zeros(),
            initialised: false,
            surfaces: Surfaces::default(),
            coupling_lp: super::CouplingFilter::default(),
        })
    }

    /// The gains.
    pub fn gains(&self) -> &NonlinearDampingGains {
        &self.gains
    }
}

impl Controller for NonlinearDampingDsc {
    fn compute(&mut self, input: &ControlInput, dt: TimeStep) -> Result<Vec3, ControlError> {
        check_input(input)?;
        let dt = dt.get();
        let filtered = ControlInput {
            coupling: self.coupling_lp.shape(input, &self.gains.l_r, dt),
            ..*input
        };
        let input = &filtered;
        let g = &self.gains;
        let two_eps = 2.0 * g.epsilon;
        let s1 = first_surface(&input.eta, &input.reference.eta, &g.l_r, &input.coupling);
        // eq (38): the desired x2 before filtering
        let mut x2d = Vec3::zeros();
        for i in 0..3 {
            x2d[i] = -g.k1[i] * s1[i] - s1[i] * g.rho1[i] * g.rho1[i] / two_eps
                + input.reference.eta_dot[i];
        }
        if !self.initialised {
            self.x2d_bar = x2d; // x̄2d(0) = x2d(0), eq (40)
            self.initialised = true;
        }
        // eq (40): x̄̇2d = (x2d − x̄2d)/τ2, exact discretisation for the state update
        let mut x2d_bar_dot = Vec3::zeros();
        for i in 0..3 {
            x2d_bar_dot[i] = (x2d[i] - self.x2d_bar[i]) / g.tau2_s[i];
        }
        let j = rotation(input.eta.z);
        let eta_dot = j * input.nu;
        let s2 = eta_dot - self.x2d_bar; // eq (39)
        let mut v_syn = Vec3::zeros();
        for i in 0..3 {
            v_syn[i] = x2d_bar_dot[i] - g.k2[i] * s2[i] - s2[i] * g.rho2[i] * g.rho2[i] / two_eps; // eq (41)
        }
        // eq (28): feedback linearisation in the body frame
        let jdot = rotation_dot(input.eta.z, input.nu.z);
        let nu_dot_des = j.transpose() * (v_syn - jdot * input.nu);
        let mut tau = self.model.m * nu_dot_des
            + coriolis(&self.model.m, &input.nu) * input.nu
            + input.feedforward;
        if self.damping_ff {
            tau += self.model.damping_force(&input.nu);
        }
        for i in 0..3 {
            let a = 1.0 - (-dt / g.tau2_s[i]).exp();
            self.x2d_bar[i] += a * (x2d[i] - self.x2d_bar[i]);
        }
        self.surfaces = Surfaces { s1, s2 };
        Ok(tau)
    }

    fn surfaces(&self) -> Surfaces {
        self.surfaces
    }

    fn name(&self) -> &'static str {
        "nonlinear_damping"
    }
}
