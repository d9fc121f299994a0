//! The checker's fast path: global states bit-packed into a few `u64` words, and memoised local
//! transition tables.
//!
//! An automaton's step depends only on its own local state (state, running timers, variables)
//! and the event, never on the rest of the system. So every (instance, local state) is stepped
//! through [`System::fire`](crate::protocol::semantics::System::fire) once, the first time the
//! exploration meets it, and the result is stored as a `Move`: the next local state, the
//! transition, and the sends already resolved to (channel, message code). Successor
//! generation is then field surgery on the packed key: read the instance's field, look up its
//! moves, write the new field, pop the head of a channel field, append codes to channel fields,
//! with one combination per network outcome. The results are exactly those of
//! [`Model::successors`] (the label-producing path that counterexamples use), in the same order,
//! so state ids, BFS parents and counterexamples do not depend on which path explored.
//!
//! Layout: every instance is one field holding its local state, either raw (state id, then one
//! bit per timer, then each variable as an offset into its domain) or, through a `Codec`, as
//! an index into the automaton's *local closure* (the local states it reaches under every
//! event and every message code: an over-approximation computed before the search); every
//! channel is one field of `capacity` slots, each a code of the channel's alphabet (the codes
//! its sender can emit), head in the low bits, 0 = empty. Fields never straddle a word. At least
//! one bit of the key is always zero, so no key is all ones: the visited table stores keys
//! inverted and the all-zero slot is empty.
//!
//! Symmetry reduction works on the keys too: [`Packed::canon`] sorts the members of each
//! symmetric group by a sort key and applies the permutation; [`Packed::canon_moved`] is the
//! shortcut for a step of one member; [`Packed::orbit_size`] gives the unreduced count.

mod closure;
mod layout;
mod moves;
mod symmetry;
#[cfg(test)]
mod tests;
mod values;

use std::collections::HashMap;

use crate::protocol::semantics::{Event, Instance, MAX_SYSTEM_MODULES, MAX_VARS, StateId, TimerId};

use super::VerifyError;
use super::error::{Internal, Limit};
use super::model::{Chan, MAX_CAP, MAX_CH, MAX_INST, Model, State, ValueSym, dom_values};

use closure::*;
use layout::*;
use moves::*;
use symmetry::*;
use values::*;

/// Largest key, in 64-bit words.
pub const MAX_WORDS: usize = 32;
/// Local state widths up to this many bits get a dense lookup table.
const DENSE_BITS: u32 = 16;
const NONE: u32 = u32::MAX;
/// `SendT::ch` of a send to a module that runs no instance.
const NO_RECEIVER: u8 = u8::MAX;
/// Maximum nondeterministic network outcomes of one step (as [`Model::successors`]).
const MAX_COMBOS: usize = 4096;

/// Packed layout and memoised transition tables of a [`Model`].
#[derive(Clone, Debug)]
pub struct Packed {
    /// Words per key.
    pub words: usize,
    /// Bits used by a key.
    pub bits: u32,
    inst: Vec<InstLayout>,
    codecs: Vec<Codec>,
    ch: Vec<Field>,
    /// Per channel: the contents encoding (alphabet size, offsets).
    chan_codecs: Vec<ChanCodec>,
    /// Per channel: bits of the field.
    chan_bits: Vec<u32>,
    /// Per channel: channel-local code → global code (index 0: empty).
    alpha: Vec<Vec<u16>>,
    /// Per channel: global code → channel-local code (0: never sent on this channel).
    to_local: Vec<Vec<u16>>,
    n_codes: usize,
    /// Channel capacity.
    cap: u32,
    /// Does any message code carry a module identity (needs remapping under symmetry)?
    peer_codes: bool,
    tables: Vec<InstTables>,
    /// Per instance: encodings of its peer-typed variables.
    peer_vars: Vec<Vec<VarEnc>>,
    /// Symmetric groups with their sort-key layouts.
    groups: Vec<GroupLayout>,
    moves: Vec<Move>,
    sends: Vec<SendT>,
    spont: Vec<u32>,
    /// Per automaton: transitions fired.
    pub fired: Vec<Vec<bool>>,
    evs: Vec<Event>,
    /// Value symmetry's rotation tables (`None`: off).
    values: Option<Box<Values>>,
}
