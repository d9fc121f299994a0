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
//! one bit of the key is always zero, so the all-ones key is free to mark an empty table slot.
//!
//! Symmetry reduction works on the keys too: [`Packed::canon`] sorts the members of each
//! symmetric group by a sort key and applies the permutation; [`Packed::canon_moved`] is the
//! shortcut for a step of one member; [`Packed::orbit_size`] gives the unreduced count.

use std::collections::HashMap;

use crate::protocol::semantics::{Event, Instance, MAX_MODULES, MAX_VARS};

use super::VerifyError;
use super::model::{Chan, MAX_CAP, MAX_CH, MAX_INST, Model, St, dom_values};

/// Largest key, in 64-bit words.
pub const MAX_WORDS: usize = 32;
/// Local state widths up to this many bits get a dense lookup table.
const DENSE_BITS: u32 = 16;
const NONE: u32 = u32::MAX;
/// `SendT::ch` of a send to a module that runs no instance.
const NO_RECEIVER: u8 = u8::MAX;
/// Maximum nondeterministic network outcomes of one step (as [`Model::successors`]).
const MAX_COMBOS: usize = 4096;

/// A bit field of a packed key.
#[derive(Clone, Copy, Debug, Default)]
struct Field {
    word: u16,
    shift: u8,
    mask: u64,
}

impl Field {
    #[inline]
    fn get(self, k: &[u64]) -> u64 {
        (k[self.word as usize] >> self.shift) & self.mask
    }

    #[inline]
    fn set(self, k: &mut [u64], v: u64) {
        let w = &mut k[self.word as usize];
        *w = (*w & !(self.mask << self.shift)) | (v << self.shift);
    }
}

/// Bits needed for values `0..n`.
fn bits_for(n: u64) -> u32 {
    if n <= 1 {
        0
    } else {
        64 - (n - 1).leading_zeros()
    }
}

/// One variable inside an instance's local field.
#[derive(Clone, Copy, Debug, Default)]
struct VarEnc {
    shift: u8,
    mask: u64,
    lo: i16,
}

/// An instance's local field and its sub-layout. The *raw* local state is bit-structured
/// (state, timers, variables); the field holds it as is, or, with a [`Codec`], its index in the
/// set of local states the automaton can reach at all.
#[derive(Clone, Debug)]
struct InstLayout {
    field: Field,
    /// Bits of the raw local state.
    width: u32,
    /// Bits of the field.
    fw: u32,
    /// Index into `Packed::codecs`.
    codec: Option<usize>,
    smask: u64,
    sbits: u8,
    tmask: u64,
    vars: Vec<VarEnc>,
}

/// Raw local state ↔ dense index, over the local states an automaton can reach with any
/// input: every spontaneous event and every message code from every inbound channel, from
/// its initial state (an over-approximation of what it reaches in any system).
#[derive(Clone, Debug)]
struct Codec {
    raw_to_id: Vec<u32>,
    id_to_raw: Vec<u64>,
}

/// The contents of a channel as one number: a queue of `l` codes `c_0 … c_{l-1}` (head first,
/// each in `1..=a`) is `off[l] + Σ (c_k − 1)·a^k`, with `off[l] = Σ_{j<l} a^j`, so that the
/// `Σ_{l≤cap} a^l` possible contents take as few bits as they can (7 bits for two slots of 10
/// codes, where two 4-bit slots take 8). With capacity 1 the number is the code itself.
#[derive(Clone, Copy, Debug)]
struct ChanCodec {
    a: u64,
    cap: u32,
    off: [u64; MAX_CAP + 2],
    pow: [u64; MAX_CAP + 1],
    /// Bits of the field.
    bits: u32,
}

impl ChanCodec {
    fn new(a: u64, cap: usize) -> ChanCodec {
        let a = a.max(1);
        let mut off = [0u64; MAX_CAP + 2];
        let mut pow = [1u64; MAX_CAP + 1];
        for l in 1..=cap + 1 {
            off[l] = off[l - 1].saturating_add(pow[l - 1]);
            if l <= cap {
                pow[l] = pow[l - 1].saturating_mul(a);
            }
        }
        let bits = if off[cap + 1] == u64::MAX {
            65
        } else {
            bits_for(off[cap + 1]).max(1)
        };
        ChanCodec {
            a,
            cap: cap as u32,
            off,
            pow,
            bits,
        }
    }

    /// Number of queued codes.
    #[inline]
    fn len(&self, v: u64) -> u32 {
        if self.cap == 1 {
            return u32::from(v != 0);
        }
        let mut l = 0;
        while l < self.cap && v >= self.off[l as usize + 1] {
            l += 1;
        }
        l
    }

    /// (head code, rest) of a non-empty queue.
    #[inline]
    fn pop(&self, v: u64) -> (u64, u64) {
        if self.cap == 1 {
            return (v, 0);
        }
        let l = self.len(v) as usize;
        let x = v - self.off[l];
        (x % self.a + 1, self.off[l - 1] + x / self.a)
    }

    /// Append `code` to a queue that is not full.
    #[inline]
    fn push(&self, v: u64, code: u64) -> u64 {
        if self.cap == 1 {
            return code;
        }
        let l = self.len(v) as usize;
        self.off[l + 1] + (v - self.off[l]) + (code - 1) * self.pow[l]
    }
}

/// Most local states a [`Codec`] enumerates.
const MAX_CODEC: usize = 1 << 16;
/// Widest raw local state a [`Codec`] maps densely.
const CODEC_RAW_BITS: u32 = 20;

/// What one step does, memoised per (instance, local state, event).
#[derive(Clone, Copy, Debug)]
struct Move {
    /// Next local state (field value).
    next: u64,
    /// Transition fired (`u16::MAX`: ignored).
    transition: u16,
    /// Sends: `sends[start..start + n]`.
    send_start: u32,
    nsend: u8,
}

/// A resolved send: channel (or [`NO_RECEIVER`]) and message code (channel-local).
#[derive(Clone, Copy, Debug)]
struct SendT {
    ch: u8,
    code: u16,
}

/// Memoised moves of one local state.
#[derive(Clone, Copy, Debug)]
struct Entry {
    spont_start: u32,
    spont_len: u16,
    /// Base index into `InstTables::recv` (`n_inbound * n_codes` slots).
    recv_base: u32,
}

#[derive(Clone, Debug, Default)]
struct InstTables {
    /// Local state → entry (dense, when the local field is narrow).
    dense: Vec<u32>,
    /// Local state → entry (wide local fields).
    sparse: HashMap<u64, u32>,
    entries: Vec<Entry>,
    /// Per entry, inbound channel and code: move index (`NONE`: not computed yet).
    recv: Vec<u32>,
}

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
    cc: Vec<ChanCodec>,
    /// Per channel: bits of the field.
    chw: Vec<u32>,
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
}

impl Packed {
    /// Lay out the keys of `m`.
    pub fn new(m: &Model) -> Result<Packed, VerifyError> {
        let nm = m.sys.modules.len();
        let mut inst = vec![];
        for i in 0..m.n_inst {
            let a = m.sys.automaton(i);
            let sbits = bits_for(a.states.len() as u64);
            let tbits = a.timers.len() as u32;
            let mut w = sbits + tbits;
            let mut vars = vec![];
            for v in &a.vars {
                let (lo, cnt, _) = dom_values(&v.dom, nm);
                let vb = bits_for(cnt as u64);
                vars.push(VarEnc {
                    shift: w as u8,
                    mask: (1u64 << vb) - 1,
                    lo: lo as i16,
                });
                w += vb;
            }
            if w > 64 {
                return Err(VerifyError::Limit(format!(
                    "automaton `{}` needs {w} bits of local state; the checker handles 64",
                    a.name
                )));
            }
            inst.push(InstLayout {
                field: Field::default(),
                width: w,
                fw: w,
                codec: None,
                smask: (1u64 << sbits) - 1,
                sbits: sbits as u8,
                tmask: (1u64 << tbits) - 1,
                vars,
            });
        }
        let n_codes = m.decode.len();
        let (codecs, alpha_sets) = closures(m, &mut inst);
        // Channel alphabets, shared by the channels between the same two automata (a
        // symmetry permutation moves channel contents between them); all codes when a payload
        // names a module (remapping may produce any of them).
        let peer_codes = m.msg_codes.iter().any(|c| c.3);
        let mut alpha = vec![];
        let mut to_local = vec![];
        let mut cc: Vec<ChanCodec> = vec![];
        for set in &alpha_sets {
            let mut codes: Vec<u16> = if peer_codes {
                (1..n_codes as u16).collect()
            } else {
                set.iter().copied().collect()
            };
            codes.insert(0, 0);
            let mut back = vec![0u16; n_codes];
            for (k, &g) in codes.iter().enumerate() {
                back[g as usize] = k as u16;
            }
            cc.push(ChanCodec::new(codes.len() as u64 - 1, m.net.capacity));
            alpha.push(codes);
            to_local.push(back);
        }
        // Fields never straddle a word.
        let mut word = 0usize;
        let mut bit = 0u32;
        let mut used = 0u32;
        let mut place = |width: u32| -> Field {
            if bit + width > 64 {
                word += 1;
                bit = 0;
            }
            let f = Field {
                word: word as u16,
                shift: bit as u8,
                mask: if width == 64 {
                    u64::MAX
                } else {
                    (1u64 << width) - 1
                },
            };
            bit += width;
            used += width;
            f
        };
        for l in inst.iter_mut() {
            l.field = place(l.fw);
        }
        let cap = m.net.capacity as u32;
        let mut ch = vec![];
        let mut chw = vec![];
        for (c, q) in cc.iter().enumerate() {
            let w = q.bits;
            if w > 64 {
                return Err(VerifyError::Limit(format!(
                    "{} message codes x capacity {cap} do not fit a 64-bit channel field",
                    alpha[c].len() - 1
                )));
            }
            chw.push(w);
            ch.push(place(w));
        }
        let mut words = word + usize::from(bit > 0);
        if words == 0 || used == 64 * words as u32 {
            words += 1; // keep one bit zero: the all-ones key marks empty table slots
        }
        if words > MAX_WORDS {
            return Err(VerifyError::Limit(format!(
                "a state needs {words} words of 64 bits; the checker handles {MAX_WORDS}"
            )));
        }
        let tables = inst
            .iter()
            .map(|l| InstTables {
                dense: if l.fw <= DENSE_BITS {
                    vec![NONE; 1 << l.fw]
                } else {
                    vec![]
                },
                ..InstTables::default()
            })
            .collect();
        let mut p = Packed {
            words,
            bits: used,
            inst,
            codecs,
            ch,
            cc,
            chw,
            alpha,
            to_local,
            n_codes,
            cap,
            peer_codes,
            tables,
            peer_vars: vec![],
            groups: vec![],
            moves: vec![],
            sends: vec![],
            spont: vec![],
            fired: m
                .sys
                .automata
                .iter()
                .map(|a| vec![false; a.transitions.len()])
                .collect(),
            evs: Vec::with_capacity(32),
        };
        p.group_layouts(m);
        Ok(p)
    }

    /// One line per instance and channel: its bits and what sets them.
    pub fn describe(&self, m: &Model) -> Vec<String> {
        let name = |i: usize| m.sys.modules[m.sys.instances[i].module as usize].clone();
        let mut out = vec![];
        for (i, l) in self.inst.iter().enumerate() {
            out.push(match l.codec {
                Some(c) => format!(
                    "{} {} bits ({} local states of {} raw bits)",
                    name(i),
                    l.fw,
                    self.codecs[c].id_to_raw.len(),
                    l.width
                ),
                None => format!("{} {} bits", name(i), l.fw),
            });
        }
        for (c, &(f, t)) in m.chans.iter().enumerate() {
            out.push(format!(
                "{}->{} {} bits ({} codes, capacity {})",
                name(f as usize),
                name(t as usize),
                self.chw[c],
                self.alpha[c].len() - 1,
                self.cap
            ));
        }
        out
    }

    fn encode_local(&self, i: usize, x: &Instance) -> Result<u64, VerifyError> {
        raw_encode(&self.inst[i], x).ok_or_else(|| {
            VerifyError::Internal(format!(
                "instance {i}: local state {x:?} outside its variables' domains"
            ))
        })
    }

    #[inline]
    fn decode_local(&self, i: usize, v: u64) -> Instance {
        raw_decode(&self.inst[i], v)
    }

    /// Raw local state of a field value.
    #[inline]
    fn raw_of(&self, i: usize, fv: u64) -> u64 {
        match self.inst[i].codec {
            Some(c) => self.codecs[c].id_to_raw[fv as usize],
            None => fv,
        }
    }

    /// Field value of a raw local state (`None`: outside the codec's set).
    #[inline]
    fn fv_of(&self, i: usize, raw: u64) -> Option<u64> {
        match self.inst[i].codec {
            Some(c) => match self.codecs[c].raw_to_id.get(raw as usize) {
                Some(&id) if id != NONE => Some(id as u64),
                _ => None,
            },
            None => Some(raw),
        }
    }

    /// Field value of a local state.
    fn field_value(&self, i: usize, x: &Instance) -> Result<u64, VerifyError> {
        let raw = self.encode_local(i, x)?;
        self.fv_of(i, raw).ok_or_else(|| {
            VerifyError::Internal(format!(
                "instance {i}: local state {x:?} outside the automaton's local closure"
            ))
        })
    }

    /// Pack `s` into `key` (`words` words).
    pub fn encode(&self, m: &Model, s: &St, key: &mut [u64]) -> Result<(), VerifyError> {
        key.fill(0);
        for i in 0..m.n_inst {
            let v = self.field_value(i, &s.inst[i])?;
            self.inst[i].field.set(key, v);
        }
        for (c, f) in self.ch.iter().enumerate() {
            let q = &s.ch[c];
            let mut v = 0u64;
            for &code in &q.items[..q.len as usize] {
                let local = self.to_local[c].get(code as usize).copied().unwrap_or(0);
                if local == 0 {
                    return Err(VerifyError::Internal(format!(
                        "message code {code} never sent on channel {c}"
                    )));
                }
                v = self.cc[c].push(v, local as u64);
            }
            f.set(key, v);
        }
        Ok(())
    }

    /// Unpack `key` into `s` (unused instance and channel slots are left as they are).
    pub fn decode(&self, m: &Model, key: &[u64], s: &mut St) {
        for i in 0..m.n_inst {
            s.inst[i] = self.decode_local(i, self.raw_of(i, self.inst[i].field.get(key)));
        }
        for (c, f) in self.ch.iter().enumerate() {
            s.ch[c] = self.decode_chan(c, f.get(key));
        }
    }

    #[inline]
    fn decode_chan(&self, c: usize, mut v: u64) -> Chan {
        let mut q = Chan::default();
        while v != 0 && (q.len as usize) < MAX_CAP {
            let (head, rest) = self.cc[c].pop(v);
            q.items[q.len as usize] = self.alpha[c][head as usize];
            q.len += 1;
            v = rest;
        }
        q
    }

    /// The memoised entry of instance `i` in local state `loc`.
    fn entry(&mut self, m: &Model, i: usize, loc: u64) -> Result<Entry, VerifyError> {
        let t = &self.tables[i];
        let known = if t.dense.is_empty() {
            t.sparse.get(&loc).copied().unwrap_or(NONE)
        } else {
            t.dense[loc as usize]
        };
        if known != NONE {
            return Ok(t.entries[known as usize]);
        }
        let inst = self.decode_local(i, self.raw_of(i, loc));
        let a = m.sys.automaton(i);
        self.evs.clear();
        a.spontaneous_events(&inst, &mut self.evs);
        let spont_start = self.spont.len() as u32;
        let evs = std::mem::take(&mut self.evs);
        for ev in &evs {
            let step = m.sys.fire(i, &inst, ev);
            if step.transition.is_none() && step.next == inst {
                continue;
            }
            let mv = self.make_move(m, i, step.transition, &step.next, &step.outputs)?;
            self.spont.push(mv);
        }
        self.evs = evs;
        let spont_len = (self.spont.len() as u32 - spont_start) as u16;
        let t = &mut self.tables[i];
        let n_in = m.inbound[i].len();
        let e = Entry {
            spont_start,
            spont_len,
            recv_base: t.recv.len() as u32,
        };
        t.recv
            .extend(std::iter::repeat_n(NONE, n_in * self.n_codes));
        let id = t.entries.len() as u32;
        t.entries.push(e);
        if t.dense.is_empty() {
            t.sparse.insert(loc, id);
        } else {
            t.dense[loc as usize] = id;
        }
        Ok(e)
    }

    /// The memoised move of instance `i` (entry `e`, local state `loc`) receiving `code` on
    /// its `k`-th inbound channel.
    fn recv_move(
        &mut self,
        m: &Model,
        i: usize,
        e: Entry,
        loc: u64,
        k: usize,
        code: u16,
    ) -> Result<u32, VerifyError> {
        let slot = e.recv_base as usize + k * self.n_codes + code as usize;
        let known = self.tables[i].recv[slot];
        if known != NONE {
            return Ok(known);
        }
        let c = m.inbound[i][k];
        let from = m.sys.instances[m.chans[c as usize].0 as usize].module;
        let mv = match m.sys.receive_event(i, from, m.wire(code)) {
            None => {
                let inst = self.decode_local(i, self.raw_of(i, loc));
                self.make_move(m, i, None, &inst, &Default::default())?
            }
            Some(ev) => {
                let inst = self.decode_local(i, self.raw_of(i, loc));
                let step = m.sys.fire(i, &inst, &ev);
                self.make_move(m, i, step.transition, &step.next, &step.outputs)?
            }
        };
        self.tables[i].recv[slot] = mv;
        Ok(mv)
    }

    fn make_move(
        &mut self,
        m: &Model,
        i: usize,
        transition: Option<u16>,
        next: &Instance,
        outputs: &crate::protocol::semantics::Outputs,
    ) -> Result<u32, VerifyError> {
        let send_start = self.sends.len() as u32;
        let (to_local, sends) = (&self.to_local, &mut self.sends);
        m.for_each_send(i, outputs, |to, code| {
            let ch = m.channel_to(i, to)?.unwrap_or(NO_RECEIVER);
            let code = if ch == NO_RECEIVER {
                code
            } else {
                match to_local[ch as usize].get(code as usize) {
                    Some(&l) if l != 0 => l,
                    _ => {
                        return Err(VerifyError::Internal(format!(
                            "message code {code} outside the alphabet of channel {ch}"
                        )));
                    }
                }
            };
            sends.push(SendT { ch, code });
            Ok(())
        })?;
        let mv = Move {
            next: self.field_value(i, next)?,
            transition: transition.unwrap_or(u16::MAX),
            send_start,
            nsend: (self.sends.len() as u32 - send_start) as u8,
        };
        self.moves.push(mv);
        Ok(self.moves.len() as u32 - 1)
    }

    /// Successors of `key`, in the order of [`Model::successors`]; `out` receives each one
    /// (network outcomes included). Marks fired transitions in [`Packed::fired`].
    pub fn successors<const W: usize>(
        &mut self,
        m: &Model,
        key: &[u64; W],
        out: &mut Vec<([u64; W], u8)>,
    ) -> Result<(), VerifyError> {
        for i in 0..m.n_inst {
            let f = self.inst[i].field;
            let loc = f.get(key);
            let e = self.entry(m, i, loc)?;
            let aut = m.sys.instances[i].automaton;
            for s in 0..e.spont_len as usize {
                let mv = self.moves[self.spont[e.spont_start as usize + s] as usize];
                let mut k1 = *key;
                f.set(&mut k1, mv.next);
                self.emit(m, i, aut, &k1, &mv, out)?;
            }
            for k in 0..m.inbound[i].len() {
                let c = m.inbound[i][k] as usize;
                let cf = self.ch[c];
                let v = cf.get(key);
                if v == 0 {
                    continue;
                }
                let (head, rest) = self.cc[c].pop(v);
                let code = self.alpha[c][head as usize];
                let mut k1 = *key;
                cf.set(&mut k1, rest);
                let mi = self.recv_move(m, i, e, loc, k, code)?;
                let mv = self.moves[mi as usize];
                f.set(&mut k1, mv.next);
                self.emit(m, i, aut, &k1, &mv, out)?;
            }
        }
        Ok(())
    }

    #[inline]
    fn emit<const W: usize>(
        &mut self,
        m: &Model,
        inst: usize,
        aut: usize,
        k1: &[u64; W],
        mv: &Move,
        out: &mut Vec<([u64; W], u8)>,
    ) -> Result<(), VerifyError> {
        if mv.transition != u16::MAX {
            self.fired[aut][mv.transition as usize] = true;
        }
        let n = mv.nsend as usize;
        if n == 0 {
            out.push((*k1, inst as u8));
            return Ok(());
        }
        // Outcome digits: 0 queued, then lost (lossy), then duplicated (duplicating).
        let lost = if m.net.lossy { 1 } else { usize::MAX };
        let dup = match (m.net.lossy, m.net.duplicating) {
            (_, false) => usize::MAX,
            (true, true) => 2,
            (false, true) => 1,
        };
        let r = 1 + usize::from(m.net.lossy) + usize::from(m.net.duplicating);
        let combos = r.saturating_pow(n as u32);
        if combos > MAX_COMBOS {
            return Err(VerifyError::Limit(format!(
                "a step has {combos} network outcomes (at most {MAX_COMBOS})"
            )));
        }
        let cap = m.net.capacity as u32;
        let sends = &self.sends[mv.send_start as usize..mv.send_start as usize + n];
        for combo in 0..combos {
            let mut k2 = *k1;
            let mut c = combo;
            for s in sends {
                let choice = c % r;
                c /= r;
                if s.ch == NO_RECEIVER || choice == lost {
                    continue;
                }
                let f = self.ch[s.ch as usize];
                let mut v = f.get(&k2);
                let q = &self.cc[s.ch as usize];
                let len = q.len(v);
                if len >= cap {
                    continue; // overflow: dropped
                }
                let code = s.code as u64;
                v = q.push(v, code);
                if choice == dup && len + 2 <= cap {
                    v = q.push(v, code);
                }
                f.set(&mut k2, v);
            }
            out.push((k2, inst as u8));
        }
        Ok(())
    }

    /// Replace `key` by its canonical representative under the symmetric groups (identity
    /// without them): the members of each group sorted by their sort key, then
    /// the permutation applied to instance fields, channels and module identities.
    #[inline]
    pub fn canon(&self, m: &Model, key: &mut [u64]) {
        if self.groups.is_empty() {
            return;
        }
        let mut perm = IDENTITY;
        let mut moved = false;
        for g in &self.groups {
            let n = g.members.len();
            if g.key_bits <= 56 {
                // One word per member: key << 8 | position, sorted as plain integers.
                let mut keyed = self.member_keys1(g, key);
                for (k, kk) in keyed[..n].iter_mut().enumerate() {
                    *kk = *kk << 8 | k as u64;
                }
                for i in 1..n {
                    let mut j = i;
                    while j > 0 && keyed[j - 1] > keyed[j] {
                        keyed.swap(j - 1, j);
                        j -= 1;
                    }
                }
                for (p, &kk) in keyed[..n].iter().enumerate() {
                    let old = g.members[(kk & 0xff) as usize];
                    perm[g.members[p] as usize] = old;
                    moved |= g.members[p] != old;
                }
                continue;
            }
            let mut keyed = [([0u64; KEY_WORDS], 0u8); MAX_INST];
            for (k, &x) in g.members.iter().enumerate() {
                keyed[k] = (self.member_key(g, k, key), x);
            }
            for i in 1..n {
                let mut j = i;
                while j > 0 && keyed[j - 1].0 > keyed[j].0 {
                    keyed.swap(j - 1, j);
                    j -= 1;
                }
            }
            for (p, &(_, old)) in keyed[..n].iter().enumerate() {
                perm[g.members[p] as usize] = old;
                moved |= g.members[p] != old;
            }
        }
        if moved {
            self.apply_perm(m, key, &perm);
        }
    }

    /// Context for [`Packed::canon_moved`]: the sort keys of the members of a canonical state,
    /// when the fast path applies (one symmetric group, one-word keys, no channels between
    /// members).
    pub fn moved_context(&self, key: &[u64]) -> Option<[u64; MAX_INST]> {
        let [g] = self.groups.as_slice() else {
            return None;
        };
        if g.key_bits > 56 || g.intra {
            return None;
        }
        Some(self.member_keys1(g, key))
    }

    /// [`Packed::canon`] of a successor of a canonical state whose member keys are `ctx`, made
    /// by a step of instance `mover`. A step of a member changes only its own sort key (its
    /// local field and its channels to and from outsiders; nobody else's variables), so if
    /// that key still sits between its neighbours' the state is already canonical; otherwise,
    /// and for steps of outsiders, the full canonicalisation runs.
    #[inline]
    pub fn canon_moved(
        &self,
        m: &Model,
        key: &mut [u64],
        ctx: Option<&[u64; MAX_INST]>,
        mover: u8,
    ) {
        if let (Some(pk), [g]) = (ctx, self.groups.as_slice()) {
            let p = g.position[mover as usize];
            if p != u8::MAX {
                let p = p as usize;
                let nk = self.member_key1(g, p, key);
                if (p == 0 || pk[p - 1] <= nk) && (p + 1 == g.members.len() || nk <= pk[p + 1]) {
                    return;
                }
                // Out of order: the others stay sorted, the mover goes where (key, position)
                // puts it, exactly as the full sort would.
                let n = g.members.len();
                let q = (0..n).filter(|&j| j != p && (pk[j], j) < (nk, p)).count();
                let mut perm = IDENTITY;
                let mut others = (0..n).filter(|&j| j != p);
                for slot in 0..n {
                    let old = if slot == q {
                        p
                    } else {
                        others.next().unwrap_or(p)
                    };
                    perm[g.members[slot] as usize] = g.members[old];
                }
                self.apply_perm(m, key, &perm);
                return;
            }
        }
        self.canon(m, key);
    }

    /// Sort key of the `k`-th member of group `g`: its local field (peer variables that name
    /// a member of the group replaced by a marker), which outsiders' peer variables name it,
    /// and its channels to and from outsiders, bit-packed into [`KEY_WORDS`] words (beyond,
    /// folded by hashing). Two members with equal keys are interchangeable unless a message
    /// payload names a member (see `docs/model-checking.md`).
    #[inline]
    fn member_key(&self, g: &GroupLayout, k: usize, key: &[u64]) -> [u64; KEY_WORDS] {
        let ml = &g.layout[k];
        let mut w = KeyWriter::default();
        let loc = self.member_local(g, k, key);
        w.put(loc & ml.local_keep, g.local_width);
        for e in &ml.peer_vars {
            let enc = (loc >> e.shift) & e.mask;
            let val = enc as i16 + e.lo;
            let bits = 64 - e.mask.leading_zeros() + 1;
            if val >= 0 && g.module_mask & (1 << val) != 0 {
                w.put(1 << (bits - 1), bits);
            } else {
                w.put(enc, bits);
            }
        }
        for &(o, e, expect) in &ml.refs {
            let enc = (self.raw_of(o, self.inst[o].field.get(key)) >> e.shift) & e.mask;
            w.put(u64::from(enc == expect), 1);
        }
        for &c in &ml.chans {
            w.put(self.ch[c as usize].get(key), self.chw[c as usize]);
        }
        w.words
    }

    /// The local part of member `k`'s sort key: its field value, or its raw local state when
    /// peer variables must be masked.
    #[inline]
    fn member_local(&self, g: &GroupLayout, k: usize, key: &[u64]) -> u64 {
        let x = g.members[k] as usize;
        let fv = self.inst[x].field.get(key);
        if g.local_raw { self.raw_of(x, fv) } else { fv }
    }

    /// [`Packed::member_key`] when it fits one word (`key_bits` ≤ 64), without the writer.
    #[inline]
    fn member_key1(&self, g: &GroupLayout, k: usize, key: &[u64]) -> u64 {
        let mut refbits = 0u64;
        for (r, &(o, e, expect)) in g.layout[k].refs.iter().enumerate() {
            let enc = (self.raw_of(o, self.inst[o].field.get(key)) >> e.shift) & e.mask;
            refbits |= u64::from(enc == expect) << r;
        }
        self.member_key1_with(g, k, key, refbits)
    }

    /// [`Packed::member_key1`] of every member at once (the outsiders' references read once).
    #[inline]
    fn member_keys1(&self, g: &GroupLayout, key: &[u64]) -> [u64; MAX_INST] {
        let mut refbits = [0u64; MAX_INST];
        for (r, &(o, e)) in g.refs.iter().enumerate() {
            let enc = (self.raw_of(o, self.inst[o].field.get(key)) >> e.shift) & e.mask;
            let val = enc as i16 + e.lo;
            if val >= 0 {
                let p = g.position_of_module[val as usize];
                if p != u8::MAX {
                    refbits[p as usize] |= 1 << r;
                }
            }
        }
        let mut out = [0u64; MAX_INST];
        for (k, x) in out[..g.members.len()].iter_mut().enumerate() {
            *x = self.member_key1_with(g, k, key, refbits[k]);
        }
        out
    }

    #[inline]
    fn member_key1_with(&self, g: &GroupLayout, k: usize, key: &[u64], refbits: u64) -> u64 {
        let ml = &g.layout[k];
        let loc = self.member_local(g, k, key);
        let mut v = loc & ml.local_keep;
        let mut b = g.local_width;
        for e in &ml.peer_vars {
            let enc = (loc >> e.shift) & e.mask;
            let val = enc as i16 + e.lo;
            let bits = 65 - e.mask.leading_zeros();
            let piece = if val >= 0 && g.module_mask & (1 << val) != 0 {
                1 << (bits - 1)
            } else {
                enc
            };
            v |= piece << b;
            b += bits;
        }
        v |= refbits << b;
        b += ml.refs.len() as u32;
        for &c in &ml.chans {
            v |= self.ch[c as usize].get(key) << b;
            b += self.chw[c as usize];
        }
        v
    }

    /// Apply an instance permutation (`perm[new] = old`, within symmetric groups) to `key`:
    /// instance fields move, channel fields move with their endpoints, and every value that
    /// holds a module identity (peer variables, peer-typed payloads) is remapped.
    fn apply_perm(&self, m: &Model, key: &mut [u64], perm: &[u8; MAX_INST]) {
        match self.groups.as_slice() {
            [g] if g.fast_perm => self.apply_perm_group(g, key, perm),
            _ => self.apply_perm_general(m, key, perm),
        }
    }

    /// [`Packed::apply_perm`] for any groups.
    fn apply_perm_general(&self, m: &Model, key: &mut [u64], perm: &[u8; MAX_INST]) {
        let mut map = [0u8; MAX_MODULES]; // old module -> new module
        for (k, x) in map.iter_mut().enumerate() {
            *x = k as u8;
        }
        let mut inv = [0u8; MAX_INST]; // old instance -> new instance
        let mut loc = [0u64; MAX_INST];
        for (new, &old) in perm[..m.n_inst].iter().enumerate() {
            inv[old as usize] = new as u8;
            map[m.sys.instances[old as usize].module as usize] = m.sys.instances[new].module;
            loc[new] = self.inst[old as usize].field.get(key);
        }
        for (new, &fv) in loc[..m.n_inst].iter().enumerate() {
            let mut out = fv;
            if !self.peer_vars[new].is_empty() {
                let mut v = self.raw_of(new, fv);
                for e in &self.peer_vars[new] {
                    let enc = (v >> e.shift) & e.mask;
                    let val = enc as i16 + e.lo;
                    if val >= 0 && (val as usize) < MAX_MODULES {
                        let enc2 = ((map[val as usize] as i16 - e.lo) as u64) & e.mask;
                        v = (v & !(e.mask << e.shift)) | (enc2 << e.shift);
                    }
                }
                // The codec's set is closed under the groups' swaps, so the image is in it.
                out = self.fv_of(new, v).unwrap_or(fv);
            }
            self.inst[new].field.set(key, out);
        }
        let mut chv = [0u64; MAX_CH];
        for (c, f) in self.ch.iter().enumerate() {
            chv[c] = f.get(key);
        }
        for (c, &(from, to)) in m.chans.iter().enumerate() {
            let nc = m.chan_idx[inv[from as usize] as usize][inv[to as usize] as usize];
            if nc == u8::MAX {
                continue;
            }
            let mut v = chv[c];
            if self.peer_codes && v != 0 {
                let mut r = 0u64;
                while v != 0 {
                    let (head, rest) = self.cc[c].pop(v);
                    let g = self.alpha[c][head as usize];
                    let code = self.to_local[nc as usize][m.remap_code(g, &map) as usize];
                    r = self.cc[nc as usize].push(r, code as u64);
                    v = rest;
                }
                v = r;
            }
            self.ch[nc as usize].set(key, v);
        }
    }

    /// [`Packed::apply_perm`] for one exact group whose members have no peer variables, no
    /// channels between them and no payload naming a module: the members' fields and their
    /// channels to and from outsiders move as they are (every member has the same outsiders,
    /// in the same order), and only the outsiders' peer variables that name a member change.
    fn apply_perm_group(&self, g: &GroupLayout, key: &mut [u64], perm: &[u8; MAX_INST]) {
        let n = g.members.len();
        let nch = g.layout[0].chans.len(); // the same for every member
        let mut loc = [0u64; MAX_INST];
        let mut chv = [0u64; MAX_CH]; // member k's channels at k * nch (distinct channels)
        for k in 0..n {
            loc[k] = self.inst[g.members[k] as usize].field.get(key);
            for (t, &c) in g.layout[k].chans.iter().enumerate() {
                chv[k * nch + t] = self.ch[c as usize].get(key);
            }
        }
        let mut to_slot = [0u8; MAX_INST]; // old position -> new position
        for slot in 0..n {
            let old = g.position[perm[g.members[slot] as usize] as usize] as usize;
            to_slot[old] = slot as u8;
            self.inst[g.members[slot] as usize].field.set(key, loc[old]);
            for (t, &c) in g.layout[slot].chans.iter().enumerate() {
                self.ch[c as usize].set(key, chv[old * nch + t]);
            }
        }
        for &(o, e) in &g.refs {
            let f = self.inst[o].field;
            let fv = f.get(key);
            let raw = self.raw_of(o, fv);
            let val = ((raw >> e.shift) & e.mask) as i16 + e.lo;
            if val < 0 {
                continue;
            }
            let old = g.position_of_module[val as usize];
            if old == u8::MAX {
                continue;
            }
            let new_module = g.modules[to_slot[old as usize] as usize] as i16;
            let enc = ((new_module - e.lo) as u64) & e.mask;
            let raw2 = (raw & !(e.mask << e.shift)) | (enc << e.shift);
            // The codec's set is closed under the group's swaps, so the image is in it.
            f.set(key, self.fv_of(o, raw2).unwrap_or(fv));
        }
    }

    /// Number of distinct states in the orbit of `key` under the symmetric groups: the group
    /// order divided by the order of the stabiliser.
    ///
    /// A permutation that fixes the state maps each member to one with the same sort key, so
    /// the stabiliser lives inside the classes of equal keys; when every adjacent
    /// transposition inside every class fixes the state, it is the full product of the
    /// classes' symmetric groups. Otherwise the permutations are enumerated (`None` beyond
    /// 5040).
    pub fn orbit_size(&self, m: &Model, key: &[u64]) -> Option<u64> {
        let mut order: u64 = 1;
        let mut stab: u64 = 1;
        let mut t = [0u64; MAX_WORDS];
        let t = &mut t[..key.len()];
        for g in &self.groups {
            let n = g.members.len();
            order = order.saturating_mul((1..=n as u64).product::<u64>());
            let mut keys = [[0u64; KEY_WORDS]; MAX_INST];
            let one = (g.key_bits <= 64).then(|| self.member_keys1(g, key));
            for (k, kk) in keys[..n].iter_mut().enumerate() {
                match &one {
                    Some(o) => kk[0] = o[k],
                    None => *kk = self.member_key(g, k, key),
                }
            }
            let mut done = [false; MAX_INST];
            for i in 0..n {
                if done[i] {
                    continue;
                }
                let mut prev = i;
                let mut size = 1u64;
                done[i] = true;
                for j in i + 1..n {
                    if done[j] || keys[j] != keys[i] {
                        continue;
                    }
                    done[j] = true;
                    size += 1;
                    if g.exact {
                        continue; // equal keys: the transposition fixes the state
                    }
                    let mut perm = IDENTITY;
                    perm.swap(g.members[prev] as usize, g.members[j] as usize);
                    t.copy_from_slice(key);
                    self.apply_perm(m, t, &perm);
                    if t != key {
                        return self.orbit_size_enum(m, key);
                    }
                    prev = j;
                }
                stab = stab.saturating_mul((1..=size).product::<u64>());
            }
        }
        Some(order / stab.max(1))
    }

    /// [`Packed::orbit_size`] by enumerating every permutation (`None` beyond 5040).
    fn orbit_size_enum(&self, m: &Model, key: &[u64]) -> Option<u64> {
        let mut total = 1usize;
        for g in &self.groups {
            total = total.saturating_mul((1..=g.members.len()).product::<usize>());
        }
        if total > 5040 {
            return None;
        }
        let mut t = [0u64; MAX_WORDS];
        let t = &mut t[..key.len()];
        let mut fixed = 0u64;
        for mut idx in 0..total {
            let mut perm = IDENTITY;
            // Lehmer code of one permutation per group.
            for g in &self.groups {
                let gm = &g.members;
                let n = gm.len();
                let f: usize = (1..=n).product();
                let mut code = idx % f;
                idx /= f;
                let mut pool = [0u8; MAX_INST];
                pool[..n].copy_from_slice(gm);
                let mut left = n;
                for (p, &slot) in gm.iter().enumerate() {
                    let fact: usize = (1..n - p).product();
                    let k = code / fact;
                    code %= fact;
                    perm[slot as usize] = pool[k];
                    pool.copy_within(k + 1..left, k);
                    left -= 1;
                }
            }
            t.copy_from_slice(key);
            self.apply_perm(m, t, &perm);
            if t == key {
                fixed += 1;
            }
        }
        Some(total as u64 / fixed.max(1))
    }
}

/// Words of a member sort key.
const KEY_WORDS: usize = 4;

const IDENTITY: [u8; MAX_INST] = {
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
struct KeyWriter {
    words: [u64; KEY_WORDS],
    bit: u32,
}

impl KeyWriter {
    #[inline]
    fn put(&mut self, v: u64, width: u32) {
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

/// Sort-key layout of one member of a symmetric group.
#[derive(Clone, Debug)]
struct MemberLayout {
    /// Local-field bits kept as they are (all but the peer variables).
    local_keep: u64,
    /// Its peer variables.
    peer_vars: Vec<VarEnc>,
    /// Outsider peer variables that may name it: (outsider instance, variable, encoding of
    /// this member's module).
    refs: Vec<(usize, VarEnc, u64)>,
    /// Its channels to, then from, outsiders.
    chans: Vec<u8>,
}

/// A symmetric group and the sort-key layout of its members.
#[derive(Clone, Debug)]
struct GroupLayout {
    members: Vec<u8>,
    /// Bit `m` set when module `m` is a member.
    module_mask: u32,
    /// Bits of a member sort key.
    key_bits: u32,
    /// Sort on raw local states (members have peer variables to mask) rather than field
    /// values.
    local_raw: bool,
    /// Do members have channels between them (not part of the sort key)?
    intra: bool,
    /// Does the sort key describe a member completely (no channels between members, no peer
    /// variables in members, no payload naming a module, no folding)? Then members with
    /// equal keys are interchangeable: swapping them fixes the state.
    exact: bool,
    /// Per instance: its position in `members` (`u8::MAX`: not a member).
    position: [u8; MAX_INST],
    /// Per module: its position in `members` (`u8::MAX`: not a member).
    position_of_module: [u8; MAX_MODULES],
    /// Module of each member.
    modules: Vec<u8>,
    /// [`Packed::apply_perm_group`] applies (the only group, exact, no peer payloads).
    fast_perm: bool,
    /// Outsider peer variables that may name a member: (outsider instance, variable).
    refs: Vec<(usize, VarEnc)>,
    local_width: u32,
    layout: Vec<MemberLayout>,
}

impl Packed {
    fn group_layouts(&mut self, m: &Model) {
        self.peer_vars = (0..m.n_inst)
            .map(|i| {
                m.peer_vars[i]
                    .iter()
                    .map(|&v| self.inst[i].vars[v as usize])
                    .collect()
            })
            .collect();
        self.groups = m
            .groups
            .iter()
            .enumerate()
            .map(|(gi, g)| {
                let module_mask = g
                    .iter()
                    .fold(0u32, |a, &x| a | 1 << m.sys.instances[x as usize].module);
                let layout = g
                    .iter()
                    .map(|&x| {
                        let x = x as usize;
                        // Raw local state with the peer variables masked, or the whole
                        // field value when there are none.
                        let raw = !self.peer_vars[x].is_empty();
                        let w = if raw {
                            self.inst[x].width
                        } else {
                            self.inst[x].fw
                        };
                        let mut local_keep = if w == 64 { u64::MAX } else { (1u64 << w) - 1 };
                        for e in &self.peer_vars[x] {
                            local_keep &= !(e.mask << e.shift);
                        }
                        let me = m.sys.instances[x].module as i16;
                        let refs = m.outsider_refs[gi]
                            .iter()
                            .map(|&(o, v)| {
                                let e = self.inst[o as usize].vars[v as usize];
                                (o as usize, e, (me - e.lo) as u64)
                            })
                            .collect();
                        let (outs, ins) = &m.key_chans[x];
                        MemberLayout {
                            local_keep,
                            peer_vars: self.peer_vars[x].clone(),
                            refs,
                            chans: outs.iter().chain(ins).copied().collect(),
                        }
                    })
                    .collect();
                let x = g[0] as usize;
                let local_raw = !self.peer_vars[x].is_empty();
                let local_width = if local_raw {
                    self.inst[x].width
                } else {
                    self.inst[x].fw
                };
                let key_bits = local_width
                    + self.peer_vars[x]
                        .iter()
                        .map(|e| 65 - e.mask.leading_zeros())
                        .sum::<u32>()
                    + m.outsider_refs[gi].len() as u32
                    + m.key_chans[x]
                        .0
                        .iter()
                        .chain(&m.key_chans[x].1)
                        .map(|&c| self.chw[c as usize])
                        .sum::<u32>();
                let mut position = [u8::MAX; MAX_INST];
                let mut position_of_module = [u8::MAX; MAX_MODULES];
                for (k, &x) in g.iter().enumerate() {
                    position[x as usize] = k as u8;
                    position_of_module[m.sys.instances[x as usize].module as usize] = k as u8;
                }
                let refs = m.outsider_refs[gi]
                    .iter()
                    .map(|&(o, v)| (o as usize, self.inst[o as usize].vars[v as usize]))
                    .collect();
                let intra = g.iter().any(|&a| {
                    g.iter()
                        .any(|&b| a != b && m.chan_idx[a as usize][b as usize] != u8::MAX)
                });
                let exact = !intra
                    && !self.peer_codes
                    && self.peer_vars[x].is_empty()
                    && key_bits <= 64 * KEY_WORDS as u32;
                GroupLayout {
                    members: g.clone(),
                    module_mask,
                    key_bits,
                    intra,
                    exact,
                    position_of_module,
                    modules: g
                        .iter()
                        .map(|&x| m.sys.instances[x as usize].module)
                        .collect(),
                    fast_perm: exact && m.groups.len() == 1 && !self.peer_codes,
                    refs,
                    position,
                    local_width,
                    local_raw,
                    layout,
                }
            })
            .collect();
    }
}

fn raw_encode(l: &InstLayout, x: &Instance) -> Option<u64> {
    let mut v = x.state as u64;
    if v & !l.smask != 0 || x.running as u64 & !l.tmask != 0 {
        return None;
    }
    v |= (x.running as u64) << l.sbits;
    for (j, e) in l.vars.iter().enumerate() {
        let off = x.vars[j] as i16 - e.lo;
        if off < 0 || off as u64 > e.mask {
            return None;
        }
        v |= (off as u64) << e.shift;
    }
    Some(v)
}

fn raw_decode(l: &InstLayout, v: u64) -> Instance {
    let mut vars = [0i8; MAX_VARS];
    for (j, e) in l.vars.iter().enumerate() {
        vars[j] = (((v >> e.shift) & e.mask) as i16 + e.lo) as i8;
    }
    Instance {
        state: (v & l.smask) as u8,
        running: ((v >> l.sbits) & l.tmask) as u16,
        vars,
    }
}

/// The local closures: for every automaton, the raw local states its instances reach from
/// their initial state under every spontaneous event and every message code on every inbound
/// channel (closed under the symmetric groups' module swaps for peer variables), made into a
/// [`Codec`] when that narrows the field; and per channel, the codes its sender can put on it,
/// pooled over the channels between the same two automata. Steps that fail here (a value out
/// of its domain) are skipped: the exploration reports them if they are reachable.
fn closures(
    m: &Model,
    inst: &mut [InstLayout],
) -> (Vec<Codec>, Vec<std::collections::BTreeSet<u16>>) {
    use std::collections::{BTreeSet, HashSet};
    let n_aut = m.sys.automata.len();
    let mut sets: Vec<Option<HashSet<u64>>> = vec![Some(HashSet::new()); n_aut];
    let mut class_codes: HashMap<(usize, usize), BTreeSet<u16>> = HashMap::new();
    let class = |c: usize| {
        let (f, t) = m.chans[c];
        (
            m.sys.instances[f as usize].automaton,
            m.sys.instances[t as usize].automaton,
        )
    };
    let mut evs = vec![];
    for (i, l) in inst.iter().enumerate() {
        let aut = m.sys.instances[i].automaton;
        let Some(start) = raw_encode(l, &m.sys.automaton(i).initial_instance()) else {
            sets[aut] = None;
            continue;
        };
        let mut seen: HashSet<u64> = HashSet::from([start]);
        let mut queue = vec![start];
        let mut too_big = false;
        while let Some(raw) = queue.pop() {
            let x = raw_decode(l, raw);
            evs.clear();
            m.sys.automaton(i).spontaneous_events(&x, &mut evs);
            for &c in &m.inbound[i] {
                let from = m.sys.instances[m.chans[c as usize].0 as usize].module;
                for code in 1..m.decode.len() as u16 {
                    if let Some(ev) = m.sys.receive_event(i, from, m.wire(code)) {
                        evs.push(ev);
                    }
                }
            }
            for ev in &evs {
                let step = m.sys.fire(i, &x, ev);
                for (to, w) in m.sys.sends(i, &step.outputs) {
                    if let (Some(j), Ok(code)) = (m.inst_of(to), m.code(w)) {
                        let c = m.chan_idx[i][j];
                        if c != u8::MAX {
                            class_codes
                                .entry(class(c as usize))
                                .or_default()
                                .insert(code);
                        }
                    }
                }
                if let Some(r) = raw_encode(l, &step.next)
                    && seen.insert(r)
                {
                    queue.push(r);
                }
            }
            if seen.len() > MAX_CODEC {
                too_big = true;
                break;
            }
        }
        match (&mut sets[aut], too_big) {
            (Some(s), false) => s.extend(seen),
            (s, _) => *s = None,
        }
    }
    // Closed under swapping two members of a symmetric group in peer variables.
    for (aut, set) in sets.iter_mut().enumerate() {
        let Some(set) = set.as_mut() else { continue };
        let Some(i) = (0..m.n_inst).find(|&i| m.sys.instances[i].automaton == aut) else {
            continue;
        };
        if m.peer_vars[i].is_empty() {
            continue;
        }
        let l = &inst[i];
        loop {
            let mut add = vec![];
            for &raw in set.iter() {
                for g in &m.groups {
                    for (p, &a) in g.iter().enumerate() {
                        for &b in &g[p + 1..] {
                            let ma = m.sys.instances[a as usize].module as i8;
                            let mb = m.sys.instances[b as usize].module as i8;
                            let mut x = raw_decode(l, raw);
                            for &v in &m.peer_vars[i] {
                                let val = &mut x.vars[v as usize];
                                if *val == ma {
                                    *val = mb;
                                } else if *val == mb {
                                    *val = ma;
                                }
                            }
                            if let Some(r) = raw_encode(l, &x)
                                && !set.contains(&r)
                            {
                                add.push(r);
                            }
                        }
                    }
                }
            }
            if add.is_empty() {
                break;
            }
            set.extend(add);
        }
    }
    let mut codecs = vec![];
    let mut codec_of: Vec<Option<usize>> = vec![None; n_aut];
    for (aut, set) in sets.into_iter().enumerate() {
        let Some(set) = set else { continue };
        let Some(i) = (0..m.n_inst).find(|&i| m.sys.instances[i].automaton == aut) else {
            continue;
        };
        let width = inst[i].width;
        let fw = bits_for(set.len() as u64);
        if width > CODEC_RAW_BITS || fw >= width {
            continue;
        }
        let mut id_to_raw: Vec<u64> = set.into_iter().collect();
        id_to_raw.sort_unstable();
        let mut raw_to_id = vec![NONE; 1 << width];
        for (k, &r) in id_to_raw.iter().enumerate() {
            raw_to_id[r as usize] = k as u32;
        }
        codec_of[aut] = Some(codecs.len());
        codecs.push(Codec {
            raw_to_id,
            id_to_raw,
        });
    }
    for (i, l) in inst.iter_mut().enumerate() {
        let aut = m.sys.instances[i].automaton;
        if let Some(c) = codec_of[aut] {
            l.codec = Some(c);
            l.fw = bits_for(codecs[c].id_to_raw.len() as u64);
        }
    }
    let alpha = (0..m.chans.len())
        .map(|c| class_codes.get(&class(c)).cloned().unwrap_or_default())
        .collect();
    (codecs, alpha)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::verify::{CheckOptions, prepare};

    fn model(k: usize, capacity: usize, symmetry: bool) -> Model {
        let o = CheckOptions {
            paths: vec!["automata/docking".into()],
            movers: k,
            capacity,
            lossy: true,
            duplicating: true,
            symmetry,
            ..CheckOptions::default()
        };
        prepare(&o).unwrap().model
    }

    fn key(p: &Packed, m: &Model, s: &St) -> [u64; 2] {
        let mut k = [0u64; 2];
        p.encode(m, s, &mut k[..p.words]).unwrap();
        k
    }

    /// The fast path agrees with the label-producing one ([`Model::successors`]), successor
    /// by successor, over the first few thousand states of a lossy, duplicating K = 3 run.
    #[test]
    fn agrees_with_the_model_successors() {
        let m = model(3, 2, false);
        let mut p = Packed::new(&m).unwrap();
        assert!(p.words <= 2, "{} bits", p.bits);
        let mut frontier = vec![m.initial()];
        let mut seen = std::collections::HashSet::new();
        let mut evs = vec![];
        let mut fast = vec![];
        let mut st = m.initial();
        while let Some(s) = frontier.pop() {
            if seen.len() > 3000 {
                break;
            }
            let k = key(&p, &m, &s);
            p.decode(&m, &k[..p.words], &mut st);
            assert_eq!(st, s);
            let mut slow = vec![];
            m.successors(&s, &mut evs, |_, s2| slow.push(*s2)).unwrap();
            fast.clear();
            p.successors(&m, &k, &mut fast).unwrap();
            assert_eq!(slow.len(), fast.len());
            for (a, (b, _)) in slow.iter().zip(&fast) {
                assert_eq!(&key(&p, &m, a), b);
                if seen.insert(*b) {
                    frontier.push(*a);
                }
            }
        }
        assert!(seen.len() > 3000);
    }

    /// Every permutation of the movers of a state has the same canonical form, and the orbit
    /// size is the number of distinct permuted states (K = 3, capacity 2, lossy).
    #[test]
    fn canon_is_a_canonical_form() {
        let m = model(3, 2, true);
        let mut p = Packed::new(&m).unwrap();
        let perms: [[u8; 3]; 6] = [
            [0, 1, 2],
            [0, 2, 1],
            [1, 0, 2],
            [1, 2, 0],
            [2, 0, 1],
            [2, 1, 0],
        ];
        let mut frontier = vec![key(&p, &m, &m.initial())];
        let mut seen = std::collections::HashSet::new();
        let mut succ = vec![];
        let mut orbit_sizes = std::collections::BTreeSet::new();
        while let Some(k) = frontier.pop() {
            if seen.len() > 2000 {
                break;
            }
            let mut c = k;
            p.canon(&m, &mut c[..p.words]);
            let mut images = std::collections::HashSet::new();
            for q in &perms {
                let mut perm = IDENTITY;
                perm[..3].copy_from_slice(q);
                let mut t = k;
                p.apply_perm(&m, &mut t[..p.words], &perm);
                images.insert(t);
                p.canon(&m, &mut t[..p.words]);
                assert_eq!(t, c);
            }
            let n = p.orbit_size(&m, &c[..p.words]).unwrap();
            assert_eq!(n, images.len() as u64);
            orbit_sizes.insert(n);
            succ.clear();
            p.successors(&m, &k, &mut succ).unwrap();
            let ctx = p.moved_context(&c[..p.words]);
            for &(s2, _) in &succ {
                if seen.insert(s2) {
                    frontier.push(s2);
                }
            }
            // Successors of the canonical state: the fast path agrees with the full one.
            succ.clear();
            p.successors(&m, &c, &mut succ).unwrap();
            for &(s2, mover) in &succ {
                let (mut a, mut b) = (s2, s2);
                p.canon(&m, &mut a[..p.words]);
                p.canon_moved(&m, &mut b[..p.words], ctx.as_ref(), mover);
                assert_eq!(a, b);
            }
        }
        assert_eq!(orbit_sizes.into_iter().collect::<Vec<_>>(), vec![1, 3, 6]);
    }

    /// Channel contents as one number: every queue up to the capacity round-trips, the
    /// numbers are dense, and two 10-code slots take 7 bits.
    #[test]
    fn channel_contents_round_trip() {
        for cap in 1..=MAX_CAP {
            for a in [1u64, 2, 3, 8, 10] {
                let q = ChanCodec::new(a, cap);
                let mut seen = std::collections::BTreeSet::new();
                // Every queue of length ≤ cap over 1..=a, built by pushes.
                let mut frontier = vec![(0u64, vec![])];
                while let Some((v, items)) = frontier.pop() {
                    assert!(seen.insert(v), "a={a} cap={cap}: {items:?} collides");
                    assert_eq!(q.len(v) as usize, items.len());
                    let (mut w, mut back) = (v, vec![]);
                    while w != 0 {
                        let (h, r) = q.pop(w);
                        back.push(h);
                        w = r;
                    }
                    assert_eq!(back, items);
                    if items.len() < cap {
                        for c in 1..=a {
                            let mut next = items.clone();
                            next.push(c);
                            frontier.push((q.push(v, c), next));
                        }
                    }
                }
                let total = seen.len() as u64;
                assert_eq!(*seen.last().unwrap(), total - 1, "dense");
                assert_eq!(q.bits, bits_for(total).max(1));
            }
        }
        assert_eq!(ChanCodec::new(10, 2).bits, 7);
        assert_eq!(ChanCodec::new(10, 1).bits, 4);
    }

    /// The group fast path of a permutation agrees with the general one.
    #[test]
    fn group_permutation_agrees_with_the_general_one() {
        let m = model(3, 2, true);
        let p = Packed::new(&m).unwrap();
        let [g] = p.groups.as_slice() else {
            panic!("one group expected");
        };
        assert!(g.fast_perm);
        let mut q = p.clone();
        let mut frontier = vec![key(&p, &m, &m.initial())];
        let mut seen = std::collections::HashSet::new();
        let mut succ = vec![];
        let mut moved = 0;
        while let Some(k) = frontier.pop() {
            if seen.len() > 2000 {
                break;
            }
            for perm3 in [[0u8, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]] {
                let mut perm = IDENTITY;
                perm[..3].copy_from_slice(&perm3);
                let (mut a, mut b) = (k, k);
                p.apply_perm_group(g, &mut a[..p.words], &perm);
                p.apply_perm_general(&m, &mut b[..p.words], &perm);
                assert_eq!(a, b);
                moved += usize::from(a != k);
            }
            succ.clear();
            q.successors(&m, &k, &mut succ).unwrap();
            for &(s2, _) in &succ {
                if seen.insert(s2) {
                    frontier.push(s2);
                }
            }
        }
        assert!(moved > 500, "{moved}");
    }

    #[test]
    fn canon_sorts_movers_and_remaps_identities() {
        let m = model(2, 2, true);
        let p = Packed::new(&m).unwrap();
        assert_eq!(m.groups, vec![vec![0u8, 1]]);
        let st = m.sys.instance_of_module(2).unwrap();
        let blocked = m.sys.automaton(st).var_id("blocked_for").unwrap() as usize;
        // moving1 (module 0) in Approach, moving2 in Indep, station Blocked for moving1 (its
        // lease running).
        let a = m.sys.automaton(st);
        let mut s = m.initial();
        s.inst[0].state = 2;
        s.inst[st].state = a.state_id("Blocked").unwrap();
        s.inst[st].running = 1 << a.timer_id("lease_t").unwrap();
        s.inst[st].vars[blocked] = 0;
        let mut k = key(&p, &m, &s);
        p.canon(&m, &mut k[..p.words]);
        let mut c = m.initial();
        p.decode(&m, &k[..p.words], &mut c);
        // Sorted: the Indep mover comes first; the block follows moving1 to slot 1.
        assert_eq!((c.inst[0].state, c.inst[1].state), (0, 2));
        assert_eq!(c.inst[st].vars[blocked], 1);
        let mut k2 = k;
        p.canon(&m, &mut k2[..p.words]);
        assert_eq!(k2, k);
        assert_eq!(p.orbit_size(&m, &k[..p.words]), Some(2));
        let k0 = key(&p, &m, &m.initial());
        assert_eq!(p.orbit_size(&m, &k0[..p.words]), Some(1));
    }
}
