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
        let far = far_from_prediction(m, est, dt);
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

/// Is `m` further than the gates from the one-step prediction η̂ + J(ψ̂) ν̂ dt
/// ([`far_from_prediction_exact`])? The same answer, mostly without J's `sin_cos`: J only
/// turns ν̂, so the prediction's position lies |ν̂_xy| dt from η̂, and when the triangle
/// inequality puts the reading's distance clear of [`GATE_POS_M`] by 0.1 % either way (far
/// beyond the rounding of coordinates below 1e9 m) the position test is settled; the heading
/// test needs no J (its last row is (0, 0, 1): the predicted heading is ψ̂ + r̂ dt, up to the
/// sign of a zero, which the test does not see). Anything non-finite, huge or too close to call
/// takes the exact path.
#[inline]
fn far_from_prediction(m: &Measurement, est: &HullState, dt: f64) -> bool {
    let (e, nu) = (&est.eta, &est.nu);
    let tame = non_finite_probe(e) + non_finite_probe(nu) == 0.0
        && e.x
            .abs()
            .max(e.y.abs())
            .max(m.eta.x.abs())
            .max(m.eta.y.abs())
            < 1e9;
    if tame {
        let (ax, ay) = (m.eta.x - e.x, m.eta.y - e.y);
        let a = (ax * ax + ay * ay).sqrt();
        let d = (nu.x * nu.x + nu.y * nu.y).sqrt() * dt;
        if a + d < GATE_POS_M * 0.999 {
            return wrap_angle(m.eta.z - (e.z + nu.z * dt)).abs() > GATE_YAW_RAD;
        }
        if a - d > GATE_POS_M * 1.001 {
            return true;
        }
    }
    far_from_prediction_exact(m, est, dt)
}

/// The gate's test as written: the prediction η̂ + J(ψ̂) ν̂ dt, then `hypot(..) > GATE_POS_M`
/// ([`hypot_above`], exact) or the heading off by more than [`GATE_YAW_RAD`].
fn far_from_prediction_exact(m: &Measurement, est: &HullState, dt: f64) -> bool {
    let d = rotation(est.eta.z) * est.nu * dt;
    let (px, py, pz) = (est.eta.x + d.x, est.eta.y + d.y, est.eta.z + d.z);
    hypot_above(m.eta.x - px, m.eta.y - py, GATE_POS_M)
        || wrap_angle(m.eta.z - pz).abs() > GATE_YAW_RAD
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
    fn far_test_without_rotation_agrees_with_the_exact_one() {
        let mut checked = 0;
        for (i, psi) in [0.0, 0.7, -2.9, 3.1].into_iter().enumerate() {
            for u in [-1.3, -0.2, 0.0, 0.05, 0.4] {
                for r in [-0.5, 0.0, 0.3] {
                    let est = HullState {
                        eta: Vec3::new(10.0 * i as f64, -3.0, psi),
                        nu: Vec3::new(u, 0.5 * u - 0.1, r),
                    };
                    for k in -60..=60 {
                        for (dx, dz) in [(0.0, 0.0), (0.3, 0.19), (-0.1, -0.21), (0.2, 0.0)] {
                            let x = k as f64 * 0.0125;
                            let m = Measurement {
                                eta: est.eta + Vec3::new(x, dx + 0.3 * x, dz),
                                nu: Vec3::zeros(),
                            };
                            for dt in [0.01, 0.1] {
                                assert_eq!(
                                    far_from_prediction(&m, &est, dt),
                                    far_from_prediction_exact(&m, &est, dt),
                                    "{est:?} {m:?} {dt}"
                                );
                                checked += 1;
                            }
                        }
                    }
                }
            }
        }
        assert!(checked > 10_000);
        // non-finite or huge: the exact path
        let est = HullState {
            eta: Vec3::new(f64::NAN, 0.0, 0.0),
            nu: Vec3::zeros(),
        };
        assert_eq!(
            far_from_prediction(&at(0.1), &est, 0.1),
            far_from_prediction_exact(&at(0.1), &est, 0.1)
        );
        let est = HullState {
            eta: Vec3::new(2e9, 0.0, 0.0),
            nu: Vec3::new(f64::INFINITY, 0.0, 0.0),
        };
        assert_eq!(
            far_from_prediction(&at(2e9), &est, 0.1),
            far_from_prediction_exact(&at(2e9), &est, 0.1)
        );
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
