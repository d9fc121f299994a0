//! The environment τ_env of eq. (1): ocean current (through the relative velocity ν_r = ν − ν_c),
//! a slowly varying Earth-fixed drift load (constant + first-order Gauss–Markov), wind, and
//! scheduled disturbance steps. Waves enter through the measurement (`estimation::waves`).

use crate::math::{Vec3, rotation};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Ocean current: V_c from direction β_c (vessel-data.md G).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct CurrentSpec {
    /// Speed V_c (m/s).
    pub speed_m_per_s: f64,
    /// Direction β_c the current flows towards, NED (rad).
    pub direction_rad: f64,
}

impl CurrentSpec {
    /// Earth-fixed current velocity [V_c cos β_c, V_c sin β_c, 0] (m/s).
    pub fn earth_velocity(&self) -> Vec3 {
        Vec3::new(
            self.speed_m_per_s * self.direction_rad.cos(),
            self.speed_m_per_s * self.direction_rad.sin(),
            0.0,
        )
    }
}

/// A slowly varying Earth-fixed load b(t) = b0 + w(t), ẇ = −w/T + noise (first-order
/// Gauss–Markov with stationary standard deviation σ per axis).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct DriftSpec {
    /// Mean Earth-fixed load b0 = [F_N (N), F_E (N), M_z (N·m)].
    pub mean: [f64; 3],
    /// Stationary standard deviation of the Gauss–Markov part [N, N, N·m].
    pub sigma: [f64; 3],
    /// Correlation time T of the Gauss–Markov part (s).
    pub time_constant_s: f64,
}

/// Steady wind with a simple load model τ = ½ ρ_a V² [C_X A_F cos γ, C_Y A_L sin γ,
/// C_N A_L L sin 2γ], γ the wind angle of attack relative to the bow (vessel-data.md G).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct WindSpec {
    /// Wind speed (m/s).
    pub speed_m_per_s: f64,
    /// Direction the wind comes from, NED (rad).
    pub from_rad: f64,
    /// Frontal projected area A_F (m²).
    pub frontal_area_m2: f64,
    /// Lateral projected area A_L (m²).
    pub lateral_area_m2: f64,
    /// Surge coefficient C_X (–).
    pub cx: f64,
    /// Sway coefficient C_Y (–).
    pub cy: f64,
    /// Yaw coefficient C_N (–).
    pub cn: f64,
}

/// Air density ρ_a (kg/m³).
pub const RHO_AIR: f64 = 1.224;

/// All environmental parameters of a scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct EnvironmentSpec {
    /// Ocean current.
    #[serde(default)]
    pub current: CurrentSpec,
    /// Slowly varying drift load.
    #[serde(default)]
    pub drift: DriftSpec,
    /// Wind.
    #[serde(default)]
    pub wind: WindSpec,
}

/// An inconsistent environment parameter.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("environment: {field} = {value} is invalid ({why})")]
pub struct EnvironmentError {
    /// Offending field.
    pub field: &'static str,
    /// Offending value.
    pub value: f64,
    /// Why.
    pub why: &'static str,
}

impl EnvironmentSpec {
    /// Check finiteness and signs.
    pub fn validate(&self) -> Result<(), EnvironmentError> {
        let fin = |field, value: f64| {
            if value.is_finite() {
                Ok(())
            } else {
                Err(EnvironmentError {
                    field,
                    value,
                    why: "not finite",
                })
            }
        };
        let nonneg = |field, value: f64| {
            if value.is_finite() && value >= 0.0 {
                Ok(())
            } else {
                Err(EnvironmentError {
                    field,
                    value,
                    why: "must be finite and ≥ 0",
                })
            }
        };
        nonneg("current.speed_m_per_s", self.current.speed_m_per_s)?;
        fin("current.direction_rad", self.current.direction_rad)?;
        for i in 0..3 {
            fin("drift.mean", self.drift.mean[i])?;
            nonneg("drift.sigma", self.drift.sigma[i])?;
        }
        if self.drift.sigma.iter().any(|s| *s > 0.0) && !(self.drift.time_constant_s > 0.0) {
            return Err(EnvironmentError {
                field: "drift.time_constant_s",
                value: self.drift.time_constant_s,
                why: "must be > 0 when sigma > 0",
            });
        }
        nonneg("wind.speed_m_per_s", self.wind.speed_m_per_s)?;
        fin("wind.from_rad", self.wind.from_rad)?;
        Ok(())
    }
}

/// The running environment of one module: Gauss–Markov state and its seeded RNG.
#[derive(Clone, Debug)]
pub struct Environment {
    spec: Arc<EnvironmentSpec>,
    gm: Vec3,
    rng: ChaCha8Rng,
    unit: Normal<f64>,
    /// The drift process's factors for the last step length: (dt (s), φ = e^{−dt/T},
    /// √(1 − φ²)), computed once per step length instead of every step.
    drift_factors: (f64, f64, f64),
    /// The spec's current, Earth-fixed (m/s): constant, computed once.
    current_earth: Vec3,
}

impl Environment {
    /// Start the environment of one module from its own seed (the spec may be shared by the
    /// fleet: it is read-only per step).
    pub fn new(spec: impl Into<Arc<EnvironmentSpec>>, seed: u64) -> Result<Self, EnvironmentError> {
        let spec = spec.into();
        spec.validate()?;
        Ok(Self {
            gm: Vec3::zeros(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            unit: Normal::new(0.0, 1.0).expect("unit normal"),
            drift_factors: (f64::NAN, 0.0, 0.0),
            current_earth: spec.current.earth_velocity(),
            spec,
        })
    }

    /// The spec.
    pub fn spec(&self) -> &EnvironmentSpec {
        &self.spec
    }

    /// Advance the Gauss–Markov drift by `dt` (exact discretisation) and return the current
    /// Earth-fixed drift load b(t) [N, N, N·m].
    pub fn advance(&mut self, dt: f64) -> Vec3 {
        let d = &self.spec.drift;
        if d.time_constant_s > 0.0 {
            if self.drift_factors.0.to_bits() != dt.to_bits() {
                let phi = (-dt / d.time_constant_s).exp();
                self.drift_factors = (dt, phi, (1.0 - phi * phi).sqrt());
            }
            let (_, phi, q) = self.drift_factors;
            for i in 0..3 {
                let n = self.unit.sample(&mut self.rng);
                self.gm[i] = phi * self.gm[i] + d.sigma[i] * q * n;
            }
        }
        Vec3::new(d.mean[0], d.mean[1], d.mean[2]) + self.gm
    }

    /// Earth-fixed current velocity (m/s).
    pub fn current_earth(&self) -> Vec3 {
        self.current_earth
    }

    /// Body-frame wind load at heading ψ (N, N, N·m), body length `length_m`.
    pub fn wind_body(&self, psi: f64, length_m: f64) -> Vec3 {
        wind_load(&self.spec.wind, psi, length_m)
    }
}

/// Body-frame wind load at heading ψ for body length L (N, N, N·m); the vessel's own speed is
/// neglected (station keeping).
pub fn wind_load(w: &WindSpec, psi: f64, length_m: f64) -> Vec3 {
    if w.speed_m_per_s == 0.0 {
        return Vec3::zeros();
    }
    // Angle of attack γ: the wind comes from `from_rad`; relative to the bow.
    let gamma = w.from_rad - psi;
    let q = 0.5 * RHO_AIR * w.speed_m_per_s * w.speed_m_per_s;
    // A head wind (γ = 0) pushes the vessel astern: −C_X.
    Vec3::new(
        -q * w.cx * w.frontal_area_m2 * gamma.cos(),
        -q * w.cy * w.lateral_area_m2 * gamma.sin(),
        -q * w.cn * w.lateral_area_m2 * length_m * (2.0 * gamma).sin(),
    )
}

/// Body-frame load from an Earth-fixed load at heading ψ: Jᵀ(ψ) b.
#[inline]
pub fn earth_to_body(b: &Vec3, psi: f64) -> Vec3 {
    rotation(psi).transpose() * b
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gauss_markov_has_the_stated_sigma_and_is_seeded() {
        let spec = EnvironmentSpec {
            drift: DriftSpec {
                mean: [0.1, 0.0, 0.0],
                sigma: [0.05, 0.02, 0.0],
                time_constant_s: 5.0,
            },
            ..Default::default()
        };
        let mut a = Environment::new(spec.clone(), 3).unwrap();
        let mut b = Environment::new(spec, 3).unwrap();
        let n = 200_000;
        let (mut s, mut s2) = (0.0, 0.0);
        for _ in 0..n {
            let x = a.advance(0.1);
            assert_eq!(x, b.advance(0.1));
            s += x.x;
            s2 += (x.x - 0.1).powi(2);
        }
        let mean = s / n as f64;
        let sd = (s2 / n as f64).sqrt();
        assert!((mean - 0.1).abs() < 0.01, "{mean}");
        assert!((sd - 0.05).abs() < 0.005, "{sd}");
    }

    #[test]
    fn head_wind_pushes_astern_and_beam_wind_pushes_sideways() {
        let w = WindSpec {
            speed_m_per_s: 5.0,
            from_rad: 0.0,
            frontal_area_m2: 0.1,
            lateral_area_m2: 0.4,
            cx: 0.6,
            cy: 0.8,
            cn: 0.1,
        };
        let f = wind_load(&w, 0.0, 1.8);
        assert!(f.x < 0.0 && f.y.abs() < 1e-12 && f.z.abs() < 1e-12);
        let f = wind_load(&w, -std::f64::consts::FRAC_PI_2, 1.8); // wind from starboard beam
        assert!(f.y < 0.0 && f.x.abs() < 1e-12);
        assert!((f.y + 0.5 * RHO_AIR * 25.0 * 0.8 * 0.4).abs() < 1e-12);
    }

    #[test]
    fn invalid_environment_names_the_field() {
        let spec = EnvironmentSpec {
            current: CurrentSpec {
                speed_m_per_s: f64::NAN,
                direction_rad: 0.0,
            },
            ..Default::default()
        };
        let e = Environment::new(spec, 1).unwrap_err().to_string();
        assert!(e.contains("current.speed_m_per_s"), "{e}");
    }
}
