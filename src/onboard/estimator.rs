//! The onboard estimator: what the controller and the neighbours see of the vessel.

use crate::estimation::{EstimationError, PassiveObserver};
use crate::math::{Vec3, rotation};
use crate::plant::HullState;
use crate::plant::sensor::Measurement;
use crate::units::TimeStep;

/// Raw measurement, or the passive nonlinear observer (Fossen & Strand) that filters out the
/// wave-frequency motion and estimates the slowly varying bias.
#[derive(Clone, Debug)]
pub enum Estimator {
    /// η̂ = y, ν̂ = measured ν.
    Raw,
    /// The passive observer; with `bias_feedforward` its bias estimate b̂ is fed forward as
    /// τ_ff = −Rᵀ(ψ̂) b̂.
    Observer {
        /// The observer.
        observer: Box<PassiveObserver>,
        /// Feed the bias estimate forward.
        bias_feedforward: bool,
    },
}

impl Estimator {
    /// One update from the measurement and the τ applied over the last period; returns the
    /// estimate and the feed-forward force (zero unless the bias is fed forward).
    pub fn update(
        &mut self,
        meas: &Measurement,
        tau_applied: &Vec3,
        dt: TimeStep,
    ) -> Result<(HullState, Vec3), EstimationError> {
        match self {
            Estimator::Raw => Ok((
                HullState {
                    eta: meas.eta,
                    nu: meas.nu,
                },
                Vec3::zeros(),
            )),
            Estimator::Observer {
                observer,
                bias_feedforward,
            } => {
                let e = observer.step(meas.eta, *tau_applied, dt)?;
                let ff = if *bias_feedforward {
                    -(rotation(e.eta.z).transpose() * e.bias)
                } else {
                    Vec3::zeros()
                };
                Ok((
                    HullState {
                        eta: e.eta,
                        nu: e.nu,
                    },
                    ff,
                ))
            }
        }
    }
}
