//! Symmetry reduction on packed keys: member sort keys, canonical forms, permutations and
//! orbit sizes.

use super::*;

impl Packed {
    /// Replace `key` by its canonical representative under the symmetric groups (identity
    /// without them): the members of each group sorted by their sort key, then
    /// the permutation applied to instance fields, channels and module identities.
    #[inline]
    pub fn canon(&self, m: &Model, key: &mut [u64]) {
        self.normalise_values(key);
        self.canon_perm(m, key);
    }

    /// [`Packed::canon`] without the value-symmetry normalisation (done already).
    #[inline]
    fn canon_perm(&self, m: &Model, key: &mut [u64]) {
        if self.groups.is_empty() {
            return;
        }
        if let [g] = self.groups.as_slice()
            && let Some(l) = &g.lean
        {
            self.canon_lean(g, l, key);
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
        if let Some(l) = &g.lean {
            return Some(self.lean_keys(l, key));
        }
        if g.key_bits > 56 || g.intra {
            return None;
        }
        Some(self.member_keys1(g, key))
    }

    /// The sort keys of every member ([`Packed::member_keys1`]) through the flat layout.
    #[inline]
    pub(super) fn lean_keys(&self, l: &Lean, key: &[u64]) -> [u64; MAX_INST] {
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
    pub(super) fn lean_key(&self, l: &Lean, k: usize, key: &[u64]) -> u64 {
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
    pub(super) fn lean_apply(&self, l: &Lean, key: &mut [u64], order: &[u8; MAX_INST]) {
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

    /// [`Packed::canon`] for one group with a flat layout.
    #[inline]
    fn canon_lean(&self, g: &GroupLayout, l: &Lean, key: &mut [u64]) {
        let n = l.n;
        let mut keyed = self.lean_keys(l, key);
        for (k, kk) in keyed[..n].iter_mut().enumerate() {
            *kk = *kk << 8 | k as u64;
        }
        let mut moved = false;
        for i in 1..n {
            let mut j = i;
            while j > 0 && keyed[j - 1] > keyed[j] {
                keyed.swap(j - 1, j);
                j -= 1;
                moved = true;
            }
        }
        if !moved {
            return;
        }
        let mut order = [0u8; MAX_INST];
        for (o, &kk) in order[..n].iter_mut().zip(&keyed[..n]) {
            *o = (kk & 0xff) as u8;
        }
        debug_assert_eq!(g.members.len(), n);
        self.lean_apply(l, key, &order);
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
        self.normalise_values(key);
        if let (Some(pk), [g]) = (ctx, self.groups.as_slice())
            && let Some(l) = &g.lean
        {
            let p = g.position[mover as usize];
            if p != u8::MAX {
                let p = p as usize;
                let nk = self.lean_key(l, p, key);
                let n = l.n;
                if (p == 0 || pk[p - 1] <= nk) && (p + 1 == n || nk <= pk[p + 1]) {
                    return;
                }
                // Out of order: the others stay sorted, the mover goes where (key, position)
                // puts it, exactly as the full sort would.
                let q = (0..n).filter(|&j| j != p && (pk[j], j) < (nk, p)).count();
                if let (Some(o), [w]) = (&l.one, &mut *key)
                    && o.uniform
                {
                    *w = self.one_reinsert(l, o, *w, p, q);
                    return;
                }
                let mut order = [0u8; MAX_INST];
                let mut others = (0..n).filter(|&j| j != p);
                for (slot, o) in order[..n].iter_mut().enumerate() {
                    *o = if slot == q {
                        p
                    } else {
                        others.next().unwrap_or(p)
                    } as u8;
                }
                self.lean_apply(l, key, &order);
                return;
            }
            self.canon_lean(g, l, key);
            return;
        }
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
        self.canon_perm(m, key);
    }

    /// Sort key of the `k`-th member of group `g`: its local field (peer variables that name
    /// a member of the group replaced by a marker), which outsiders' peer variables name it,
    /// and its channels to and from outsiders, bit-packed into [`KEY_WORDS`] words (beyond,
    /// folded by hashing). Two members with equal keys are interchangeable unless a message
    /// payload names a member (see `docs/model-checking.md`).
    #[inline]
    pub(super) fn member_key(&self, g: &GroupLayout, k: usize, key: &[u64]) -> [u64; KEY_WORDS] {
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
    pub(super) fn member_local(&self, g: &GroupLayout, k: usize, key: &[u64]) -> u64 {
        let x = g.members[k] as usize;
        let fv = self.inst[x].field.get(key);
        if g.local_raw { self.raw_of(x, fv) } else { fv }
    }

    /// [`Packed::member_key`] when it fits one word (`key_bits` ≤ 64), without the writer.
    #[inline]
    pub(super) fn member_key1(&self, g: &GroupLayout, k: usize, key: &[u64]) -> u64 {
        let mut refbits = 0u64;
        for (r, &(o, e, expect)) in g.layout[k].refs.iter().enumerate() {
            let enc = (self.raw_of(o, self.inst[o].field.get(key)) >> e.shift) & e.mask;
            refbits |= u64::from(enc == expect) << r;
        }
        self.member_key1_with(g, k, key, refbits)
    }

    /// [`Packed::member_key1`] of every member at once (the outsiders' references read once).
    #[inline]
    pub(super) fn member_keys1(&self, g: &GroupLayout, key: &[u64]) -> [u64; MAX_INST] {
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
    pub(super) fn member_key1_with(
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
    pub(super) fn apply_perm(&self, m: &Model, key: &mut [u64], perm: &[u8; MAX_INST]) {
        match self.groups.as_slice() {
            [g] if g.fast_perm => self.apply_perm_group(g, key, perm),
            _ => self.apply_perm_general(m, key, perm),
        }
    }

    /// [`Packed::apply_perm`] for any groups.
    pub(super) fn apply_perm_general(&self, m: &Model, key: &mut [u64], perm: &[u8; MAX_INST]) {
        let mut map = [0u8; MAX_SYSTEM_MODULES]; // old module -> new module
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
    pub(super) fn apply_perm_group(&self, g: &GroupLayout, key: &mut [u64], perm: &[u8; MAX_INST]) {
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
            let one = match &g.lean {
                Some(l) => Some(self.lean_keys(l, key)),
                None => (g.key_bits <= 64).then(|| self.member_keys1(g, key)),
            };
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

    /// [`Packed::orbit_size`] of a canonical state whose members' sort keys
    /// [`Packed::moved_context`] gave as `ctx` (sorted, as a canonical state's are): with one exact group on the flat layout, n! over the product of the
    /// factorials of the multiplicities of equal keys, without computing the keys again;
    /// otherwise [`Packed::orbit_size`].
    pub fn orbit_size_ctx(
        &self,
        m: &Model,
        key: &[u64],
        ctx: Option<&[u64; MAX_INST]>,
    ) -> Option<u64> {
        if let (Some(keys), [g]) = (ctx, self.groups.as_slice())
            && g.lean.is_some()
            && g.exact
        {
            let n = g.members.len();
            let mut stab: u64 = 1;
            // The keys of a canonical state are sorted, so equal keys are adjacent: member i
            // is the (r+1)-th of its run, and the runs' factorials are one factor each.
            debug_assert!(keys[..n].is_sorted(), "not a canonical state");
            let mut r: u64 = 0;
            for w in keys[..n].windows(2) {
                r = if w[0] == w[1] { r + 1 } else { 0 };
                stab = stab.saturating_mul(r + 1);
            }
            let order = (1..=n as u64).product::<u64>();
            return Some(order / stab.max(1));
        }
        self.orbit_size(m, key)
    }

    /// [`Packed::orbit_size`] by enumerating every permutation (`None` beyond 5040).
    pub(super) fn orbit_size_enum(&self, m: &Model, key: &[u64]) -> Option<u64> {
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

impl Packed {
    pub(super) fn group_layouts(&mut self, m: &Model) {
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
                let layout: Vec<MemberLayout> = g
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
                        .map(|&c| self.chan_bits[c as usize])
                        .sum::<u32>();
                let mut position = [u8::MAX; MAX_INST];
                let mut position_of_module = [u8::MAX; MAX_SYSTEM_MODULES];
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
                let fast_perm = exact && m.groups.len() == 1 && !self.peer_codes;
                let nf = 1 + layout.first().map_or(0, |l: &MemberLayout| l.chans.len());
                let lean = (fast_perm
                    && !local_raw
                    && key_bits <= 56
                    && nf <= LEAN_F
                    && layout.iter().all(|l| l.chans.len() + 1 == nf))
                .then(|| {
                    let mut fields = [Field::default(); MAX_INST * LEAN_F];
                    let mut shift = [0u32; LEAN_F];
                    let ref_shift = local_width;
                    let mut b = local_width + m.outsider_refs[gi].len() as u32;
                    for (t, &c) in layout[0].chans.iter().enumerate() {
                        shift[t + 1] = b;
                        b += self.chan_bits[c as usize];
                    }
                    for (k, (&x, ml)) in g.iter().zip(&layout).enumerate() {
                        fields[k * LEAN_F] = self.inst[x as usize].field;
                        for (t, &c) in ml.chans.iter().enumerate() {
                            fields[k * LEAN_F + t + 1] = self.ch[c as usize];
                        }
                    }
                    let mut modules = [0u8; MAX_INST];
                    for (k, &x) in g.iter().enumerate() {
                        modules[k] = m.sys.instances[x as usize].module;
                    }
                    let mut l = Lean {
                        n: g.len(),
                        nf,
                        fields,
                        shift,
                        ref_shift,
                        refs: m.outsider_refs[gi]
                            .iter()
                            .map(|&(o, v)| (o as usize, self.inst[o as usize].vars[v as usize]))
                            .collect(),
                        position_of_module,
                        modules,
                        one: None,
                    };
                    l.one = self.lean_one(&l);
                    l
                });
                GroupLayout {
                    lean,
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
                    fast_perm,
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

impl Packed {
    /// The [`LeanOne`] form of `l`, when the key is one word, every member's field `t` has the
    /// same width and the outsiders' fields that may name a member are narrow enough to
    /// tabulate.
    fn lean_one(&self, l: &Lean) -> Option<LeanOne> {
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
    pub(super) fn one_keys(&self, l: &Lean, o: &LeanOne, k: u64) -> [u64; MAX_INST] {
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
    pub(super) fn one_key(&self, l: &Lean, o: &LeanOne, p: usize, k: u64) -> u64 {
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
    pub(super) fn one_reinsert(&self, l: &Lean, o: &LeanOne, k: u64, p: usize, q: usize) -> u64 {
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
    pub(super) fn one_apply(&self, l: &Lean, o: &LeanOne, k: u64, order: &[u8; MAX_INST]) -> u64 {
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
fn move_fields(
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
