//! The passive nonlinear observer of Fossen & Strand (1999) (vessel-data.md F):
//!
//! ```text
//! ξ̂̇ = A_w ξ̂ + K1 ỹ
//! η̂̇ = R(ψ) ν̂ + K2 ỹ
//! b̂̇ = −T_b⁻¹ b̂ + K3 ỹ
//! M ν̂̇ = −D ν̂ + Rᵀ(ψ) b̂ + τ + Rᵀ(ψ) K4 ỹ
//! ŷ = η̂ + C_w ξ̂,   ỹ = y − ŷ (heading component wrapped to (−π, π])
//! A_w = [[0, I], [−ω0² I, −2λω0 I]],  C_w = [0, I]
//! K1 = [−2(ζn − λ)(ωc/ω0) I; 2ω0(ζn − λ) I],  K2 = ωc I,  K3 = k3_scale·K4
//! ```
//!
//! R(ψ) is evaluated at the **measured** heading y₃ (as in Fossen & Strand, which keeps the
//! error dynamics linear), held over the step. τ must be the force actually applied (the
//! thrusters' output, not the DSC's demand). Integration: classical RK4 with y, τ and R held
//! over the step (deterministic; no allocation).
//!
//! Steady state under a constant bias b: the leakage −b̂/T_b makes b̂ settle at
//! b̂ᵢ ≈ bᵢ·T_b K3ᵢ / (T_b K3ᵢ + K4ᵢ + Dᵢᵢ ωc) (diagonal D), e.g. ≈ 0.4 b in surge for the basin
//! tuning with D₁₁ = 2 kg/s; raise T_b or K4 when b̂ is fed forward (docs/observer.md).

use super::{EstimationError, check_finite};
use crate::math::{Mat3, Vec3, rotation, wrap_angle};
use crate::units::TimeStep;
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// Observer tuning (RON). Defaults: the basin tuning of vessel-data.md F.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObserverGains {
    /// Wave-model peak frequency ω0 (rad/s); default 2π (T_p = 1 s).
    pub omega0: f64,
    /// Wave-model relative damping λ (dimensionless, 0 < λ < ζn); default 0.05.
    pub lambda: f64,
    /// Filter cut-off ωc (rad/s); default 1.1 ω0.
    pub omega_c: f64,
    /// Bias time constant T_b (s); default 100.
    pub t_b_s: f64,
    /// K4 diagonal (N/m, N/m, N·m/rad); default [1, 1, 0.1].
    pub k4: [f64; 3],
    /// K3 = k3_scale · K4 (1/s); default 0.1.
    pub k3_scale: f64,
    /// Notch relative damping ζn (dimensionless, > λ); default 1.
    pub zeta_n: f64,
}

impl Default for ObserverGains {
    fn default() -> Self {
        Self {
            omega0: TAU,
            lambda: 0.05,
            omega_c: 1.1 * TAU,
            t_b_s: 100.0,
            k4: [1.0, 1.0, 0.1],
            k3_scale: 0.1,
            zeta_n: 1.0,
        }
    }
}

impl ObserverGains {
    /// The basin tuning with T_b = 1000 s and K4 = diag(10, 10, 1): b̂ tracks a constant bias
    /// to within a few per cent and η̂ has (almost) no offset under a constant load, at the
    /// same wave filtering (see docs/observer.md). Recommended when b̂ is fed forward.
    pub fn bias_tracking() -> Self {
        Self {
            t_b_s: 1000.0,
            k4: [10.0, 10.0, 1.0],
            ..Self::default()
        }
    }

    /// Check every gain; errors name the gain and value.
    pub fn validate(&self) -> Result<(), EstimationError> {
        let bad = |name, value, reason| {
            Err(EstimationError::InvalidParameter {
                name,
                value,
                reason,
            })
        };
        for (name, v) in [
            ("omega0", self.omega0),
            ("omega_c", self.omega_c),
            ("t_b_s", self.t_b_s),
            ("lambda", self.lambda),
            ("zeta_n", self.zeta_n),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(name, v, "must be finite and > 0");
            }
        }
        if self.lambda >= self.zeta_n {
            return bad(
                "lambda",
                self.lambda,
                "must be < zeta_n (notch needs ζn > λ)",
            );
        }
        if !(self.k3_scale.is_finite() && self.k3_scale >= 0.0) {
            return bad("k3_scale", self.k3_scale, "must be finite and >= 0");
        }
        for &k in &self.k4 {
            if !(k.is_finite() && k >= 0.0) {
                return bad("k4", k, "each entry must be finite and >= 0");
            }
        }
        Ok(())
    }
}

/// The observer's output.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct ObserverEstimate {
    /// Low-frequency pose η̂ (m, m, rad; heading wrapped), Earth frame.
    pub eta: Vec3,
    /// Low-frequency velocity ν̂ (m/s, m/s, rad/s), body frame.
    pub nu: Vec3,
    /// Bias b̂ (N, N, N·m), Earth frame (enters the model as Rᵀ b̂).
    pub bias: Vec3,
}

#[derive(Clone, Copy, Debug, PartialEq, Default)]
struct State {
    xi1: Vec3,
    xi2: Vec3,
    eta: Vec3,
    nu: Vec3,
    b: Vec3,
}

impl State {
    fn axpy(&self, h: f64, d: &State) -> State {
        State {
            xi1: self.xi1 + h * d.xi1,
            xi2: self.xi2 + h * d.xi2,
            eta: self.eta + h * d.eta,
            nu: self.nu + h * d.nu,
            b: self.b + h * d.b,
        }
    }
}

/// Fossen & Strand's passive observer for one vessel (see the module docs).
#[derive(Clone, Debug)]
pub struct PassiveObserver {
    gains: ObserverGains,
    m_inv: Mat3,
    /// −D (the deriv's form, negated once here).
    neg_d: Mat3,
    /// −ω₀² and 2λω₀ of the wave model, as the deriv multiplies them.
    wave_a: f64,
    wave_b: f64,
    k1a: f64,
    k1b: f64,
    k4: Vec3,
    k3: Vec3,
    x: State,
}

impl PassiveObserver {
    /// An observer with inertia `m` (kg, kg·m², incl. added mass) and linear damping `d`
    /// (kg/s, …) of the vessel, starting at pose `eta0` with ν̂ = 0, b̂ = 0, ξ̂ = 0.
    pub fn new(
        gains: &ObserverGains,
        m: Mat3,
        d: Mat3,
        eta0: Vec3,
    ) -> Result<Self, EstimationError> {
        gains.validate()?;
        if !(m.iter().all(|v| v.is_finite()) && d.iter().all(|v| v.is_finite())) {
            return Err(EstimationError::SingularMass);
        }
        let m_inv = m.try_inverse().ok_or(EstimationError::SingularMass)?;
        check_finite("initial pose", &eta0)?;
        let g = *gains;
        let k4 = Vec3::from(g.k4);
        let mut x = State {
            eta: eta0,
            ..State::default()
        };
        x.eta.z = wrap_angle(x.eta.z);
        Ok(Self {
            gains: g,
            m_inv,
            neg_d: -d,
            wave_a: -g.omega0 * g.omega0,
            wave_b: 2.0 * g.lambda * g.omega0,
            k1a: -2.0 * (g.zeta_n - g.lambda) * g.omega_c / g.omega0,
            k1b: 2.0 * g.omega0 * (g.zeta_n - g.lambda),
            k4,
            k3: g.k3_scale * k4,
            x,
        })
    }

    /// The tuning.
    pub fn gains(&self) -> &ObserverGains {
        &self.gains
    }

    /// The present estimate.
    pub fn estimate(&self) -> ObserverEstimate {
        ObserverEstimate {
            eta: self.x.eta,
            nu: self.x.nu,
            bias: self.x.b,
        }
    }

    /// The estimated wave-frequency pose C_w ξ̂ (m, m, rad).
    pub fn wave_estimate(&self) -> Vec3 {
        self.x.xi2
    }

    /// Restart at pose `eta` with zero velocity, bias and wave states.
    pub fn reset(&mut self, eta: Vec3) -> Result<(), EstimationError> {
        check_finite("reset pose", &eta)?;
        self.x = State {
            eta,
            ..State::default()
        };
        self.x.eta.z = wrap_angle(eta.z);
        Ok(())
    }

    fn deriv(&self, x: &State, y: &Vec3, tau: &Vec3, r: &Mat3) -> State {
        let g = &self.gains;
        let yhat = x.eta + x.xi2;
        let ytil = Vec3::new(y.x - yhat.x, y.y - yhat.y, wrap_angle(y.z - yhat.z));
        let rt = r.transpose();
        State {
            xi1: x.xi2 + self.k1a * ytil,
            xi2: self.wave_a * x.xi1 - self.wave_b * x.xi2 + self.k1b * ytil,
            eta: r * x.nu + g.omega_c * ytil,
            nu: self.m_inv
                * (self.neg_d * x.nu + rt * x.b + tau + rt * self.k4.component_mul(&ytil)),
            b: -x.b / g.t_b_s + self.k3.component_mul(&ytil),
        }
    }

    /// Advance by `dt` (checked when built) with measured pose `y` (m, m, rad, Earth frame)
    /// and the applied force `tau` (N, N, N·m, body frame); returns the new estimate. NaN/inf
    /// inputs are errors naming the component.
    pub fn step(
        &mut self,
        y: Vec3,
        tau: Vec3,
        dt: TimeStep,
    ) -> Result<ObserverEstimate, EstimationError> {
        check_finite("measured pose y", &y)?;
        check_finite("applied force tau", &tau)?;
        let dt = dt.get();
        let r = rotation(y.z);
        let x0 = self.x;
        let k1 = self.deriv(&x0, &y, &tau, &r);
        let k2 = self.deriv(&x0.axpy(0.5 * dt, &k1), &y, &tau, &r);
        let k3 = self.deriv(&x0.axpy(0.5 * dt, &k2), &y, &tau, &r);
        let k4 = self.deriv(&x0.axpy(dt, &k3), &y, &tau, &r);
        let mut x = x0;
        let h6 = dt / 6.0;
        x.xi1 += h6 * (k1.xi1 + 2.0 * k2.xi1 + 2.0 * k3.xi1 + k4.xi1);
        x.xi2 += h6 * (k1.xi2 + 2.0 * k2.xi2 + 2.0 * k3.xi2 + k4.xi2);
        x.eta += h6 * (k1.eta + 2.0 * k2.eta + 2.0 * k3.eta + k4.eta);
        x.nu += h6 * (k1.nu + 2.0 * k2.nu + 2.0 * k3.nu + k4.nu);
        x.b += h6 * (k1.b + 2.0 * k2.b + 2.0 * k3.b + k4.b);
        x.eta.z = wrap_angle(x.eta.z);
        self.x = x;
        Ok(self.estimate())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimation::waves::{WaveMotion, WaveSpec};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    /// CyberShip II linear DP model (vessel-data.md B).
    fn cs2() -> (Mat3, Mat3) {
        (
            Mat3::new(25.8, 0.0, 0.0, 0.0, 33.8, 1.0115, 0.0, 1.0115, 2.76),
            Mat3::new(2.0, 0.0, 0.0, 0.0, 7.0, 0.1, 0.0, 0.1, 0.5),
        )
    }

    struct Run {
        rms_est: Vec3,
        rms_meas: Vec3,
        bias_mean: Vec3,
    }

    /// Linear vessel M ν̇ + D ν = τ + Rᵀ b under a PD law on the true pose, measured with
    /// JONSWAP wave motion plus 0.5 mm / 0.05° noise; the observer sees y and the applied τ.
    fn simulate(gains: ObserverGains, b: Vec3, t_end: f64) -> Run {
        let (m, d) = cs2();
        let m_inv = m.try_inverse().unwrap();
        let dt = 0.01;
        let spec = WaveSpec {
            heading_rad: 0.5,
            ..WaveSpec::default()
        };
        let mut waves = WaveMotion::new(&spec, 42).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let noise = [
            Normal::new(0.0, 5e-4).unwrap(),
            Normal::new(0.0, 5e-4).unwrap(),
            Normal::new(0.0, 1e-3).unwrap(),
        ];
        let mut obs = PassiveObserver::new(&gains, m, d, Vec3::zeros()).unwrap();
        let (mut eta, mut nu) = (Vec3::new(0.02, -0.01, 0.02), Vec3::zeros());
        let kp = Vec3::new(5.0, 5.0, 1.0);
        let kd = Vec3::new(10.0, 10.0, 2.0);
        let (mut se, mut sm, mut sb, mut n) = (Vec3::zeros(), Vec3::zeros(), Vec3::zeros(), 0.0);
        let steps = (t_end / dt) as usize;
        for k in 0..steps {
            let t = k as f64 * dt;
            let w = waves.sample(t, eta.z).unwrap();
            let y = eta
                + w.pose
                + Vec3::new(
                    noise[0].sample(&mut rng),
                    noise[1].sample(&mut rng),
                    noise[2].sample(&mut rng),
                );
            // PD on the true low-frequency state (the test is about the observer, not control).
            let r = rotation(eta.z);
            let tau = -r.transpose() * kp.component_mul(&eta) - kd.component_mul(&nu);
            let est = obs.step(y, tau, TimeStep::new(dt).unwrap()).unwrap();
            // Plant, RK4 with τ held.
            let f = |e: &Vec3, v: &Vec3| {
                let r = rotation(e.z);
                (r * v, m_inv * (tau + r.transpose() * b - d * v))
            };
            let (a1, b1) = f(&eta, &nu);
            let (a2, b2) = f(&(eta + 0.5 * dt * a1), &(nu + 0.5 * dt * b1));
            let (a3, b3) = f(&(eta + 0.5 * dt * a2), &(nu + 0.5 * dt * b2));
            let (a4, b4) = f(&(eta + dt * a3), &(nu + dt * b3));
            // Compare estimate and measurement to the same (pre-step) true pose.
            if t > t_end - 100.0 {
                let ee = est.eta - eta;
                let em = y - eta;
                se += ee.component_mul(&ee);
                sm += em.component_mul(&em);
                sb += est.bias;
                n += 1.0;
            }
            eta += dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4);
            nu += dt / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4);
        }
        Run {
            rms_est: (se / n).map(f64::sqrt),
            rms_meas: (sm / n).map(f64::sqrt),
            bias_mean: sb / n,
        }
    }

    #[test]
    fn filters_waves_and_estimates_bias() {
        // Bias-tracking tuning: the leakage error is < 6 % (module docs): surge
        // 1000/(1000+10+13.8), sway 1000/(1000+10+48.3), yaw 100/(100+1+3.45).
        let gains = ObserverGains::bias_tracking();
        let b = Vec3::new(0.1, -0.05, 0.01);
        let run = simulate(gains, b, 400.0);
        for i in 0..3 {
            assert!(
                run.rms_est[i] <= 0.3 * run.rms_meas[i],
                "DOF {i}: rms(η̂ − η) {} vs rms(y − η) {}",
                run.rms_est[i],
                run.rms_meas[i]
            );
            assert!(
                (run.bias_mean[i] - b[i]).abs() <= 0.1 * b[i].abs(),
                "DOF {i}: b̂ {} vs b {}",
                run.bias_mean[i],
                b[i]
            );
        }
    }

    #[test]
    fn default_tuning_filters_waves_and_has_the_leak_offset() {
        let g = ObserverGains::default();
        // No bias: wave-frequency content of η̂ well below the measurement's.
        let run0 = simulate(g, Vec3::zeros(), 200.0);
        for i in 0..3 {
            assert!(run0.rms_est[i] <= 0.3 * run0.rms_meas[i], "DOF {i}");
        }
        // Constant surge bias: with the leak, ỹ settles at b/(T_b K3 + K4 + D11 ωc), so
        // b̂ = T_b K3 ỹ and η − η̂ = (1 − K1a) ỹ (module docs). Check both within 10 %.
        let b = Vec3::new(0.1, 0.0, 0.0);
        let run = simulate(g, b, 1500.0);
        let k3 = g.k3_scale * g.k4[0];
        let ytil = b.x / (g.t_b_s * k3 + g.k4[0] + 2.0 * g.omega_c);
        let k1a = -2.0 * (g.zeta_n - g.lambda) * g.omega_c / g.omega0;
        let bias_want = g.t_b_s * k3 * ytil;
        let offset_want = (1.0 - k1a) * ytil;
        assert!(
            (run.bias_mean.x / bias_want - 1.0).abs() < 0.1,
            "{} vs {bias_want}",
            run.bias_mean.x
        );
        assert!(
            (run.rms_est.x / offset_want - 1.0).abs() < 0.1,
            "{} vs {offset_want}",
            run.rms_est.x
        );
    }

    #[test]
    fn nan_and_bad_gains_are_errors() {
        let (m, d) = cs2();
        let mut o = PassiveObserver::new(&ObserverGains::default(), m, d, Vec3::zeros()).unwrap();
        let e = o
            .step(
                Vec3::new(0.0, 0.0, f64::NAN),
                Vec3::zeros(),
                TimeStep::new(0.01).unwrap(),
            )
            .unwrap_err();
        assert!(
            e.to_string().contains("y[2]") && e.to_string().contains("NaN"),
            "{e}"
        );
        // a zero time step is refused where it is built, naming the value
        let e = TimeStep::new(0.0).unwrap_err().to_string();
        assert!(e.contains("0.0 s") && e.contains("> 0"), "{e}");
        let bad = ObserverGains {
            lambda: 2.0,
            ..ObserverGains::default()
        };
        assert!(PassiveObserver::new(&bad, m, d, Vec3::zeros()).is_err());
        assert!(
            PassiveObserver::new(&ObserverGains::default(), Mat3::zeros(), d, Vec3::zeros())
                .is_err()
        );
        let g: ObserverGains =
            crate::ronfile::from_str("(t_b_s: 500.0)", std::path::Path::new("o.ron")).unwrap();
        assert_eq!(g.t_b_s, 500.0);
        assert_eq!(g.omega0, TAU);
    }

    #[test]
    fn heading_innovation_is_wrapped() {
        // Estimate at +179°, measurement at −179°: the observer moves through ±180°, not 358°.
        let (m, d) = cs2();
        let start = Vec3::new(0.0, 0.0, 179f64.to_radians());
        let mut o = PassiveObserver::new(&ObserverGains::default(), m, d, start).unwrap();
        let y = Vec3::new(0.0, 0.0, -179f64.to_radians());
        for _ in 0..500 {
            o.step(y, Vec3::zeros(), TimeStep::new(0.01).unwrap())
                .unwrap();
        }
        let e = wrap_angle(o.estimate().eta.z - y.z);
        assert!(e.abs() < 0.2f64.to_radians(), "{e}");
    }
}
