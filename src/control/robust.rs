//! The robust DSC law, eqs (5), (7), (9), (11), (16):
//!
//! s1 = η − η_d (5) [+ L_r Σ(η_i − η_j − δ_ij), eqs 17–19];
//! ν_d = Jᵀ(ψ)(η̇_d − L1 s1) (7); T ż + z = ν_d (9); s2 = ν − z (11);
//! τ = C(ν)ν + M T⁻¹(ν_d − z) − K_D s2 (16) [+ D(ν)ν if damping feed-forward].

use super::filter::FilterBank;
use super::{
    ControlError, ControlInput, Controller, ControllerModel, DscGains, Surfaces, check_input,
    first_surface,
};
use crate::math::{Vec3, rotation};
use crate::plant::vessel::coriolis;
use crate::units::TimeStep;

/// Robust DSC, eq (16).
#[derive(Clone, Debug)]
pub struct RobustDsc {
    /// Shared by the clones of one law (a class's modules): read-only per step.
    gains: std::sync::Arc<DscGains>,
    /// The believed model, shared by every module of a class (read-only per step).
    model: std::sync::Arc<ControllerModel>,
    damping_ff: bool,
    filter: FilterBank,
    surfaces: Surfaces,
    coupling_lp: super::CouplingFilter,
}

impl RobustDsc {
    /// Low-pass the coupling sum before L_r (see [`super::CouplingFilter`]); default off.
    pub fn set_coupling_filter(&mut self, f: super::CouplingFilter) {
        self.coupling_lp = f;
    }

    /// The coupling filter and weighting (see [`super::CouplingFilter`]).
    pub fn coupling_filter_mut(&mut self) -> &mut super::CouplingFilter {
        &mut self.coupling_lp
    }

    /// A robust DSC with `gains` and the controller's `model`.
    pub fn new(
        gains: DscGains,
        model: impl Into<std::sync::Arc<ControllerModel>>,
        damping_ff: bool,
    ) -> Result<Self, ControlError> {
        let model = model.into();
        let gains = std::sync::Arc::new(gains);
        gains.validate()?;
        Ok(Self {
            filter: FilterBank::new(gains.t_filter_s),
            gains,
            model,
            damping_ff,
            surfaces: Surfaces::default(),
            coupling_lp: super::CouplingFilter::default(),
        })
    }

    /// The gains.
    pub fn gains(&self) -> &DscGains {
        &self.gains
    }

    /// The filter state z.
    pub fn filter_state(&self) -> Vec3 {
        self.filter.z()
    }
}

/// Eq (7): ν_d = Jᵀ(ψ)(η̇_d − L1 s1).
#[inline]
pub fn synthetic_velocity(psi: f64, eta_d_dot: &Vec3, l1: &[f64; 3], s1: &Vec3) -> Vec3 {
    rotation(psi).transpose() * (eta_d_dot - Vec3::from(*l1).component_mul(s1))
}

/// The part of the law shared by the robust and adaptive forms: s1 (eq 5, or eqs 17–19 when
/// coupled), ν_d (eq 7), the filter step (eqs 9–10) and s2 = ν − z (eq 11). Returns (s1, ż, s2,
/// ν_r), ν_r the reference velocity that bypassed the filter (zero without feed-forward).
///
/// With [`DscGains::reference_feedforward`] the synthetic input (7) is split as ν_d = ν_r + ν_fb,
/// ν_r = Jᵀ(ψ)η̇_d (known, with the exact derivative ν̇_r = Jᵀη̈_d − S(r)Jᵀη̇_d from the
/// generator's η̈_d) and ν_fb = −Jᵀ(ψ)L1 s1; only ν_fb goes through the filter (9), so
/// z = ν_r + z_fb and ż = ν̇_r + T⁻¹(ν_fb − z_fb) (eq 10 on the feedback part only). Since
/// J(ψ)ν_r = η̇_d, eq (6) becomes ṡ1 = J(s2 + z_fb): the filter error of the DSC analysis is
/// driven only by the rate of the feedback part, not by the reference's acceleration.
#[inline]
pub(crate) fn dsc_surfaces(
    input: &ControlInput,
    g: &DscGains,
    filter: &mut FilterBank,
    dt: f64,
) -> (Vec3, Vec3, Vec3, Vec3) {
    let r = input.reference;
    let s1 = first_surface(&input.eta, &r.eta, &g.l_r, &input.coupling);
    if !g.reference_feedforward {
        let nu_d = synthetic_velocity(input.eta.z, &r.eta_dot, &g.l1, &s1);
        let (z, zdot) = filter.step(&nu_d, dt);
        return (s1, zdot, input.nu - z, Vec3::zeros());
    }
    let rt = rotation(input.eta.z).transpose();
    let nu_r = rt * r.eta_dot;
    let nu_fb = -(rt * Vec3::from(g.l1).component_mul(&s1));
    let (z_fb, zdot_fb) = filter.step(&nu_fb, dt);
    // ν̇_r = Rᵀη̈_d − S(r)Rᵀη̇_d, S(r) x = (−r x₂, r x₁, 0)
    let rr = input.nu.z;
    let nu_r_dot = rt * r.eta_ddot + Vec3::new(rr * nu_r.y, -rr * nu_r.x, 0.0);
    (s1, nu_r_dot + zdot_fb, input.nu - (nu_r + z_fb), nu_r)
}

/// Eq (16): τ = C(ν)ν + M ż − K_D s2, with ż = T⁻¹(ν_d − z).
#[inline]
pub fn robust_law(
    model: &ControllerModel,
    nu: &Vec3,
    zdot: &Vec3,
    kd: &[f64; 3],
    s2: &Vec3,
) -> Vec3 {
    coriolis(&model.m, nu) * nu + model.m * zdot - Vec3::from(*kd).component_mul(s2)
}

impl Controller for RobustDsc {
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
        let mut tau = robust_law(&self.model, &input.nu, &zdot, &g.kd, &s2) + input.feedforward;
        if g.reference_feedforward && !self.damping_ff {
            // the model's D(ν_r)ν_r; with damping feed-forward D(ν)ν below already covers it
            tau += self.model.damping_force(&nu_r);
        }
        if self.damping_ff {
            tau += self.model.damping_force(&input.nu);
        }
        self.surfaces = Surfaces { s1, s2 };
        Ok(tau)
    }

    fn surfaces(&self) -> Surfaces {
        self.surfaces
    }

    fn name(&self) -> &'static str {
        "robust"
    }
}
