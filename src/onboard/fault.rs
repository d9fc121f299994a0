//! Onboard sensor-fault detection (issue 12): a measurement gate in front of the estimator.
//!
//! A reading is rejected when it is not finite (dropout, NaN), when it is further than
//! [`GATE_POS_M`] / [`GATE_YAW_RAD`] from the estimate predicted one step ahead (a wild
//! reading), or when it repeats the previous reading bit for bit for [`FROZEN_STEPS`] steps (a
//! frozen sensor: real readings carry noise and motion). While readings are rejected the
//! estimator *coasts*: it is fed its own one-step prediction η̂ + R(ψ̂) ν̂ dt with ν̂ held (and
//! after [`MAX_COAST_S`] of coasting with ν̂ = 0, holding the last pose), so the controller's
//! input, and therefore the thrust, stays finite and continuous. Readings that disagree with
//! the prediction but agree with each other for [`REACQUIRE_S`] are accepted again (the vessel
//! really is elsewhere, e.g. after a long coast); a constant wild offset lasting longer than
//! that is therefore eventually believed: the gate has no redundant sensor to tell them apart.

use crate::math::{Vec3, hypot_above, non_finite_probe, rotation, wrap_angle};
use crate::plant::HullState;
use crate::plant::sensor::Measurement;
use crate::units::TimeStep;

/// Largest one-step disagreement in position between reading and prediction (m).
pub const GATE_POS_M: f64 = 0.5;
/// Largest one-step disagreement in heading (rad).
pub const GATE_YAW_RAD: f64 = 0.2;
/// Identical consecutive readings that mark the sensor frozen.
pub const FROZEN_STEPS: u32 = 3;
/// Consistent-but-far readings for this long are accepted again (s).
pub const REACQUIRE_S: f64 = 5.0;
/// Coasting longer than this stops extrapolating the velocity (s).
pub const MAX_COAST_S: f64 = 10.0;

/// Why the last reading was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rejection {
    /// Not finite.
    NonFinite,
    /// Too far from the prediction.
    Wild,
    /// Repeats the previous reading.
    Frozen,
}

/// The gate's state.
#[derive(Clone, Debug, Default)]
pub struct MeasurementGate {
    last_raw: Option<Measurement>,
    identical: u32,
    coasting_s: f64,
    far_consistent_s: f64,
    last_far: Option<Measurement>,
    /// Rejected readings so far.
    pub rejected: u64,
    /// Why the last reading was rejected (`None`: accepted).
    pub last_rejection: Option<Rejection>,
}

impl MeasurementGate {
    /// Seconds the estimator has been coasting (0 when the last reading was accepted).
    pub fn coasting_s(&self) -> f64 {
        self.coasting_s
    }

    /// The reading the estimator should use: `meas` if it passes, else the prediction from
    /// `estimate` one step of `dt` ahead.
    pub fn check(&mut self, meas: &Measurement, estimate: &HullState, dt: TimeStep) -> Measurement {
        let dt = dt.get();
        let rejection = self.classify(meas, estimate, dt);
        self.last_raw = Some(*meas);
        self.last_rejection = rejection;
        match rejection {
            None => {
                self.coasting_s = 0.0;
                *meas
            }
            Some(_) => {
                self.rejected += 1;
                self.coasting_s += dt;
                let nu = if self.coasting_s > MAX_COAST_S {
                    Vec3::zeros()
                } else {
                    estimate.nu
                };
                let d = rotation(estimate.eta.z) * nu * dt;
                Measurement {
                    eta: Vec3::new(
                        estimate.eta.x + d.x,
                        estimate.eta.y + d.y,
                        wrap_angle(estimate.eta.z + d.z),
                    ),
                    nu,
                }
            }
        }
    }

    fn classify(&mut self, m: &Measurement, est: &HullState, dt: f64) -> Option<Rejection> {
        if non_finite_probe(&m.eta) + non_finite_probe(&m.nu) != 0.0 {
            self.identical = 0;
            return Some(Rejection::NonFinite);
        }
        if self.last_raw.is_some_and(|p| p == *m) {
            self.identical += 1;
        } else {
            self.identical = 0;
        }
        if self.identical + 1 >= FROZEN_STEPS {
            return Some(Rejection::Frozen);
        }
        let d = rotation(est.eta.z) * est.nu * dt;
        let (px, py, pz) = (est.eta.x + d.x, est.eta.y + d.y, est.eta.z + d.z);
        // `hypot_above`: `hypot(..) > GATE_POS_M`, exactly, without the libm call
        let far = hypot_above(m.eta.x - px, m.eta.y - py, GATE_POS_M)
            || wrap_angle(m.eta.z - pz).abs() > GATE_YAW_RAD;
        if !far {
            self.far_consistent_s = 0.0;
            self.last_far = None;
            return None;
        }
        // far from the prediction: consistent with the previous far reading?
        let consistent = self.last_far.is_some_and(|q| {
            (m.eta.x - q.eta.x).hypot(m.eta.y - q.eta.y) <= GATE_POS_M
                && wrap_angle(m.eta.z - q.eta.z).abs() <= GATE_YAW_RAD
        });
        self.far_consistent_s = if consistent {
            self.far_consistent_s + dt
        } else {
            0.0
        };
        self.last_far = Some(*m);
        if self.far_consistent_s >= REACQUIRE_S {
            self.far_consistent_s = 0.0;
            self.last_far = None;
            return None;
        }
        Some(Rejection::Wild)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(x: f64) -> Measurement {
        Measurement {
            eta: Vec3::new(x, 0.0, 0.0),
            nu: Vec3::zeros(),
        }
    }

    #[test]
    fn rejects_nan_wild_and_frozen_and_coasts() {
        let dt = TimeStep::new(0.1).unwrap();
        let mut g = MeasurementGate::default();
        let est = HullState {
            eta: Vec3::zeros(),
            nu: Vec3::new(0.1, 0.0, 0.0),
        };
        assert_eq!(g.check(&at(0.001), &est, dt), at(0.001));
        let nan = Measurement {
            eta: Vec3::repeat(f64::NAN),
            nu: Vec3::zeros(),
        };
        let c = g.check(&nan, &est, dt);
        assert_eq!(g.last_rejection, Some(Rejection::NonFinite));
        assert!((c.eta.x - 0.01).abs() < 1e-12, "{c:?}");
        g.check(&at(3.0), &est, dt);
        assert_eq!(g.last_rejection, Some(Rejection::Wild));
        g.check(&at(0.002), &est, dt);
        assert_eq!(g.last_rejection, None);
        g.check(&at(0.002), &est, dt);
        g.check(&at(0.002), &est, dt);
        assert_eq!(g.last_rejection, Some(Rejection::Frozen));
    }

    #[test]
    fn consistent_far_readings_are_reacquired() {
        let dt = TimeStep::new(0.1).unwrap();
        let mut g = MeasurementGate::default();
        let est = HullState::default();
        let mut accepted_at = None;
        for k in 0..100 {
            let m = at(2.0 + 1e-4 * k as f64);
            g.check(&m, &est, dt);
            if g.last_rejection.is_none() {
                accepted_at = Some(k);
                break;
            }
        }
        // 5 s of consistent readings at 10 Hz (± one step of float accumulation)
        assert!(matches!(accepted_at, Some(49..=51)), "{accepted_at:?}");
    }
}
