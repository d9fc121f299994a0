//! The flat layouts of the common case ([`Lean`], [`LeanOne`]): sort keys, permutations and
//! their one-word forms as shifts and masks.

use super::*;

impl Packed {
    /// The sort keys of every member ([`Packed::member_keys1`]) through the flat layout.
    #[inline]
    pub(in crate::verify::packed) fn lean_keys(&self, l: &Lean, key: &[u64]) -> [u64; MAX_INST] {
        if let (Some(o), &[k]) = (&l.one, key) {
            return self.one_keys(l, o, k);
        }
        let mut out = [0u64; MAX_INST];
        for (r, &(o, e)) in l.refs.iter().enumerate() {
            let enc = (self.raw_of(o, self.inst[o].field.get(key)) >> e.shift) & e.mask;
            let val = enc as i16 + e.lo;
            if val >= 0 {
                let p = l.position_of_module[val as usize];
                if p != u8::MAX {
                    out[p as usize] |= 1 << (r as u32 + l.ref_shift);
                }
            }
        }
        for (k, x) in out[..l.n].iter_mut().enumerate() {
            let fs = &l.fields[k * LEAN_F..k * LEAN_F + l.nf];
            for (f, &sh) in fs.iter().zip(&l.shift) {
                *x |= f.get(key) << sh;
            }
        }
        out
    }

    /// The sort key of member `k` alone ([`Packed::member_key1`]).
    #[inline]
    pub(in crate::verify::packed) fn lean_key(&self, l: &Lean, k: usize, key: &[u64]) -> u64 {
        if let (Some(o), &[w]) = (&l.one, key) {
            return self.one_key(l, o, k, w);
        }
        let mut x = 0u64;
        for (r, &(o, e)) in l.refs.iter().enumerate() {
            let enc = (self.raw_of(o, self.inst[o].field.get(key)) >> e.shift) & e.mask;
            if enc as i16 + e.lo == l.modules[k] as i16 {
                x |= 1 << (r as u32 + l.ref_shift);
            }
        }
        let fs = &l.fields[k * LEAN_F..k * LEAN_F + l.nf];
        for (f, &sh) in fs.iter().zip(&l.shift) {
            x |= f.get(key) << sh;
        }
        x
    }

    /// [`Packed::apply_perm_group`] through the flat layout: slot `s` receives the member that
    /// was at position `order[s]`.
    #[inline]
    pub(in crate::verify::packed) fn lean_apply(
        &self,
        l: &Lean,
        key: &mut [u64],
        order: &[u8; MAX_INST],
    ) {
        if let (Some(o), [w]) = (&l.one, &mut *key) {
            *w = self.one_apply(l, o, *w, order);
            return;
        }
        // The fields are read from a copy of the key (a few words: no large buffer to zero).
        let mut copy = [0u64; LEAN_COPY];
        let mut wide = Vec::new();
        let src: &[u64] = if key.len() <= LEAN_COPY {
            copy[..key.len()].copy_from_slice(key);
            &copy[..key.len()]
        } else {
            wide.extend_from_slice(key);
            &wide
        };
        let mut to_slot = [0u8; MAX_INST];
        for (slot, &old) in order[..l.n].iter().enumerate() {
            let old = old as usize;
            to_slot[old] = slot as u8;
            if old == slot {
                continue;
            }
            let (to, from) = (slot * LEAN_F, old * LEAN_F);
            for (f, g) in l.fields[to..to + l.nf]
                .iter()
                .zip(&l.fields[from..from + l.nf])
            {
                f.set(key, g.get(src));
            }
        }
        for &(o, e) in &l.refs {
            let f = self.inst[o].field;
            let fv = f.get(key);
            let raw = self.raw_of(o, fv);
            let val = ((raw >> e.shift) & e.mask) as i16 + e.lo;
            if val < 0 {
                continue;
            }
            let old = l.position_of_module[val as usize];
            if old == u8::MAX {
                continue;
            }
            let new_module = l.modules[to_slot[old as usize] as usize] as i16;
            let enc = ((new_module - e.lo) as u64) & e.mask;
            let raw2 = (raw & !(e.mask << e.shift)) | (enc << e.shift);
            // The codec's set is closed under the group's swaps, so the image is in it.
            f.set(key, self.fv_of(o, raw2).unwrap_or(fv));
        }
    }

    /// The [`LeanOne`] form of `l`, when the key is one word, every member's field `t` has the
    /// same width and the outsiders' fields that may name a member are narrow enough to
    /// tabulate.
    pub(super) fn lean_one(&self, l: &Lean) -> Option<LeanOne> {
        if self.words != 1 {
            return None;
        }
        let mut shift = [[0u32; LEAN_F]; MAX_INST];
        let mut mask = [0u64; LEAN_F];
        let mut member_bits = [0u64; MAX_INST];
        for k in 0..l.n {
            for t in 0..l.nf {
                let f = l.fields[k * LEAN_F + t];
                if f.word != 0 || (k > 0 && f.mask != mask[t]) {
                    return None;
                }
                mask[t] = f.mask;
                shift[k][t] = u32::from(f.shift);
                member_bits[k] |= f.mask << f.shift;
            }
        }
        let mut refs = vec![];
        for &(o, e) in &l.refs {
            let f = self.inst[o].field;
            let fw = 64 - f.mask.leading_zeros();
            if f.word != 0 || fw > LEAN_REF_BITS {
                return None;
            }
            let values = 1usize << fw;
            let mut pos = vec![u8::MAX; values];
            let mut to = vec![0u64; values * l.n];
            for fv in 0..values as u64 {
                for p in 0..l.n {
                    to[fv as usize * l.n + p] = fv;
                }
                // Values outside the codec's set never occur in a key.
                let raw = match self.inst[o].codec {
                    Some(c) => match self.codecs[c].id_to_raw.get(fv as usize) {
                        Some(&r) => r,
                        None => continue,
                    },
                    None => fv,
                };
                let val = ((raw >> e.shift) & e.mask) as i16 + e.lo;
                if val < 0 || val as usize >= MAX_SYSTEM_MODULES {
                    continue;
                }
                let old = l.position_of_module[val as usize];
                if old == u8::MAX {
                    continue;
                }
                pos[fv as usize] = old;
                for p in 0..l.n {
                    let enc = ((l.modules[p] as i16 - e.lo) as u64) & e.mask;
                    let raw2 = (raw & !(e.mask << e.shift)) | (enc << e.shift);
                    to[fv as usize * l.n + p] = self.fv_of(o, raw2).unwrap_or(fv);
                }
            }
            refs.push(LeanRef {
                shift: u32::from(f.shift),
                mask: f.mask,
                pos,
                to,
            });
        }
        let mut width = [0u32; LEAN_F];
        for (w, m) in width.iter_mut().zip(&mask) {
            *w = 64 - m.leading_zeros();
        }
        let uniform =
            (0..l.n).all(|k| (0..l.nf).all(|t| shift[k][t] == shift[0][t] + k as u32 * width[t]));
        Some(LeanOne {
            shift,
            mask,
            member_bits,
            refs,
            uniform,
            width,
        })
    }

    /// [`Packed::lean_keys`] of a one-word key `k`.
    #[inline]
    pub(in crate::verify::packed) fn one_keys(
        &self,
        l: &Lean,
        o: &LeanOne,
        k: u64,
    ) -> [u64; MAX_INST] {
        let mut out = [0u64; MAX_INST];
        for (r, rt) in o.refs.iter().enumerate() {
            let p = rt.pos[((k >> rt.shift) & rt.mask) as usize];
            if p != u8::MAX {
                out[p as usize & (MAX_INST - 1)] |= 1 << (r as u32 + l.ref_shift);
            }
        }
        for (x, sh) in out[..l.n].iter_mut().zip(&o.shift) {
            *x |= move_fields(l.nf, k, sh, &o.mask, &l.shift);
        }
        out
    }

    /// [`Packed::lean_key`] of member `p` of a one-word key `k`.
    #[inline]
    pub(in crate::verify::packed) fn one_key(
        &self,
        l: &Lean,
        o: &LeanOne,
        p: usize,
        k: u64,
    ) -> u64 {
        let mut x = 0u64;
        for (r, rt) in o.refs.iter().enumerate() {
            if rt.pos[((k >> rt.shift) & rt.mask) as usize] as usize == p {
                x |= 1 << (r as u32 + l.ref_shift);
            }
        }
        x | move_fields(l.nf, k, &o.shift[p & (MAX_INST - 1)], &o.mask, &l.shift)
    }

    /// [`Packed::lean_apply`] to a one-word key `k` of a uniform layout ([`LeanOne::uniform`])
    /// for the order that takes the member at position `p` to position `q` and keeps the
    /// others in order: per kind of field, the block of the members between moves by one
    /// member's width and the moved member's field goes into the gap.
    #[inline]
    pub(in crate::verify::packed) fn one_reinsert(
        &self,
        l: &Lean,
        o: &LeanOne,
        k: u64,
        p: usize,
        q: usize,
    ) -> u64 {
        #[inline(always)]
        fn low(bits: u32) -> u64 {
            if bits >= 64 {
                u64::MAX
            } else {
                (1u64 << bits) - 1
            }
        }
        let mut out = k;
        for t in 0..l.nf.min(LEAN_F) {
            let (w, m, base) = (o.width[t], o.mask[t], o.shift[0][t]);
            let f = (k >> (base + p as u32 * w)) & m;
            let (lo, len) = if p < q {
                (base + p as u32 * w, (q - p) as u32 * w)
            } else {
                (base + q as u32 * w, (p - q) as u32 * w)
            };
            let block = (k >> (lo + if p < q { w } else { 0 })) & low(len);
            let moved = if p < q {
                block | f << len
            } else {
                block << w | f
            };
            out = (out & !(low(len + w) << lo)) | (moved << lo);
        }
        for rt in &o.refs {
            let fv = ((out >> rt.shift) & rt.mask) as usize;
            let j = rt.pos[fv];
            if j != u8::MAX {
                let j = j as usize;
                let to = if j == p {
                    q
                } else if p < q && p < j && j <= q {
                    j - 1
                } else if q < p && q <= j && j < p {
                    j + 1
                } else {
                    j
                };
                let nv = rt.to[fv * l.n + to];
                out = (out & !(rt.mask << rt.shift)) | (nv << rt.shift);
            }
        }
        out
    }

    /// [`Packed::lean_apply`] to a one-word key `k`.
    #[inline]
    pub(in crate::verify::packed) fn one_apply(
        &self,
        l: &Lean,
        o: &LeanOne,
        k: u64,
        order: &[u8; MAX_INST],
    ) -> u64 {
        let mut out = k;
        let mut to_slot = [0u8; MAX_INST];
        for (slot, &old) in order[..l.n].iter().enumerate() {
            let old = old as usize & (MAX_INST - 1);
            to_slot[old] = slot as u8;
            if old == slot {
                continue;
            }
            let v = move_fields(
                l.nf,
                k,
                &o.shift[old],
                &o.mask,
                &o.shift[slot & (MAX_INST - 1)],
            );
            out = (out & !o.member_bits[slot & (MAX_INST - 1)]) | v;
        }
        for rt in &o.refs {
            let fv = ((out >> rt.shift) & rt.mask) as usize;
            let p = rt.pos[fv];
            if p != u8::MAX {
                let nv = rt.to[fv * l.n + to_slot[p as usize & (MAX_INST - 1)] as usize];
                out = (out & !(rt.mask << rt.shift)) | (nv << rt.shift);
            }
        }
        out
    }
}

/// The first `nf` fields of `k` at bits `from` (masks `mask`), moved to bits `to` and or-ed
/// together; unrolled for the common field counts.
#[inline(always)]
pub(super) fn move_fields(
    nf: usize,
    k: u64,
    from: &[u32; LEAN_F],
    mask: &[u64; LEAN_F],
    to: &[u32; LEAN_F],
) -> u64 {
    #[inline(always)]
    fn fixed<const NF: usize>(
        k: u64,
        from: &[u32; LEAN_F],
        mask: &[u64; LEAN_F],
        to: &[u32; LEAN_F],
    ) -> u64 {
        let mut v = 0u64;
        for t in 0..NF {
            v |= ((k >> from[t]) & mask[t]) << to[t];
        }
        v
    }
    match nf {
        1 => fixed::<1>(k, from, mask, to),
        2 => fixed::<2>(k, from, mask, to),
        3 => fixed::<3>(k, from, mask, to),
        4 => fixed::<4>(k, from, mask, to),
        _ => {
            let mut v = 0u64;
            for ((&f, &m), &t) in from[..nf.min(LEAN_F)].iter().zip(mask).zip(to) {
                v |= ((k >> f) & m) << t;
            }
            v
        }
    }
}
