//! The symmetric groups of a model (module permutations that preserve it) and value
//! symmetry's rotation tables; canonicalisation itself works on packed keys.

use super::*;

impl Model {
    /// The symmetric groups, each member's channels to and from outsiders (its key
    /// channels) and the outsiders' peer variables that may name a member.
    pub(super) fn add_symmetry(&mut self) {
        let n = self.n_inst;
        self.groups = self.symmetric_groups();
        self.key_chans = vec![(vec![], vec![]); n];
        for g in &self.groups {
            let mut refs = vec![];
            for o in 0..n {
                if g.contains(&(o as u8)) {
                    continue;
                }
                for &v in &self.peer_vars[o] {
                    refs.push((o as u8, v));
                }
                for &x in g {
                    let (out, inn) = (self.chan_idx[x as usize][o], self.chan_idx[o][x as usize]);
                    if out != u8::MAX {
                        self.key_chans[x as usize].0.push(out);
                    }
                    if inn != u8::MAX {
                        self.key_chans[x as usize].1.push(inn);
                    }
                }
            }
            self.outsider_refs.push(refs);
        }
    }
    /// Groups of interchangeable instances: same automaton, same peer bindings, peers outside
    /// the group, and a channel structure invariant under swapping members.
    pub(super) fn symmetric_groups(&self) -> Vec<Vec<u8>> {
        let mut groups: Vec<Vec<u8>> = vec![];
        for i in 0..self.n_inst {
            let bi = &self.sys.instances[i];
            let a = self.sys.automaton(i);
            let mut placed = false;
            for g in groups.iter_mut() {
                let j = g[0] as usize;
                let bj = &self.sys.instances[j];
                if bj.automaton == bi.automaton
                    && bj.binding.peers[..a.peers.len()] == bi.binding.peers[..a.peers.len()]
                {
                    g.push(i as u8);
                    placed = true;
                    break;
                }
            }
            if !placed {
                groups.push(vec![i as u8]);
            }
        }
        groups.retain(|g| {
            if g.len() < 2 {
                return false;
            }
            let mods: Vec<u8> = g
                .iter()
                .map(|&i| self.sys.instances[i as usize].binding.module)
                .collect();
            let a = self.sys.automaton(g[0] as usize);
            let peers_outside =
                a.peers.iter().enumerate().all(|(k, _)| {
                    !mods.contains(&self.sys.instances[g[0] as usize].binding.peers[k])
                });
            // Channel structure: every member talks to the same outsiders, and members talk
            // to each other all-or-nothing.
            let c0 = g[0] as usize;
            let same = g.iter().all(|&x| {
                (0..self.n_inst).all(|o| {
                    g.contains(&(o as u8))
                        || (self.chan_idx[x as usize][o] == u8::MAX)
                            == (self.chan_idx[c0][o] == u8::MAX)
                            && (self.chan_idx[o][x as usize] == u8::MAX)
                                == (self.chan_idx[o][c0] == u8::MAX)
                })
            });
            let inner: Vec<bool> = g
                .iter()
                .flat_map(|&x| {
                    g.iter()
                        .filter(move |&&y| y != x)
                        .map(move |&y| self.chan_idx[x as usize][y as usize] != u8::MAX)
                })
                .collect();
            let inner_ok = inner.iter().all(|&b| b) || inner.iter().all(|&b| !b);
            // Nobody outside the group names a member in a peer slot.
            let unnamed = (0..self.n_inst).all(|o| {
                g.contains(&(o as u8)) || {
                    let np = self.sys.automaton(o).peers.len();
                    self.sys.instances[o].binding.peers[..np]
                        .iter()
                        .all(|p| !mods.contains(p))
                }
            });
            peers_outside && same && inner_ok && unnamed
        });
        groups
    }

    /// Turn value symmetry on (`--value-symmetry`): every variable of the one `Range` domain
    /// of the symmetric group's members rotates per member, with the payloads of that domain
    /// on its channels and the outsiders' variables of that domain that the member owns
    /// (through the outsider's one peer variable that may name a member). Refused unless
    /// symmetry found exactly one group, no payload names a module, the members have no
    /// channels between them, the members' `Range` variables share one domain of at least two
    /// values, and every outsider with variables
    /// of that domain has exactly one peer variable that may name a member. Whether the
    /// rotation is a symmetry of the transition system is then checked step by step during
    /// the search (`packed/values.rs`).
    pub fn value_symmetry(&mut self) -> Result<(), Limit> {
        let refuse = |why: &str| Err(Limit::ValueSymmetry(why.to_string()));
        let [g] = self.groups.as_slice() else {
            return refuse("needs --symmetry and exactly one group of interchangeable instances");
        };
        if self.msg_codes.iter().any(|c| c.3) {
            return refuse("a message payload names a module");
        }
        // A channel between two members would carry values of two frames at once.
        if g.iter().any(|&a| {
            g.iter()
                .any(|&b| a != b && self.chan_idx[a as usize][b as usize] != u8::MAX)
        }) {
            return refuse("the members have channels between them");
        }
        let a = self.sys.automaton(g[0] as usize);
        let mut dom = None;
        for v in &a.vars {
            if let Dom::Range(lo, hi) = v.dom {
                if dom.is_some_and(|d| d != (lo, hi)) {
                    return refuse("the members' Range variables have different domains");
                }
                dom = Some((lo, hi));
            }
        }
        let Some((lo, hi)) = dom else {
            return refuse("the members have no Range variable");
        };
        let n = hi as i16 - lo as i16 + 1;
        if !(2..=64).contains(&n) {
            return refuse("the members' Range domain needs 2..=64 values");
        }
        let range_vars = |i: usize| -> Vec<u8> {
            self.sys
                .automaton(i)
                .vars
                .iter()
                .enumerate()
                .filter(|(_, v)| v.dom == Dom::Range(lo, hi))
                .map(|(k, _)| k as u8)
                .collect()
        };
        let mut vars = vec![];
        let mut owner = vec![];
        for i in 0..self.n_inst {
            let rv = range_vars(i);
            if g.contains(&(i as u8)) || rv.is_empty() {
                vars.push(rv);
                owner.push(None);
                continue;
            }
            let refs: Vec<u8> = self.outsider_refs[0]
                .iter()
                .filter(|r| r.0 as usize == i)
                .map(|r| r.1)
                .collect();
            let [v] = refs.as_slice() else {
                return Err(Limit::ValueSymmetry(format!(
                    "`{}` has variables of the rotated domain but not exactly one peer \
                     variable naming their owner",
                    self.sys.automaton(i).name
                )));
            };
            vars.push(rv);
            owner.push(Some(*v));
        }
        let msgs = self
            .sys
            .messages
            .iter()
            .zip(&self.msg_codes)
            .map(|(name, c)| {
                c.1 == lo
                    && c.2 == n as u16
                    && !c.3
                    && self.sys.automata.iter().any(|a| {
                        a.messages
                            .iter()
                            .any(|(m, d)| m == name && *d == Some(Dom::Range(lo, hi)))
                    })
            })
            .collect();
        self.values = Some(ValueSym {
            lo,
            n: n as u8,
            vars,
            owner,
            msgs,
        });
        Ok(())
    }
}
