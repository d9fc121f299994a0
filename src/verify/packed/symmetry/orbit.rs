//! Orbit sizes: the number of unreduced states a canonical state stands for.

use super::*;

impl Packed {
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
    pub(in crate::verify::packed) fn orbit_size_enum(&self, m: &Model, key: &[u64]) -> Option<u64> {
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
