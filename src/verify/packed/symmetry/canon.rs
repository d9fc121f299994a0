//! Canonical forms: the members of each group sorted by their sort key, and the shortcut for
//! a step of one member.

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
    pub(super) fn canon_perm(&self, m: &Model, key: &mut [u64]) {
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

    /// [`Packed::canon`] for one group with a flat layout.
    #[inline]
    pub(super) fn canon_lean(&self, g: &GroupLayout, l: &Lean, key: &mut [u64]) {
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
}
