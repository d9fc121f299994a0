//! Protocol automata in RON (Figs 6–7): format, validation, pure semantics, runtime engine.
//!
//! - [`format`](mod@format): the RON file types (see `docs/protocol-format.md`);
//! - [`validate`]: load + check files, miette diagnostics with spans;
//! - [`semantics`]: the pure step function shared with the model checker;
//! - [`engine`]: the runtime on the simulation clock, traces and replay.

pub mod engine;
pub mod format;
pub mod semantics;
pub mod validate;
