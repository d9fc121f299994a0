//! The symmetric groups' sort-key layouts, built once per model.

use super::*;

impl Packed {
    pub(in crate::verify::packed) fn group_layouts(&mut self, m: &Model) {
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
            .map(|(gi, g)| self.group_layout(m, gi, g))
            .collect();
    }

    /// The layout of group `gi` (members `g`).
    fn group_layout(&self, m: &Model, gi: usize, g: &[u8]) -> GroupLayout {
        let module_mask = g.iter().fold(0u32, |a, &x| {
            a | 1 << m.sys.instances[x as usize].binding.module
        });
        let layout: Vec<MemberLayout> = g
            .iter()
            .map(|&x| self.member_layout(m, gi, x as usize))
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
            position_of_module[m.sys.instances[x as usize].binding.module as usize] = k as u8;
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
        .then(|| self.lean_layout(m, gi, g, &layout, local_width, nf, position_of_module));
        GroupLayout {
            lean,
            members: g.to_vec(),
            module_mask,
            key_bits,
            intra,
            exact,
            position_of_module,
            modules: g
                .iter()
                .map(|&x| m.sys.instances[x as usize].binding.module)
                .collect(),
            fast_perm,
            refs,
            position,
            local_width,
            local_raw,
            layout,
        }
    }

    /// The sort-key layout of member `x` of group `gi`.
    fn member_layout(&self, m: &Model, gi: usize, x: usize) -> MemberLayout {
        // Raw local state with the peer variables masked, or the whole field value when
        // there are none.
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
        let me = m.sys.instances[x].binding.module as i16;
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
    }

    /// The flat layout of group `gi` (members `g`, their layouts, `nf` fields per member).
    #[allow(clippy::too_many_arguments)]
    fn lean_layout(
        &self,
        m: &Model,
        gi: usize,
        g: &[u8],
        layout: &[MemberLayout],
        local_width: u32,
        nf: usize,
        position_of_module: [u8; MAX_SYSTEM_MODULES],
    ) -> Lean {
        let mut fields = [Field::default(); MAX_INST * LEAN_F];
        let mut shift = [0u32; LEAN_F];
        let ref_shift = local_width;
        let mut b = local_width + m.outsider_refs[gi].len() as u32;
        for (t, &c) in layout[0].chans.iter().enumerate() {
            shift[t + 1] = b;
            b += self.chan_bits[c as usize];
        }
        for (k, (&x, ml)) in g.iter().zip(layout).enumerate() {
            fields[k * LEAN_F] = self.inst[x as usize].field;
            for (t, &c) in ml.chans.iter().enumerate() {
                fields[k * LEAN_F + t + 1] = self.ch[c as usize];
            }
        }
        let mut modules = [0u8; MAX_INST];
        for (k, &x) in g.iter().enumerate() {
            modules[k] = m.sys.instances[x as usize].binding.module;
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
    }
}
