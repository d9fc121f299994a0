//! Member sort keys and the permutations applied to a key.

use super::*;

impl Packed {
    /// Sort key of the `k`-th member of group `g`: its local field (peer variables that name
    /// a member of the group replaced by a marker), which outsiders' peer variables name it,
    /// and its channels to and from outsiders, bit-packed into [`KEY_WORDS`] words (beyond,
    /// folded by hashing). Two members with equal keys are interchangeable unless a message
    /// payload names a member (see `docs/model-checking.md`).
    #[inline]
    pub(in crate::verify::packed) fn member_key(
        &self,
        g: &GroupLayout,
        k: usize,
        key: &[u64],
    ) -> [u64; KEY_WORDS] {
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
            w.put(self.ch[c as usize].get(key), self.chan_bits[c as usize]);
        }
        w.words
    }

    /// The local part of member `k`'s sort key: its field value, or its raw local state when
    /// peer variables must be masked.
    #[inline]
    pub(in crate::verify::packed) fn member_local(
        &self,
        g: &GroupLayout,
        k: usize,
        key: &[u64],
    ) -> u64 {
        let x = g.members[k] as usize;
        let fv = self.inst[x].field.get(key);
        if g.local_raw { self.raw_of(x, fv) } else { fv }
    }

    /// [`Packed::member_key`] when it fits one word (`key_bits` ≤ 64), without the writer.
    #[inline]
    pub(in crate::verify::packed) fn member_key1(
        &self,
        g: &GroupLayout,
        k: usize,
        key: &[u64],
    ) -> u64 {
        let mut refbits = 0u64;
        for (r, &(o, e, expect)) in g.layout[k].refs.iter().enumerate() {
            let enc = (self.raw_of(o, self.inst[o].field.get(key)) >> e.shift) & e.mask;
            refbits |= u64::from(enc == expect) << r;
        }
        self.member_key1_with(g, k, key, refbits)
    }

    /// [`Packed::member_key1`] of every member at once (the outsiders' references read once).
    #[inline]
    pub(in crate::verify::packed) fn member_keys1(
        &self,
        g: &GroupLayout,
        key: &[u64],
    ) -> [u64; MAX_INST] {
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
    pub(in crate::verify::packed) fn member_key1_with(
        &self,
        g: &GroupLayout,
        k: usize,
        key: &[u64],
        refbits: u64,
    ) -> u64 {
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
            b += self.chan_bits[c as usize];
        }
        v
    }

    /// Apply an instance permutation (`perm[new] = old`, within symmetric groups) to `key`:
    /// instance fields move, channel fields move with their endpoints, and every value that
    /// holds a module identity (peer variables, peer-typed payloads) is remapped.
    pub(in crate::verify::packed) fn apply_perm(
        &self,
        m: &Model,
        key: &mut [u64],
        perm: &[u8; MAX_INST],
    ) {
        match self.groups.as_slice() {
            [g] if g.fast_perm => self.apply_perm_group(g, key, perm),
            _ => self.apply_perm_general(m, key, perm),
        }
    }

    /// [`Packed::apply_perm`] for any groups.
    pub(in crate::verify::packed) fn apply_perm_general(
        &self,
        m: &Model,
        key: &mut [u64],
        perm: &[u8; MAX_INST],
    ) {
        let mut map = [0u8; MAX_SYSTEM_MODULES]; // old module -> new module
        for (k, x) in map.iter_mut().enumerate() {
            *x = k as u8;
        }
        let mut inv = [0u8; MAX_INST]; // old instance -> new instance
        let mut loc = [0u64; MAX_INST];
        for (new, &old) in perm[..m.n_inst].iter().enumerate() {
            inv[old as usize] = new as u8;
            map[m.sys.instances[old as usize].module.index()] = m.sys.instances[new].binding.module;
            loc[new] = self.inst[old as usize].field.get(key);
        }
        for (new, &fv) in loc[..m.n_inst].iter().enumerate() {
            let mut out = fv;
            if !self.peer_vars[new].is_empty() {
                let mut v = self.raw_of(new, fv);
                for e in &self.peer_vars[new] {
                    let enc = (v >> e.shift) & e.mask;
                    let val = enc as i16 + e.lo;
                    if val >= 0 && (val as usize) < MAX_SYSTEM_MODULES {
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
                    let (head, rest) = self.chan_codecs[c].pop(v);
                    let g = self.alpha[c][head as usize];
                    let code = self.to_local[nc as usize][m.remap_code(g, &map) as usize];
                    r = self.chan_codecs[nc as usize].push(r, code as u64);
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
    pub(in crate::verify::packed) fn apply_perm_group(
        &self,
        g: &GroupLayout,
        key: &mut [u64],
        perm: &[u8; MAX_INST],
    ) {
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
}
