//! Protocol automata in RON (Figs 6–7): format, validation, pure semantics, runtime.
//!
//! - [`format`](mod@format): the RON file types (see `docs/protocol-format.md`);
//! - [`validate`]: load + check files, miette diagnostics with spans;
//! - [`semantics`]: the semantics, re-exporting `ir` (compiled types), `compile`, `step`
//!   (the pure step function shared with the model checker) and `bind` (automata on a fleet);
//! - [`loader`]: the one automata loader (`run`, `check`, `validate`, `dot`): files, folders,
//!   property files, the manoeuvre names automata may command;
//! - [`instance`]: one vessel's protocol instance (what its onboard stack runs);
//! - [`message`]: the messages it hands to the network (numbered, for the duplicate filter);
//! - [`engine`]: all instances of a fleet on one clock (scripted tests, replay; it re-exports
//!   the runtime types of `instance`, `message` and `trace` for older imports);
//! - [`trace`]: the trace and replay records.

mod bind;
mod compile;
pub mod engine;
pub mod format;
pub mod instance;
mod ir;
pub mod loader;
pub mod message;
pub mod semantics;
mod step;
pub mod trace;
pub mod validate;
