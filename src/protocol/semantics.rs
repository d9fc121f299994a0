//! Pure, deterministic step semantics of protocol automata, shared by the simulator's engine and
//! the model checker.
//!
//! A [`Compiled`] automaton interns every name to a small integer. An [`Instance`] is the whole
//! dynamic state of one running automaton (current state, variable values, running timers) in
//! a small `Copy` struct. A [`Binding`] says which module an instance runs on, which module each
//! peer slot is bound to and the role of every module. [`Compiled::fire`] maps
//! (binding, instance, event) to the next instance and a fixed-capacity list of outputs.
//!
//! Exact semantics:
//! - **Choice**: of the transitions leaving the current state, in file order, the first whose
//!   trigger matches the event and whose guard holds fires. The validator rejects pairs that
//!   can both match (so file order never silently decides).
//! - **Unmatched events**: a message with no matching transition is consumed and *ignored*
//!   (traced as such); an operator command, supervisor event or condition likewise has no
//!   effect. A `Timeout` event for a running timer always stops that timer, whether or not a
//!   transition handles it; a `Timeout` for a stopped timer is not an event (ignored, no change).
//! - **Actions** run in order; `Set` takes effect immediately (later actions see the new value);
//!   guards and expressions see `Sender`/`Payload` of the triggering message.
//! - **Timers** belong to the automaton, not to a state: `StartTimer` (re)starts, `CancelTimer`
//!   stops, expiry stops; changing state does not touch timers.
//! - **States** have no entry/exit actions; a self-transition runs its actions only.
//! - **Values** are `i8`: `Bool` 0/1, `Range` the integer, `Enum` the symbol index, `Peer` the
//!   module index or [`NOBODY`] (-1). `Next(v)` wraps to `lo` after `hi`.
//! - **Sending** to a peer variable holding `Nobody` sends nothing.
//!
//! The code is split by responsibility: `ir` (the compiled types),
//! `compile` (RON → compiled), `step` (the step function) and
//! `bind` (automata bound to a fleet). This module re-exports them all.

pub use super::bind::*;
pub use super::ir::*;
