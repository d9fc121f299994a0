//! The industry baseline: a MIMO nonlinear PID dynamic-positioning law with reference
//! feed-forward and integrator anti-windup (Fossen, *Handbook of Marine Craft Hydrodynamics and
//! Motion Control*, 2nd ed., Wiley 2021, ch. 15: PID pole placement and the nonlinear MIMO PID
//! for DP). It sits behind the same [`Controller`] seam as the DSC family, so every scenario
//! (single-module DP, manoeuvres, coordinated DP, docking) can run with either law.
//!
//! With η̃ = η − η_d (+ L_r Σ(η_i − η_j − δ_ij) when coordinated, exactly the first surface of
//! eqs (5), (17)–(19)), ν_d = Rᵀ(ψ) η̇_d and ν̇_d = Rᵀ(ψ) η̈_d − S(r) Rᵀ(ψ) η̇_d:
//!
//! ```text
//! τ = −Rᵀ(ψ) (K_p η̃ + K_i q) − K_d (ν − ν_d)                 (nonlinear PID)
//!     + M ν̇_d + C(ν_d) ν_d + D(ν_d) ν_d                     (reference feed-forward, optional)
//!     + τ_ff                                                 (e.g. observer bias feed-forward)
//! q̇ = η̃  unless the actuators saturated on the last step;  |K_i q| ≤ integral_limit
//! ```
//!
//! K_p and K_i are diagonal in the Earth-fixed (NED) frame, K_d in the body frame. With
//! V = ½ νᵀMν + ½ η̃ᵀK_p η̃ the PD part gives V̇ = −νᵀ(D + K_d)ν ≤ 0 for set-point regulation
//! (Fossen 2021, ch. 15), which is why K_p is rotated by Rᵀ(ψ) rather than applied to a body-frame
//! error. The integrator uses conditional integration (frozen while the allocator or the per-axis
//! saturation clipped τ, and while thrust is disabled) and a clamp on its force.
//!
//! **Tuning rule** ([`PidTuning`], Fossen 2021, ch. 15 pole placement): per axis i, with the
//! controller model's m_ii (rigid body + added mass) and linear damping d_ii, for a natural
//! frequency ω_n,i and relative damping ζ_i of the closed loop m ẍ + (d + k_d) ẋ + k_p x = 0,
//!
//! ```text
//! k_p = m ω_n²,   k_d = max(2 ζ ω_n m − d, 0),   k_i = κ ω_n k_p   (κ = 1/10 in Fossen)
//! ```
//!
//! and the −3 dB bandwidth ω_b = ω_n √(1 − 2ζ² + √(4ζ⁴ − 4ζ² + 2)). The axes decouple at ψ ≈ 0
//! (surge ≈ north); for a vessel that turns far from its design heading use equal surge and sway
//! ω_n. Units of the gains: k_p N/m (N·m/rad in yaw), k_d N·s/m (N·m·s/rad), k_i N/(m·s)
//! (N·m/(rad·s)). Typical ranges for the 6 ft module (m ≈ 80–105 kg, I_z ≈ 18 kg·m²): ω_n 0.2–1
//! rad/s (closed-loop periods 6–30 s, at least 5× below the 2π rad/s basin wave frequency), ζ
//! 0.7–1.2, i.e. k_p ≈ 3–100 N/m, k_d ≈ 20–250 N·s/m in surge and sway.

use super::{
    ControlError, ControlInput, Controller, ControllerModel, Surfaces, check_input, first_surface,
};
use crate::math::{Mat3, Vec3, rotation};
use crate::plant::vessel::coriolis;
use crate::units::TimeStep;
use serde::{Deserialize, Serialize};

fn yes() -> bool {
    true
}

fn no_limit() -> [f64; 3] {
    [f64::INFINITY; 3]
}

/// Explicit gains of the nonlinear PID.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidGains {
    /// K_p = diag(kp) on the Earth-fixed error η̃ (N/m, N/m, N·m/rad); each > 0.
    pub kp: [f64; 3],
    /// K_d = diag(kd) on the body velocity error ν − ν_d (N·s/m, N·s/m, N·m·s/rad); each ≥ 0.
    pub kd: [f64; 3],
    /// K_i = diag(ki) on ∫η̃ dt (N/(m·s), N/(m·s), N·m/(rad·s)); each ≥ 0 (0: PD).
    pub ki: [f64; 3],
    /// Anti-windup clamp on the integral force |K_i q| per axis (N, N, N·m); each > 0
    /// (default: unbounded, conditional integration only).
    #[serde(default = "no_limit")]
    pub integral_limit: [f64; 3],
    /// Relative-pose gain L_r of eqs (17)–(19) inside η̃ (–); each ≥ 0.
    #[serde(default)]
    pub l_r: [f64; 3],
    /// Add the reference feed-forward M ν̇_d + C(ν_d)ν_d + D(ν_d)ν_d (default on).
    #[serde(default = "yes")]
    pub reference_feedforward: bool,
}

/// The pole-placement tuning rule (see the module docs): gains from the vessel's M and D.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidTuning {
    /// Closed-loop natural frequency ω_n per axis (rad/s); each > 0.
    pub omega_n: [f64; 3],
    /// Relative damping ratio ζ per axis (–); each > 0.
    pub zeta: [f64; 3],
    /// κ in k_i = κ ω_n k_p (–), ≥ 0; Fossen's rule of thumb is 0.1.
    #[serde(default = "default_ki_ratio")]
    pub ki_ratio: f64,
    /// Anti-windup clamp on |K_i q| per axis (N, N, N·m) (default: unbounded).
    #[serde(default = "no_limit")]
    pub integral_limit: [f64; 3],
    /// Relative-pose gain L_r of eqs (17)–(19) (–).
    #[serde(default)]
    pub l_r: [f64; 3],
    /// Reference feed-forward on (default).
    #[serde(default = "yes")]
    pub reference_feedforward: bool,
}

fn default_ki_ratio() -> f64 {
    0.1
}

/// How a scenario gives the PID's gains: explicitly or by the tuning rule.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum PidSpec {
    /// Explicit K_p, K_d, K_i.
    Gains(PidGains),
    /// Pole placement from M and D (ω_n, ζ per axis).
    PolePlacement(PidTuning),
}

impl PidTuning {
    /// The gains this rule gives for mass matrix `m` and linear damping `d` (diagonals used).
    pub fn gains(&self, m: &Mat3, d: &Mat3) -> Result<PidGains, ControlError> {
        super::check_positive("omega_n", &self.omega_n)?;
        super::check_positive("zeta", &self.zeta)?;
        check_non_negative("ki_ratio", &[self.ki_ratio])?;
        let mut g = PidGains {
            kp: [0.0; 3],
            kd: [0.0; 3],
            ki: [0.0; 3],
            integral_limit: self.integral_limit,
            l_r: self.l_r,
            reference_feedforward: self.reference_feedforward,
        };
        for i in 0..3 {
            let (w, z, mi, di) = (self.omega_n[i], self.zeta[i], m[(i, i)], d[(i, i)]);
            g.kp[i] = mi * w * w;
            g.kd[i] = (2.0 * z * w * mi - di).max(0.0);
            g.ki[i] = self.ki_ratio * w * g.kp[i];
        }
        g.validate()?;
        Ok(g)
    }

    /// −3 dB bandwidth ω_b = ω_n √(1 − 2ζ² + √(4ζ⁴ − 4ζ² + 2)) per axis (rad/s).
    pub fn bandwidth(&self) -> [f64; 3] {
        let mut b = [0.0; 3];
        for (i, bi) in b.iter_mut().enumerate() {
            let z2 = self.zeta[i] * self.zeta[i];
            *bi =
                self.omega_n[i] * (1.0 - 2.0 * z2 + (4.0 * z2 * z2 - 4.0 * z2 + 2.0).sqrt()).sqrt();
        }
        b
    }
}

fn check_non_negative(name: &'static str, v: &[f64]) -> Result<(), ControlError> {
    for &x in v {
        if !(x.is_finite() && x >= 0.0) {
            return Err(ControlError::BadGain {
                name,
                value: x,
                why: "must be finite and ≥ 0",
            });
        }
    }
    Ok(())
}

impl PidGains {
    /// Check every gain (kp > 0; kd, ki, l_r ≥ 0; integral_limit > 0, may be +∞).
    pub fn validate(&self) -> Result<(), ControlError> {
        super::check_positive("kp", &self.kp)?;
        check_non_negative("kd", &self.kd)?;
        check_non_negative("ki", &self.ki)?;
        check_non_negative("l_r", &self.l_r)?;
        for &x in &self.integral_limit {
            if x.is_nan() || x <= 0.0 {
                return Err(ControlError::BadGain {
                    name: "integral_limit",
                    value: x,
                    why: "must be > 0 (may be +inf)",
                });
            }
        }
        Ok(())
    }
}

impl PidSpec {
    /// Resolve to explicit gains for the controller model's M and linear D.
    pub fn resolve(&self, model: &ControllerModel) -> Result<PidGains, ControlError> {
        match self {
            PidSpec::Gains(g) => {
                g.validate()?;
                Ok(*g)
            }
            PidSpec::PolePlacement(t) => t.gains(&model.m, &model.linear_damping()),
        }
    }

    /// L_r of the spec.
    pub fn l_r(&self) -> [f64; 3] {
        match self {
            PidSpec::Gains(g) => g.l_r,
            PidSpec::PolePlacement(t) => t.l_r,
        }
    }

    /// Mutable L_r of the spec (for ablations).
    pub fn l_r_mut(&mut self) -> &mut [f64; 3] {
        match self {
            PidSpec::Gains(g) => &mut g.l_r,
            PidSpec::PolePlacement(t) => &mut t.l_r,
        }
    }
}

/// The nonlinear PID DP law (see the module docs).
#[derive(Clone, Debug)]
pub struct PidDp {
    /// Shared by the clones of one law (a class's modules): read-only per step.
    gains: std::sync::Arc<PidGains>,
    /// The believed model, shared by every module of a class (read-only per step).
    model: std::sync::Arc<ControllerModel>,
    damping_ff: bool,
    /// ∫η̃ dt, Earth-fixed (m·s, m·s, rad·s).
    q: Vec3,
    /// |q_i| ≤ q_max_i (from integral_limit / ki).
    q_max: Vec3,
    saturated: bool,
    surfaces: Surfaces,
    coupling_lp: super::CouplingFilter,
}

impl PidDp {
    /// Low-pass the coupling sum before L_r (see [`super::CouplingFilter`]); default off.
    pub fn set_coupling_filter(&mut self, f: super::CouplingFilter) {
        self.coupling_lp = f;
    }

    /// The coupling filter and weighting (see [`super::CouplingFilter`]).
    pub fn coupling_filter_mut(&mut self) -> &mut super::CouplingFilter {
        &mut self.coupling_lp
    }

    /// A PID with `gains` and the controller's `model` (used by the feed-forward terms);
    /// `damping_ff` adds D(ν)ν of the model (as for the DSC laws).
    pub fn new(
        gains: PidGains,
        model: impl Into<std::sync::Arc<ControllerModel>>,
        damping_ff: bool,
    ) -> Result<Self, ControlError> {
        let model = model.into();
        let gains = std::sync::Arc::new(gains);
        gains.validate()?;
        let mut q_max = Vec3::repeat(f64::INFINITY);
        for i in 0..3 {
            if gains.ki[i] > 0.0 {
                q_max[i] = gains.integral_limit[i] / gains.ki[i];
            }
        }
        Ok(Self {
            gains,
            model,
            damping_ff,
            q: Vec3::zeros(),
            q_max,
            saturated: false,
            surfaces: Surfaces::default(),
            coupling_lp: super::CouplingFilter::default(),
        })
    }

    /// The resolved gains.
    pub fn gains(&self) -> &PidGains {
        &self.gains
    }

    /// The integrator state q = ∫η̃ dt (Earth-fixed).
    pub fn integral(&self) -> Vec3 {
        self.q
    }

    /// The integral force K_i q, Earth-fixed (N, N, N·m).
    pub fn integral_force(&self) -> Vec3 {
        Vec3::from(self.gains.ki).component_mul(&self.q)
    }
}

impl Controller for PidDp {
    fn compute(&mut self, input: &ControlInput, dt: TimeStep) -> Result<Vec3, ControlError> {
        check_input(input)?;
        let dt = dt.get();
        let filtered = ControlInput {
            coupling: self.coupling_lp.shape(input, &self.gains.l_r, dt),
            ..*input
        };
        let input = &filtered;
        let g = &self.gains;
        let r = input.reference;
        let e = first_surface(&input.eta, &r.eta, &g.l_r, &input.coupling);
        let rt = rotation(input.eta.z).transpose();
        let nu_d = rt * r.eta_dot;
        let nu_err = input.nu - nu_d;
        let kp = Vec3::from(g.kp);
        let ki = Vec3::from(g.ki);
        let kd = Vec3::from(g.kd);
        let mut tau = -(rt * (kp.component_mul(&e) + ki.component_mul(&self.q)))
            - kd.component_mul(&nu_err)
            + input.feedforward;
        if g.reference_feedforward {
            // ν̇_d = Rᵀη̈_d − S(r)Rᵀη̇_d, S(r) x = (−r x₂, r x₁, 0)
            let rr = input.nu.z;
            let nu_d_dot = rt * r.eta_ddot + Vec3::new(rr * nu_d.y, -rr * nu_d.x, 0.0);
            tau += self.model.m * nu_d_dot
                + coriolis(&self.model.m, &nu_d) * nu_d
                + self.model.damping_force(&nu_d);
        }
        if self.damping_ff {
            tau += self.model.damping_force(&input.nu);
        }
        // conditional integration (anti-windup), then the clamp
        if !self.saturated {
            for i in 0..3 {
                if g.ki[i] > 0.0 {
                    self.q[i] = (self.q[i] + e[i] * dt).clamp(-self.q_max[i], self.q_max[i]);
                }
            }
        }
        self.surfaces = Surfaces { s1: e, s2: nu_err };
        Ok(tau)
    }

    fn surfaces(&self) -> Surfaces {
        self.surfaces
    }

    fn name(&self) -> &'static str {
        "pid"
    }

    fn actuator_saturated(&mut self, saturated: bool) {
        self.saturated = saturated;
    }
}
