//! Wave filtering: wave-frequency motion models and the passive nonlinear observer.
//!
//! - `waves`: wave-frequency pose η_w(t) added to the measurement, from a JONSWAP spectrum
//!   (sum of seeded random-phase components) or a second-order shaping filter driven by seeded
//!   white noise (vessel-data.md G).
//! - `observer`: the passive nonlinear observer of Fossen & Strand (1999) estimating the
//!   low-frequency pose η̂, velocity ν̂ and bias b̂ (vessel-data.md F).
//!
//! See docs/observer.md.

mod observer;
mod waves;

pub use observer::{ObserverEstimate, ObserverGains, PassiveObserver};
pub use waves::{MAX_WAVE_COMPONENTS, WaveModel, WaveMotion, WaveRao, WaveSample, WaveSpec};

/// Errors of the estimation layer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EstimationError {
    /// A parameter is out of range.
    #[error("{name} = {value}: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What is required.
        reason: &'static str,
    },
    /// A non-finite input.
    #[error("{what}[{index}] is not finite: {value}")]
    NonFinite {
        /// Which input.
        what: &'static str,
        /// Component index.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A stateful wave model was asked for an earlier time than its last sample.
    #[error("wave sample time t = {t} s is before the last sample at {last} s")]
    TimeWentBackwards {
        /// Last sample time (s).
        last: f64,
        /// Requested time (s).
        t: f64,
    },
    /// The inertia matrix M is not invertible.
    #[error("inertia matrix M is singular or not finite")]
    SingularMass,
}

/// Check every component of `v` is finite, naming `what` in the error.
pub(crate) fn check_finite(
    what: &'static str,
    v: &crate::math::Vec3,
) -> Result<(), EstimationError> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(EstimationError::NonFinite {
            what,
            index,
            value: v[index],
        }),
        None => Ok(()),
    }
}
