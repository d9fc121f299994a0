//! Symmetry reduction on packed keys: member sort keys, canonical forms, permutations and
//! orbit sizes.
//!
//! `canon`: canonical forms ([`Packed::canon`], [`Packed::canon_moved`]); `member`: the
//! members' sort keys and the permutations; `orbit`: orbit sizes; `group`: the groups'
//! sort-key layouts, built once per model; `lean`: the flat layouts of the common case.

mod canon;
mod group;
mod lean;
mod member;
mod orbit;

use super::*;

/// Words of a member sort key.
pub(super) const KEY_WORDS: usize = 4;

pub(super) const IDENTITY: [u8; MAX_INST] = {
    let mut p = [0u8; MAX_INST];
    let mut i = 0;
    while i < MAX_INST {
        p[i] = i as u8;
        i += 1;
    }
    p
};

/// Appends bit fields to a member sort key; what does not fit is folded into the last word.
#[derive(Default)]
pub(super) struct KeyWriter {
    pub(super) words: [u64; KEY_WORDS],
    pub(super) bit: u32,
}

impl KeyWriter {
    #[inline]
    pub(super) fn put(&mut self, v: u64, width: u32) {
        if width == 0 {
            return;
        }
        let w = (self.bit / 64) as usize;
        let b = self.bit % 64;
        if w >= KEY_WORDS {
            let x = &mut self.words[KEY_WORDS - 1];
            *x = (x.rotate_left(7) ^ v).wrapping_mul(0x9e37_79b9_7f4a_7c15);
        } else {
            self.words[w] |= v << b;
            if b + width > 64 && w + 1 < KEY_WORDS {
                self.words[w + 1] |= v >> (64 - b);
            }
        }
        self.bit += width;
    }
}

/// Keys up to this many words are copied on the stack by [`Packed::lean_apply`].
const LEAN_COPY: usize = 4;

/// Fields per member in a [`Lean`] layout (its local field and its channels).
pub(super) const LEAN_F: usize = 8;

/// A flat copy of a group's layout for the common case (the only group, exact, members without
/// peer variables, one-word sort keys): per member its local field and its channels to and from
/// outsiders as [`Field`]s, and where each goes in the sort key. Canonical forms through it are
/// those of the general path (`lean_and_general_paths_agree` in the unit tests).
#[derive(Clone, Debug)]
pub(super) struct Lean {
    pub(super) n: usize,
    pub(super) nf: usize,
    /// Member `k`'s field `t` at `k * LEAN_F + t`: `t = 0` the local field, then its channels.
    pub(super) fields: [Field; MAX_INST * LEAN_F],
    /// Position of field `t` in the sort key.
    pub(super) shift: [u32; LEAN_F],
    /// Position of the outsider-reference bits in the sort key.
    pub(super) ref_shift: u32,
    pub(super) refs: Vec<(usize, VarEnc)>,
    pub(super) position_of_module: [u8; MAX_SYSTEM_MODULES],
    pub(super) modules: [u8; MAX_INST],
    /// The one-word form, when the key is one word.
    pub(super) one: Option<LeanOne>,
}

/// The [`Lean`] layout of a one-word key as plain shifts and masks of that word, and the
/// outsiders' references to members as lookup tables over their field values: what the hot
/// paths ([`Packed::canon_lean`], [`Packed::canon_moved`]) use when the key is one word. The
/// results are those of the [`Lean`] functions (`one_word_and_lean_paths_agree`).
#[derive(Clone, Debug)]
pub(super) struct LeanOne {
    /// Member `k`'s field `t` at bit `shift[k][t]` of the word.
    pub(super) shift: [[u32; LEAN_F]; MAX_INST],
    /// Field `t`'s mask (the same for every member).
    pub(super) mask: [u64; LEAN_F],
    /// Per member: every bit of its fields.
    pub(super) member_bits: [u64; MAX_INST],
    /// As [`Lean::refs`], in the same order.
    pub(super) refs: Vec<LeanRef>,
    /// Member `k`'s field `t` is at `shift[0][t] + k · width[t]` for every `t` (the members'
    /// fields of one kind are consecutive): moving one member is then a shift of a block per
    /// kind ([`Packed::one_reinsert`]).
    pub(super) uniform: bool,
    /// Bits of field `t`.
    pub(super) width: [u32; LEAN_F],
}

/// One outsider variable that may name a member, for [`LeanOne`]: the outsider's field, and
/// per field value the member it names and the value renamed to each position.
#[derive(Clone, Debug)]
pub(super) struct LeanRef {
    pub(super) shift: u32,
    pub(super) mask: u64,
    /// Per field value: the position of the member it names (`u8::MAX`: none).
    pub(super) pos: Vec<u8>,
    /// Per field value `v` and position `p`, at `v * n + p`: the value naming the member at `p`
    /// instead.
    pub(super) to: Vec<u64>,
}

/// Largest outsider field (bits) that [`LeanRef`] tabulates.
const LEAN_REF_BITS: u32 = 12;

/// Sort-key layout of one member of a symmetric group.
#[derive(Clone, Debug)]
pub(super) struct MemberLayout {
    /// Local-field bits kept as they are (all but the peer variables).
    pub(super) local_keep: u64,
    /// Its peer variables.
    pub(super) peer_vars: Vec<VarEnc>,
    /// Outsider peer variables that may name it: (outsider instance, variable, encoding of
    /// this member's module).
    pub(super) refs: Vec<(usize, VarEnc, u64)>,
    /// Its channels to, then from, outsiders.
    pub(super) chans: Vec<u8>,
}

/// A symmetric group and the sort-key layout of its members.
#[derive(Clone, Debug)]
pub(super) struct GroupLayout {
    pub(super) members: Vec<u8>,
    /// Bit `m` set when module `m` is a member.
    pub(super) module_mask: u32,
    /// Bits of a member sort key.
    pub(super) key_bits: u32,
    /// Sort on raw local states (members have peer variables to mask) rather than field
    /// values.
    pub(super) local_raw: bool,
    /// Do members have channels between them (not part of the sort key)?
    pub(super) intra: bool,
    /// Does the sort key describe a member completely (no channels between members, no peer
    /// variables in members, no payload naming a module, no folding)? Then members with
    /// equal keys are interchangeable: swapping them fixes the state.
    pub(super) exact: bool,
    /// Per instance: its position in `members` (`u8::MAX`: not a member).
    pub(super) position: [u8; MAX_INST],
    /// Per module: its position in `members` (`u8::MAX`: not a member).
    pub(super) position_of_module: [u8; MAX_SYSTEM_MODULES],
    /// Module of each member.
    pub(super) modules: Vec<u8>,
    /// [`Packed::apply_perm_group`] applies (the only group, exact, no peer payloads).
    pub(super) fast_perm: bool,
    /// Outsider peer variables that may name a member: (outsider instance, variable).
    pub(super) refs: Vec<(usize, VarEnc)>,
    pub(super) local_width: u32,
    pub(super) layout: Vec<MemberLayout>,
    /// The flat layout, when it applies.
    pub(super) lean: Option<Lean>,
}
