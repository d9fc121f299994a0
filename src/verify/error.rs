//! The checker's error type.

use std::path::PathBuf;

use super::props;

/// Why a check could not run.
#[derive(Debug, thiserror::Error)]
pub enum VerifyError {
    /// A file or directory could not be read.
    #[error("{path}: {source}")]
    Io {
        /// Path.
        path: PathBuf,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
    /// An automaton file did not validate.
    #[error("{0}")]
    Automaton(String),
    /// A property file is invalid.
    #[error(transparent)]
    Property(#[from] props::PropError),
    /// The automata could not be bound into a system.
    #[error("binding the system: {0}")]
    Bind(String),
    /// No automaton was given.
    #[error("no automaton files given (pass a directory or .ron files)")]
    NoAutomata,
    /// A checker limit was exceeded.
    #[error("{0}")]
    Limit(String),
    /// The state bound was hit.
    #[error(
        "state bound hit: more than {limit} reachable states; raise max_states (--max-states) \
         or reduce movers/capacity, or enable symmetry reduction"
    )]
    StateBound {
        /// The bound.
        limit: usize,
    },
    /// The reachable graph is too large to draw.
    #[error("the reachable graph has {states} states; DOT output is limited to {limit}")]
    GraphTooLarge {
        /// States.
        states: usize,
        /// Limit.
        limit: usize,
    },
    /// An inconsistency inside the checker (a bug: please report).
    #[error("internal checker error: {0}")]
    Internal(String),
}
