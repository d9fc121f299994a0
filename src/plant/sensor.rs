//! Position reference and velocity sensors: the low-frequency state plus white Gaussian noise
//! (the wave-frequency motion is added by the simulation from `estimation::waves`).

use crate::math::{Vec3, wrap_angle};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// Sensor noise levels (one standard deviation).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorSpec {
    /// Position noise σ (m), both axes.
    pub pos_sigma_m: f64,
    /// Heading noise σ (rad).
    pub yaw_sigma_rad: f64,
    /// Linear velocity noise σ (m/s), both axes (used when no observer estimates ν).
    pub vel_sigma_m_per_s: f64,
    /// Yaw-rate noise σ (rad/s).
    pub yaw_rate_sigma_rad_per_s: f64,
}

impl Default for SensorSpec {
    /// Basin-level noise of the paper's experiment: 5 mm, 0.2°; velocity 2 mm/s, 0.1°/s.
    fn default() -> Self {
        Self {
            pos_sigma_m: 0.005,
            yaw_sigma_rad: 0.2_f64.to_radians(),
            vel_sigma_m_per_s: 0.002,
            yaw_rate_sigma_rad_per_s: 0.1_f64.to_radians(),
        }
    }
}

/// A sensor fault (scenario event `SensorFault`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum SensorFaultKind {
    /// No data: the reading is NaN.
    Dropout,
    /// The sensor repeats its last reading.
    Frozen,
    /// Wild readings: the true value plus `offset` (m, m, rad) plus noise.
    Wild {
        /// Offset added to η.
        offset: [f64; 3],
    },
}

/// One noisy reading of pose and velocity.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct Measurement {
    /// Measured η (m, m, rad).
    pub eta: Vec3,
    /// Measured ν (m/s, m/s, rad/s).
    pub nu: Vec3,
}

/// A seeded sensor.
#[derive(Clone, Debug)]
pub struct Sensor {
    spec: SensorSpec,
    rng: ChaCha8Rng,
    unit: Normal<f64>,
}

/// A negative or non-finite noise level.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("sensor: {field} = {value} must be finite and ≥ 0")]
pub struct SensorError {
    /// Offending field.
    pub field: &'static str,
    /// Offending value.
    pub value: f64,
}

impl Sensor {
    /// A sensor with its own seed.
    pub fn new(spec: SensorSpec, seed: u64) -> Result<Self, SensorError> {
        for (field, value) in [
            ("pos_sigma_m", spec.pos_sigma_m),
            ("yaw_sigma_rad", spec.yaw_sigma_rad),
            ("vel_sigma_m_per_s", spec.vel_sigma_m_per_s),
            ("yaw_rate_sigma_rad_per_s", spec.yaw_rate_sigma_rad_per_s),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(SensorError { field, value });
            }
        }
        Ok(Self {
            spec,
            rng: ChaCha8Rng::seed_from_u64(seed),
            unit: Normal::new(0.0, 1.0).expect("unit normal"),
        })
    }

    /// Measure: `eta_true` (already including any wave-frequency motion) and `nu_true` plus noise.
    pub fn measure(&mut self, eta_true: &Vec3, nu_true: &Vec3) -> Measurement {
        let s = self.spec;
        let mut n = || self.unit.sample(&mut self.rng);
        let eta = Vec3::new(
            eta_true.x + s.pos_sigma_m * n(),
            eta_true.y + s.pos_sigma_m * n(),
            wrap_angle(eta_true.z + s.yaw_sigma_rad * n()),
        );
        let nu = Vec3::new(
            nu_true.x + s.vel_sigma_m_per_s * n(),
            nu_true.y + s.vel_sigma_m_per_s * n(),
            nu_true.z + s.yaw_rate_sigma_rad_per_s * n(),
        );
        Measurement { eta, nu }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_has_the_stated_sigma() {
        let mut s = Sensor::new(SensorSpec::default(), 11).unwrap();
        let n = 100_000;
        let mut acc = 0.0;
        for _ in 0..n {
            let m = s.measure(&Vec3::zeros(), &Vec3::zeros());
            acc += m.eta.x * m.eta.x;
        }
        let sd = (acc / n as f64).sqrt();
        assert!((sd - 0.005).abs() < 1e-4, "{sd}");
    }

    #[test]
    fn negative_sigma_is_refused() {
        let spec = SensorSpec {
            pos_sigma_m: -1.0,
            ..Default::default()
        };
        assert!(
            Sensor::new(spec, 1)
                .unwrap_err()
                .to_string()
                .contains("pos_sigma_m")
        );
    }
}
