//! The crate-level error type: every layer's typed error, wrapped.

pub use crate::ronfile::RonError;

/// Any Flotilla error.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A RON file failed to load.
    #[error(transparent)]
    Ron(#[from] RonError),
    /// A value is out of range or inconsistent (names the value).
    #[error("invalid value: {0}")]
    Invalid(String),
    /// Thrust allocation or thruster model failure.
    #[error(transparent)]
    Alloc(#[from] crate::allocation::AllocError),
    /// Wave or observer failure.
    #[error(transparent)]
    Estimation(#[from] crate::estimation::EstimationError),
    /// Manoeuvre specs or conditions.
    #[error(transparent)]
    Manoeuvre(#[from] crate::manoeuvre::ManoeuvreError),
    /// Supervisor failure (a caller or spec bug, not a refusal).
    #[error(transparent)]
    Supervisor(#[from] crate::supervisor::SupervisorError),
    /// Writing output failed.
    #[error("i/o: {0}")]
    Io(#[from] std::io::Error),
}

/// Result with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
