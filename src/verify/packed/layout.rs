//! Key layout: bit fields, local-state encodings (raw, or an index into the local closure),
//! channel contents as one number, and encoding / decoding of whole states.

use super::*;

/// A bit field of a packed key.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Field {
    pub(super) word: u16,
    pub(super) shift: u8,
    pub(super) mask: u64,
}

impl Field {
    #[inline]
    pub(super) fn get(self, k: &[u64]) -> u64 {
        (k[self.word as usize] >> self.shift) & self.mask
    }

    #[inline]
    pub(super) fn set(self, k: &mut [u64], v: u64) {
        let w = &mut k[self.word as usize];
        *w = (*w & !(self.mask << self.shift)) | (v << self.shift);
    }
}

/// Bits needed for values `0..n`.
pub(super) fn bits_for(n: u64) -> u32 {
    if n <= 1 {
        0
    } else {
        64 - (n - 1).leading_zeros()
    }
}

/// One variable inside an instance's local field.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct VarEnc {
    pub(super) shift: u8,
    pub(super) mask: u64,
    pub(super) lo: i16,
}

/// An instance's local field and its sub-layout. The *raw* local state is bit-structured
/// (state, timers, variables); the field holds it as is, or, with a [`Codec`], its index in the
/// set of local states the automaton can reach at all.
#[derive(Clone, Debug)]
pub(super) struct InstLayout {
    pub(super) field: Field,
    /// Bits of the raw local state.
    pub(super) width: u32,
    /// Bits of the field.
    pub(super) fw: u32,
    /// Index into `Packed::codecs`.
    pub(super) codec: Option<usize>,
    pub(super) smask: u64,
    pub(super) sbits: u8,
    pub(super) tmask: u64,
    pub(super) vars: Vec<VarEnc>,
}

/// Raw local state ↔ dense index, over the local states an automaton can reach with any
/// input: every spontaneous event and every message code from every inbound channel, from
/// its initial state (an over-approximation of what it reaches in any system).
#[derive(Clone, Debug)]
pub(super) struct Codec {
    pub(super) raw_to_id: Vec<u32>,
    pub(super) id_to_raw: Vec<u64>,
}

/// The contents of a channel as one number: a queue of `l` codes `c_0 … c_{l-1}` (head first,
/// each in `1..=a`) is `off[l] + Σ (c_k − 1)·a^k`, with `off[l] = Σ_{j<l} a^j`, so that the
/// `Σ_{l≤cap} a^l` possible contents take as few bits as they can (7 bits for two slots of 10
/// codes, where two 4-bit slots take 8). With capacity 1 the number is the code itself.
#[derive(Clone, Copy, Debug)]
pub(super) struct ChanCodec {
    pub(super) a: u64,
    pub(super) cap: u32,
    pub(super) off: [u64; MAX_CAP + 2],
    pub(super) pow: [u64; MAX_CAP + 1],
    /// Bits of the field.
    pub(super) bits: u32,
}

impl ChanCodec {
    pub(super) fn new(a: u64, cap: usize) -> ChanCodec {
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
    pub(super) fn len(&self, v: u64) -> u32 {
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
    pub(super) fn pop(&self, v: u64) -> (u64, u64) {
        if self.cap == 1 {
            return (v, 0);
        }
        let l = self.len(v) as usize;
        let x = v - self.off[l];
        (x % self.a + 1, self.off[l - 1] + x / self.a)
    }

    /// Append `code` to a queue that is not full.
    #[inline]
    pub(super) fn push(&self, v: u64, code: u64) -> u64 {
        if self.cap == 1 {
            return code;
        }
        let l = self.len(v) as usize;
        self.off[l + 1] + (v - self.off[l]) + (code - 1) * self.pow[l]
    }
}

impl Packed {
    /// Lay out the keys of `m`.
    pub fn new(m: &Model) -> Result<Packed, VerifyError> {
        let mut inst = inst_layouts(m)?;
        let n_codes = m.decode.len();
        let (codecs, alpha_sets) = closures(m, &mut inst);
        let peer_codes = m.msg_codes.iter().any(|c| c.3);
        let (alpha, to_local, chan_codecs) = chan_alphabets(m, &alpha_sets, peer_codes);
        let (ch, chan_bits, words, used) = place_fields(m, &mut inst, &chan_codecs, &alpha)?;
        let cap = m.net.capacity as u32;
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
            chan_codecs,
            chan_bits,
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
            values: None,
        };
        p.group_layouts(m);
        p.values_layout(m)?;
        Ok(p)
    }

    /// One line per instance and channel: its bits and what sets them.
    pub fn describe(&self, m: &Model) -> Vec<String> {
        let name = |i: usize| m.sys.modules[m.sys.instances[i].module.index()].clone();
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
                self.chan_bits[c],
                self.alpha[c].len() - 1,
                self.cap
            ));
        }
        out
    }

    pub(super) fn encode_local(&self, i: usize, x: &Instance) -> Result<u64, VerifyError> {
        raw_encode(&self.inst[i], x).ok_or_else(|| {
            VerifyError::Internal(Internal::LocalState {
                instance: i,
                state: format!("{x:?}"),
                what: "its variables' domains",
            })
        })
    }

    #[inline]
    pub(super) fn decode_local(&self, i: usize, v: u64) -> Instance {
        raw_decode(&self.inst[i], v)
    }

    /// Raw local state of a field value.
    #[inline]
    pub(super) fn raw_of(&self, i: usize, fv: u64) -> u64 {
        match self.inst[i].codec {
            Some(c) => self.codecs[c].id_to_raw[fv as usize],
            None => fv,
        }
    }

    /// Field value of a raw local state (`None`: outside the codec's set).
    #[inline]
    pub(super) fn fv_of(&self, i: usize, raw: u64) -> Option<u64> {
        match self.inst[i].codec {
            Some(c) => match self.codecs[c].raw_to_id.get(raw as usize) {
                Some(&id) if id != NONE => Some(id as u64),
                _ => None,
            },
            None => Some(raw),
        }
    }

    /// Field value of a local state.
    pub(super) fn field_value(&self, i: usize, x: &Instance) -> Result<u64, VerifyError> {
        let raw = self.encode_local(i, x)?;
        self.fv_of(i, raw).ok_or_else(|| {
            VerifyError::Internal(Internal::LocalState {
                instance: i,
                state: format!("{x:?}"),
                what: "the automaton's local closure",
            })
        })
    }

    /// Pack `s` into `key` (`words` words).
    pub fn encode(&self, m: &Model, s: &State, key: &mut [u64]) -> Result<(), VerifyError> {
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
                    return Err(VerifyError::Internal(Internal::Alphabet {
                        code,
                        channel: c,
                    }));
                }
                v = self.chan_codecs[c].push(v, local as u64);
            }
            f.set(key, v);
        }
        Ok(())
    }

    /// Unpack `key` into `s` (unused instance and channel slots are left as they are).
    pub fn decode(&self, m: &Model, key: &[u64], s: &mut State) {
        for i in 0..m.n_inst {
            s.inst[i] = self.decode_local(i, self.raw_of(i, self.inst[i].field.get(key)));
        }
        for (c, f) in self.ch.iter().enumerate() {
            s.ch[c] = self.decode_chan(c, f.get(key));
        }
    }

    #[inline]
    pub(super) fn decode_chan(&self, c: usize, mut v: u64) -> Chan {
        let mut q = Chan::default();
        while v != 0 && (q.len as usize) < MAX_CAP {
            let (head, rest) = self.chan_codecs[c].pop(v);
            q.items[q.len as usize] = self.alpha[c][head as usize];
            q.len += 1;
            v = rest;
        }
        q
    }
}

/// The raw layout of every instance's local state: state id, one bit per timer, each
/// variable as an offset into its domain.
fn inst_layouts(m: &Model) -> Result<Vec<InstLayout>, VerifyError> {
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
            return Err(VerifyError::Limit(Limit::LocalStateBits {
                automaton: a.name.clone(),
                bits: w,
            }));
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
    Ok(inst)
}

/// Per channel: its alphabet (channel-local code → global code), the way back and the
/// contents encoding.
fn chan_alphabets(
    m: &Model,
    alpha_sets: &[std::collections::BTreeSet<u16>],
    peer_codes: bool,
) -> (Vec<Vec<u16>>, Vec<Vec<u16>>, Vec<ChanCodec>) {
    let n_codes = m.decode.len();
    // Channel alphabets, shared by the channels between the same two automata (a
    // symmetry permutation moves channel contents between them); all codes when a payload
    // names a module (remapping may produce any of them).
    let mut alpha = vec![];
    let mut to_local = vec![];
    let mut chan_codecs: Vec<ChanCodec> = vec![];
    for set in alpha_sets {
        let mut codes: Vec<u16> = if peer_codes {
            (1..n_codes as u16).collect()
        } else {
            set.iter().copied().collect()
        };
        // With the duplicate filter every channel may hold copies: one more code, the
        // same in every channel of a class, fixed by every permutation and rotation
        // (docs/model-checking.md, "The system that is checked").
        if let Some(copy) = m.copy_code()
            && !codes.contains(&copy)
        {
            codes.push(copy);
        }
        codes.insert(0, 0);
        let mut back = vec![0u16; n_codes];
        for (k, &g) in codes.iter().enumerate() {
            back[g as usize] = k as u16;
        }
        chan_codecs.push(ChanCodec::new(codes.len() as u64 - 1, m.net.capacity));
        alpha.push(codes);
        to_local.push(back);
    }
    (alpha, to_local, chan_codecs)
}

/// Place the instance fields, then the channel fields, in words: the channel fields and
/// their bits, the words per key and the bits used.
fn place_fields(
    m: &Model,
    inst: &mut [InstLayout],
    chan_codecs: &[ChanCodec],
    alpha: &[Vec<u16>],
) -> Result<(Vec<Field>, Vec<u32>, usize, u32), VerifyError> {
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
    let mut chan_bits = vec![];
    for (c, q) in chan_codecs.iter().enumerate() {
        let w = q.bits;
        if w > 64 {
            return Err(VerifyError::Limit(Limit::ChannelField {
                codes: alpha[c].len() - 1,
                capacity: cap,
            }));
        }
        chan_bits.push(w);
        ch.push(place(w));
    }
    let mut words = word + usize::from(bit > 0);
    if words == 0 || used == 64 * words as u32 {
        // Keep one bit zero: no key is all ones, so no inverted key (as the visited table
        // stores them) is all zeros, which marks an empty slot.
        words += 1;
    }
    if words > MAX_WORDS {
        return Err(VerifyError::Limit(Limit::Words(words)));
    }
    Ok((ch, chan_bits, words, used))
}

pub(super) fn raw_encode(l: &InstLayout, x: &Instance) -> Option<u64> {
    let mut v = x.state.0 as u64;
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

pub(super) fn raw_decode(l: &InstLayout, v: u64) -> Instance {
    let mut vars = [0i8; MAX_VARS];
    for (j, e) in l.vars.iter().enumerate() {
        vars[j] = (((v >> e.shift) & e.mask) as i16 + e.lo) as i8;
    }
    Instance {
        state: StateId((v & l.smask) as u8),
        running: ((v >> l.sbits) & l.tmask) as u16,
        vars,
    }
}
