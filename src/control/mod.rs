//! Dynamic surface control (DSC) of one module, in the three forms of the paper:
//!
//! | law | equations | type |
//! |---|---|---|
//! | robust | (5), (7), (9), (11), (16) | [`robust::RobustDsc`] |
//! | adaptive | (5), (10), (11), (14), (21), (25) | [`adaptive::AdaptiveDsc`] |
//! | nonlinear damping | (33)–(41) | [`nonlinear_damping::NonlinearDampingDsc`] |
//! | baseline: nonlinear PID (Fossen 2021, ch. 15) | — | [`pid::PidDp`] |
//!
//! and the coordinated first surface of eqs (17)–(19) ([`coordinated`]), which every law accepts
//! through [`ControlInput::coupling`]. All laws share one trait, [`Controller`]: measurement and
//! reference in, body force/moment τ out; internal state (the filter z, the estimates â) inside.

pub mod adaptive;
pub mod coordinated;
pub mod filter;
pub mod nonlinear_damping;
pub mod pid;
pub mod robust;

use crate::math::{Mat3, Vec3, all_finite};
use crate::plant::vessel::{Damping, VesselParams, damping_matrix};
use crate::types::Reference;
use crate::units::TimeStep;
use serde::{Deserialize, Serialize};

/// What a controller sees each control step.
#[derive(Clone, Copy, Debug)]
pub struct ControlInput<'a> {
    /// Estimated or measured pose η (m, m, rad).
    pub eta: Vec3,
    /// Estimated or measured body velocity ν (m/s, m/s, rad/s).
    pub nu: Vec3,
    /// Set point η_d, η̇_d, η̈_d from the manoeuvre layer.
    pub reference: &'a Reference,
    /// Σ_{j∈N(i)} (η_i − η_j − δ_ij), heading wrapped (eqs 17–19); zero when uncoupled.
    pub coupling: Vec3,
    /// Extra body-frame force added to τ (e.g. observer bias feed-forward) [N, N, N·m].
    pub feedforward: Vec3,
}

/// The sliding surfaces of the last step, for logging and Lyapunov checks.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Surfaces {
    /// First surface s1 (eq 5 or 17–19; eq 36 for the nonlinear-damping law).
    pub s1: Vec3,
    /// Second surface s2 (eq 11; eq 39).
    pub s2: Vec3,
}

/// A controller failure: bad input or a non-finite result.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    /// An input is NaN or infinite.
    #[error("controller input {what} is not finite: [{}, {}, {}]", value[0], value[1], value[2])]
    NonFiniteInput {
        /// Which input.
        what: &'static str,
        /// The offending value.
        value: [f64; 3],
    },
    /// A gain is invalid.
    #[error("controller gain {name} = {value} is invalid: {why}")]
    BadGain {
        /// Gain name.
        name: &'static str,
        /// Offending value.
        value: f64,
        /// Why.
        why: &'static str,
    },
}

/// One DSC law: measurement + reference in, body force/moment out.
pub trait Controller {
    /// Compute τ for this step and advance internal state (filters, estimates) by `dt` (the
    /// step was checked when it was built: finite and > 0).
    fn compute(&mut self, input: &ControlInput, dt: TimeStep) -> Result<Vec3, ControlError>;
    /// Surfaces of the last step.
    fn surfaces(&self) -> Surfaces;
    /// Short law name (`"robust"`, `"adaptive"`, `"nonlinear_damping"`).
    fn name(&self) -> &'static str;
    /// Tell the law whether the last τ it computed was clipped by the actuators (anti-windup:
    /// the adaptive law freezes its update while saturated). Default: ignored.
    fn actuator_saturated(&mut self, _saturated: bool) {}
}

/// Gains shared by the robust and adaptive laws.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DscGains {
    /// L1 = diag(l1) of eq (7) (1/s).
    pub l1: [f64; 3],
    /// K_D = diag(kd) of eq (14)/(16) (N·s/m, N·s/m, N·m·s/rad).
    pub kd: [f64; 3],
    /// Filter time constants T_ii of eq (9) (s).
    pub t_filter_s: [f64; 3],
    /// Relative-pose gain L_r of eqs (17)–(19) (–); the paper uses L_r = L1 (Fig. 5).
    #[serde(default)]
    pub l_r: [f64; 3],
    /// Reference feed-forward (default on): the known part ν_r = Jᵀ(ψ)η̇_d of the synthetic
    /// input (7) bypasses the filter (9) with its exact derivative ν̇_r = Jᵀη̈_d − S(r)Jᵀη̇_d
    /// from the reference generator, and the model's D(ν_r)ν_r is added to τ (the same
    /// information the PID baseline's feed-forward uses). Only the feedback part −JᵀL1 s1 is
    /// filtered, so the filter no longer lags a moving reference. Bit-identical to the paper's
    /// eqs (7), (9), (16) when η̇_d = η̈_d = 0 (station keeping); `false` is the paper's law.
    #[serde(default = "yes")]
    pub reference_feedforward: bool,
}

fn yes() -> bool {
    true
}

impl DscGains {
    /// Gains for the 6 ft module: L1 = 0.3 I, K_D = diag(60, 120, 20), T = 0.2 s, L_r = L1.
    pub fn module_default() -> Self {
        Self {
            l1: [0.3; 3],
            kd: [60.0, 120.0, 20.0],
            t_filter_s: [0.2; 3],
            l_r: [0.3; 3],
            reference_feedforward: true,
        }
    }

    /// The DSC tuning rule (docs/control-comparison.md): per axis, outer pole λ = ω_n, inner
    /// pole ρ ω_n through K_D = ρ m_ii ω_n, filter T = τ_ω / ω_n. Linearised about a set point
    /// (T → 0, C(ν)ν ≈ 0), eqs (7), (11), (16) give τ = −K_D λ η̃ − (K_D + mλ) ν, so the closed
    /// loop is m s² + (d + K_D + mλ) s + K_D λ = 0, with roots ≈ λ and K_D/m + d/m: ρ = 1 is
    /// the critically damped double pole at ω_n, the same linear closed loop as the PID rule
    /// with ζ = 1 (`pid::PidTuning`). `m` is the controller model's mass matrix (diagonal used).
    pub fn pole_placement(
        m: &Mat3,
        omega_n: [f64; 3],
        inner_ratio: [f64; 3],
        t_omega: [f64; 3],
        l_r: [f64; 3],
    ) -> Result<Self, ControlError> {
        check_positive("omega_n", &omega_n)?;
        check_positive("inner_ratio", &inner_ratio)?;
        check_positive("t_omega", &t_omega)?;
        let mut g = Self {
            l1: omega_n,
            kd: [0.0; 3],
            t_filter_s: [0.0; 3],
            l_r,
            reference_feedforward: true,
        };
        for i in 0..3 {
            g.kd[i] = inner_ratio[i] * m[(i, i)] * omega_n[i];
            g.t_filter_s[i] = t_omega[i] / omega_n[i];
        }
        g.validate()?;
        Ok(g)
    }

    /// Check every gain is finite and positive (L_r may be zero).
    pub fn validate(&self) -> Result<(), ControlError> {
        check_positive("l1", &self.l1)?;
        check_positive("kd", &self.kd)?;
        check_positive("t_filter_s", &self.t_filter_s)?;
        for &v in &self.l_r {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ControlError::BadGain {
                    name: "l_r",
                    value: v,
                    why: "must be finite and ≥ 0",
                });
            }
        }
        Ok(())
    }
}

pub(crate) fn check_positive(name: &'static str, v: &[f64]) -> Result<(), ControlError> {
    for &x in v {
        if !(x.is_finite() && x > 0.0) {
            return Err(ControlError::BadGain {
                name,
                value: x,
                why: "must be finite and > 0",
            });
        }
    }
    Ok(())
}

/// How far the controller's model is from the plant (for robustness studies): M and D of the
/// controller's model are the plant's times these factors.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelError {
    /// Factor on M (–), e.g. 1.3 for +30 %.
    pub mass_scale: f64,
    /// Factor on every damping derivative (–).
    pub damping_scale: f64,
}

impl Default for ModelError {
    fn default() -> Self {
        Self {
            mass_scale: 1.0,
            damping_scale: 1.0,
        }
    }
}

/// What a controller believes about its vessel.
#[derive(Clone, Debug, PartialEq)]
pub struct ControllerModel {
    /// M (possibly wrong).
    pub m: Mat3,
    /// Damping derivatives (possibly wrong), used only by the damping feed-forward.
    pub damping: Damping,
}

impl ControllerModel {
    /// The model of `p` distorted by `err`.
    pub fn from_params(p: &VesselParams, err: &ModelError) -> Result<Self, ControlError> {
        check_positive("model_error.mass_scale", &[err.mass_scale])?;
        if !(err.damping_scale.is_finite() && err.damping_scale >= 0.0) {
            return Err(ControlError::BadGain {
                name: "model_error.damping_scale",
                value: err.damping_scale,
                why: "must be finite and ≥ 0",
            });
        }
        let d = p.damping;
        let k = err.damping_scale;
        let damping = Damping {
            x_u: d.x_u * k,
            x_uu: d.x_uu * k,
            x_uuu: d.x_uuu * k,
            y_v: d.y_v * k,
            y_vv: d.y_vv * k,
            y_rv: d.y_rv * k,
            y_r: d.y_r * k,
            y_vr: d.y_vr * k,
            y_rr: d.y_rr * k,
            n_v: d.n_v * k,
            n_vv: d.n_vv * k,
            n_rv: d.n_rv * k,
            n_r: d.n_r * k,
            n_vr: d.n_vr * k,
            n_rr: d.n_rr * k,
        };
        Ok(Self {
            m: p.mass_matrix() * err.mass_scale,
            damping,
        })
    }

    /// The linear damping matrix of the model: [[−X_u, 0, 0], [0, −Y_v, −Y_r], [0, −N_v, −N_r]].
    pub fn linear_damping(&self) -> Mat3 {
        let d = &self.damping;
        Mat3::new(-d.x_u, 0.0, 0.0, 0.0, -d.y_v, -d.y_r, 0.0, -d.n_v, -d.n_r)
    }

    /// D(ν) ν of the model.
    #[inline]
    pub fn damping_force(&self, nu: &Vec3) -> Vec3 {
        damping_matrix(&self.damping, nu) * nu
    }
}

/// Gains of the adaptation law (25): Γ = diag per parameter group, with projection bounds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptationGains {
    /// Γ for the inertia parameters [m11, m22, m23, m33] (kg²/(N·s) units, see docs).
    pub gamma_mass: f64,
    /// Γ for the linear damping parameters [d11, d22, d33] (used only with damping
    /// feed-forward on).
    pub gamma_damping: f64,
    /// Γ for the Earth-fixed bias b = [b_N (N), b_E (N), b_ψ (N·m)].
    pub gamma_bias: [f64; 3],
    /// Projection bound on |b̂| per axis [N, N, N·m].
    pub bias_limit: [f64; 3],
}

impl Default for AdaptationGains {
    fn default() -> Self {
        Self {
            gamma_mass: 50.0,
            gamma_damping: 10.0,
            gamma_bias: [20.0, 20.0, 2.0],
            bias_limit: [5.0, 5.0, 1.0],
        }
    }
}

/// Gains of the nonlinear-damping DSC, eqs (38)–(41).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NonlinearDampingGains {
    /// K1 of eq (38) (1/s).
    pub k1: [f64; 3],
    /// K2 of eq (41) (1/s).
    pub k2: [f64; 3],
    /// Filter constant τ2 of eq (40) (s).
    pub tau2_s: [f64; 3],
    /// Bound ρ1 on the kinematic uncertainty |Δf1| (m/s, m/s, rad/s).
    pub rho1: [f64; 3],
    /// Bound ρ2 on the acceleration uncertainty |Δf2| (m/s², m/s², rad/s²).
    pub rho2: [f64; 3],
    /// Nonlinear-damping tuning parameter ε of eqs (38), (41) (same units as ρ², as the paper).
    pub epsilon: f64,
    /// Relative-pose gain L_r of eqs (17)–(19) applied to S1 (–).
    #[serde(default)]
    pub l_r: [f64; 3],
}

impl NonlinearDampingGains {
    /// Check gains.
    pub fn validate(&self) -> Result<(), ControlError> {
        check_positive("k1", &self.k1)?;
        check_positive("k2", &self.k2)?;
        check_positive("tau2_s", &self.tau2_s)?;
        check_positive("epsilon", &[self.epsilon])?;
        for (name, v) in [
            ("rho1", &self.rho1),
            ("rho2", &self.rho2),
            ("l_r", &self.l_r),
        ] {
            for &x in v {
                if !(x.is_finite() && x >= 0.0) {
                    return Err(ControlError::BadGain {
                        name,
                        value: x,
                        why: "must be finite and ≥ 0",
                    });
                }
            }
        }
        Ok(())
    }
}

/// The law and its gains, as written in a scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum DscLaw {
    /// Robust DSC, eq (16).
    Robust(DscGains),
    /// Adaptive DSC, eqs (21), (25).
    Adaptive(DscGains, AdaptationGains),
    /// Nonlinear-damping DSC, eqs (36)–(41).
    NonlinearDamping(NonlinearDampingGains),
    /// The industry baseline: nonlinear PID DP with reference feed-forward and anti-windup
    /// (Fossen 2021, ch. 15; [`pid`]). In a scenario: `Pid(PolePlacement((omega_n: (..),
    /// zeta: (..))))` or `Pid(Gains((kp: (..), kd: (..), ki: (..))))`.
    Pid(pid::PidSpec),
}

impl DscLaw {
    /// L_r of the law's coordinated surface (eqs 17–19).
    pub fn l_r(&self) -> [f64; 3] {
        match self {
            DscLaw::Robust(g) | DscLaw::Adaptive(g, _) => g.l_r,
            DscLaw::NonlinearDamping(g) => g.l_r,
            DscLaw::Pid(p) => p.l_r(),
        }
    }

    /// Mutable L_r (for ablations such as L_r = 0).
    pub fn l_r_mut(&mut self) -> &mut [f64; 3] {
        match self {
            DscLaw::Robust(g) | DscLaw::Adaptive(g, _) => &mut g.l_r,
            DscLaw::NonlinearDamping(g) => &mut g.l_r,
            DscLaw::Pid(p) => p.l_r_mut(),
        }
    }
}

/// A controller as configured in a scenario file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSpec {
    /// The law.
    pub law: DscLaw,
    /// Add the model's D(ν)ν to τ (off in the paper).
    #[serde(default)]
    pub damping_feedforward: bool,
    /// Per-axis saturation of τ [N, N, N·m], applied when no thrust allocation is configured.
    pub force_limit: [f64; 3],
    /// Deliberate error of the controller's model (robustness studies).
    #[serde(default)]
    pub model_error: ModelError,
    /// Time constant of a first-order low-pass on the coupling sum Σ(η_i − η_j − δ_ij) of eqs
    /// (17)–(19) before L_r is applied (s); 0 (default) = the paper's law, unfiltered. An
    /// extension, not in the paper: the neighbours' estimates arrive over the network at the
    /// state period with latency and their noise adds to the module's own (see
    /// docs/control-comparison.md, Fig. 9).
    #[serde(default)]
    pub coupling_filter_s: f64,
    /// How the coupling sum enters the first surface (default: the paper's eqs 17–19,
    /// [`coordinated::CouplingWeighting`]).
    #[serde(default)]
    pub coupling_weighting: coordinated::CouplingWeighting,
}

impl Default for ControllerSpec {
    fn default() -> Self {
        Self {
            law: DscLaw::Robust(DscGains::module_default()),
            damping_feedforward: false,
            force_limit: [8.0, 8.0, 3.0],
            model_error: ModelError::default(),
            coupling_filter_s: 0.0,
            coupling_weighting: coordinated::CouplingWeighting::Paper,
        }
    }
}

/// Any of the laws (enum dispatch: no boxing in the loop). The name is historical: the PID
/// baseline is one of its variants too ([`FeedbackLaw`] is an alias).
// one law per module, held inline by its stack: the size difference (the adaptive law's
// estimates, ~0.9 kB) costs nothing per step, a box would cost an indirection per step
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
pub enum Dsc {
    /// Robust.
    Robust(robust::RobustDsc),
    /// Adaptive.
    Adaptive(adaptive::AdaptiveDsc),
    /// Nonlinear damping.
    NonlinearDamping(nonlinear_damping::NonlinearDampingDsc),
    /// The nonlinear PID baseline.
    Pid(pid::PidDp),
}

/// Any feedback law of [`DscLaw`] (the same type as [`Dsc`]).
pub type FeedbackLaw = Dsc;

impl Dsc {
    /// Build the controller of `spec` for vessel `p` (the believed model: `p` with
    /// `spec.model_error` applied, [`ControllerModel::from_params`]).
    pub fn from_spec(spec: &ControllerSpec, p: &VesselParams) -> Result<Self, ControlError> {
        Self::from_model(spec, ControllerModel::from_params(p, &spec.model_error)?)
    }

    /// Build the controller of `spec` over `model`, the believed model with the model error
    /// already applied (a host that builds it once for the fleet, and hands the same value to
    /// the observer, `sim::resolve`'s `VesselClass::believed`); `spec.model_error` is not
    /// applied again.
    pub fn from_model(
        spec: &ControllerSpec,
        model: impl Into<std::sync::Arc<ControllerModel>>,
    ) -> Result<Self, ControlError> {
        let model = model.into();
        let ff = spec.damping_feedforward;
        let mut lp = CouplingFilter::new(spec.coupling_filter_s)?;
        lp.weighting = coordinated::CouplingShaper::new(spec.coupling_weighting)?;
        let mut law = match &spec.law {
            DscLaw::Robust(g) => Dsc::Robust(robust::RobustDsc::new(*g, model, ff)?),
            DscLaw::Adaptive(g, a) => Dsc::Adaptive(adaptive::AdaptiveDsc::new(*g, *a, model, ff)?),
            DscLaw::NonlinearDamping(g) => {
                Dsc::NonlinearDamping(nonlinear_damping::NonlinearDampingDsc::new(*g, model, ff)?)
            }
            DscLaw::Pid(p) => {
                let g = p.resolve(&model)?;
                Dsc::Pid(pid::PidDp::new(g, model, ff)?)
            }
        };
        match &mut law {
            Dsc::Robust(c) => c.set_coupling_filter(lp),
            Dsc::Adaptive(c) => c.set_coupling_filter(lp),
            Dsc::NonlinearDamping(c) => c.set_coupling_filter(lp),
            Dsc::Pid(c) => c.set_coupling_filter(lp),
        }
        Ok(law)
    }

    /// Tell the law how many neighbours the coupling sum of this step covers (the onboard stack
    /// calls this before [`Controller::compute`]); used by
    /// [`coordinated::CouplingWeighting::Normalised`].
    #[inline]
    pub fn set_neighbour_count(&mut self, d: usize) {
        let f = match self {
            Dsc::Robust(c) => c.coupling_filter_mut(),
            Dsc::Adaptive(c) => c.coupling_filter_mut(),
            Dsc::NonlinearDamping(c) => c.coupling_filter_mut(),
            Dsc::Pid(c) => c.coupling_filter_mut(),
        };
        f.weighting.set_neighbour_count(d);
    }

    /// The adaptive law's parameter estimate â, if any.
    pub fn parameter_estimate(&self) -> Option<&adaptive::Params> {
        match self {
            Dsc::Adaptive(a) => Some(a.estimate()),
            _ => None,
        }
    }

    /// L_r of this controller's coordinated surface.
    pub fn l_r(&self) -> Vec3 {
        match self {
            Dsc::Robust(c) => Vec3::from(c.gains().l_r),
            Dsc::Adaptive(c) => Vec3::from(c.gains().l_r),
            Dsc::NonlinearDamping(c) => Vec3::from(c.gains().l_r),
            Dsc::Pid(c) => Vec3::from(c.gains().l_r),
        }
    }
}

impl Controller for Dsc {
    fn compute(&mut self, input: &ControlInput, dt: TimeStep) -> Result<Vec3, ControlError> {
        match self {
            Dsc::Robust(c) => c.compute(input, dt),
            Dsc::Adaptive(c) => c.compute(input, dt),
            Dsc::NonlinearDamping(c) => c.compute(input, dt),
            Dsc::Pid(c) => c.compute(input, dt),
        }
    }
    fn surfaces(&self) -> Surfaces {
        match self {
            Dsc::Robust(c) => c.surfaces(),
            Dsc::Adaptive(c) => c.surfaces(),
            Dsc::NonlinearDamping(c) => c.surfaces(),
            Dsc::Pid(c) => c.surfaces(),
        }
    }
    fn name(&self) -> &'static str {
        match self {
            Dsc::Robust(c) => c.name(),
            Dsc::Adaptive(c) => c.name(),
            Dsc::NonlinearDamping(c) => c.name(),
            Dsc::Pid(c) => c.name(),
        }
    }
    fn actuator_saturated(&mut self, saturated: bool) {
        match self {
            Dsc::Adaptive(c) => c.actuator_saturated(saturated),
            Dsc::Pid(c) => c.actuator_saturated(saturated),
            _ => {}
        }
    }
}

/// Reject NaN/∞ inputs (shared by every law; the time step is a checked [`TimeStep`]).
pub(crate) fn check_input(input: &ControlInput) -> Result<(), ControlError> {
    let r = input.reference;
    // fast path (every step): all 21 numbers finite, without a branch per value (and
    // without copying them into one slice first)
    let probe = [
        &input.eta,
        &input.nu,
        &r.eta,
        &r.eta_dot,
        &r.eta_ddot,
        &input.coupling,
        &input.feedforward,
    ]
    .iter()
    .fold(0.0, |acc, v| acc + crate::math::non_finite_probe(v));
    if probe == 0.0 {
        return Ok(());
    }
    for (what, v) in [
        ("eta", &input.eta),
        ("nu", &input.nu),
        ("reference.eta", &r.eta),
        ("reference.eta_dot", &r.eta_dot),
        ("reference.eta_ddot", &r.eta_ddot),
        ("coupling", &input.coupling),
        ("feedforward", &input.feedforward),
    ] {
        if !all_finite(v) {
            return Err(ControlError::NonFiniteInput {
                what,
                value: [v.x, v.y, v.z],
            });
        }
    }
    Ok(())
}

/// First surface s1 = η − η_d + L_r · coupling (eq 5; eqs 17–19 when coupled), heading wrapped.
/// With L_r = 0 the coupling is skipped entirely, so the decoupled law is reproduced bit for bit.
#[inline]
pub fn first_surface(eta: &Vec3, eta_d: &Vec3, l_r: &[f64; 3], coupling: &Vec3) -> Vec3 {
    let mut s1 = crate::math::pose_error(eta, eta_d);
    for i in 0..3 {
        if l_r[i] != 0.0 {
            s1[i] += l_r[i] * coupling[i];
        }
    }
    s1
}

/// Optional first-order low-pass T ċ_f + c_f = c on the coupling sum of eqs (17)–(19)
/// ([`ControllerSpec::coupling_filter_s`]); with T = 0 the input passes through unchanged (bit for
/// bit). Discretised exactly for an input held over the step; the state starts at zero, so the
/// coupling also engages smoothly when coordinated DP starts.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CouplingFilter {
    t_s: f64,
    state: Vec3,
    dt: f64,
    alpha: f64,
    /// The weighting applied after the low-pass ([`coordinated::CouplingWeighting`]).
    pub weighting: coordinated::CouplingShaper,
}

impl CouplingFilter {
    /// A filter with time constant `t_s` (s, finite and ≥ 0; 0 = pass-through).
    pub fn new(t_s: f64) -> Result<Self, ControlError> {
        if !(t_s.is_finite() && t_s >= 0.0) {
            return Err(ControlError::BadGain {
                name: "coupling_filter_s",
                value: t_s,
                why: "must be finite and ≥ 0",
            });
        }
        Ok(Self {
            t_s,
            ..Self::default()
        })
    }

    /// Filter one sample of the coupling sum over a step `dt` (s).
    #[inline]
    pub fn step(&mut self, c: &Vec3, dt: f64) -> Vec3 {
        if self.t_s == 0.0 {
            return *c;
        }
        if dt != self.dt {
            self.dt = dt;
            self.alpha = 1.0 - (-dt / self.t_s).exp();
        }
        self.state += self.alpha * (c - self.state);
        self.state
    }

    /// The coupling term as the law's first surface uses it: the low-pass above, then the
    /// weighting ([`coordinated::CouplingShaper::shape`]) with the law's L_r.
    #[inline]
    pub fn shape(&mut self, input: &ControlInput, l_r: &[f64; 3], dt: f64) -> Vec3 {
        let c = self.step(&input.coupling, dt);
        self.weighting
            .shape(&c, &input.eta, &input.reference.eta, l_r, dt)
    }
}

/// Per-axis saturation of τ.
#[inline]
pub fn saturate(tau: &Vec3, limit: &[f64; 3]) -> Vec3 {
    Vec3::new(
        tau.x.clamp(-limit[0], limit[0]),
        tau.y.clamp(-limit[1], limit[1]),
        tau.z.clamp(-limit[2], limit[2]),
    )
}
