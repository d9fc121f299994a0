//! Value symmetry (`flotilla check --value-symmetry`) on packed keys: each member of the
//! symmetric group may have the values of one `Range` domain (the docking protocol's session
//! numbers 0, 1, 2) rotated, independently of the other members.
//!
//! # The reduction
//!
//! For a member `x` and `k` in `0..n`, `ρ_{x,k}` adds `k` (mod `n`, within `lo .. lo + n`) to
//! every value of the rotated domain that belongs to `x`: its variables of that domain, the
//! payloads of that domain in its channels (to and from outsiders), and an outsider's variables
//! of that domain while the outsider's owner variable (its one peer variable that may name a
//! member, the platform's `blocked_for`) names `x`. An outsider's variables of the domain while
//! the owner variable names *nobody* are *reset*: set to their initial values. The canonical
//! form of a state ([`Packed::normalise_values`], before the members are sorted) rotates each
//! member so that its first rotated variable holds `lo` and resets the ownerless outsider
//! variables; then the members are sorted as without value symmetry.
//!
//! Two states with the same canonical form are related by a composition of rotations, resets
//! and member permutations. The search is sound and complete for every verdict it gives
//! (invariants, `Reachable` goals, deadlocks, recoverability, `AlwaysReachable`) when that
//! relation is a bisimulation that preserves the properties:
//!
//! - properties: no property may read a rotated variable with `VarEq` (refused when the
//!   properties are compiled, `check_prepared`); state names, the other variables, the peer
//!   variables and channel emptiness are unchanged by rotations and resets;
//! - steps: a global step is one instance's local step (its local state and one event: a
//!   spontaneous event, or the head of one of its inbound channels) plus channel surgery (pop
//!   the head, append the sends, each queued / lost / duplicated / dropped by the channel's
//!   length, which no rotation changes). So it is enough that every *local* step commutes with
//!   every group element `g` (a rotation amount per member, and for an outsider whose owner
//!   variable names nobody any values of its rotated variables in place of the reset ones):
//!   `fire(g·ℓ, g·e) = g·fire(ℓ, e)` up to the reset, i.e. the same transition, the same next
//!   local state after normalising, and the same sends in the same order with the payloads
//!   rotated by the amount of the member they go to (a member's own sends: by its own amount).
//!   Spontaneous events carry no values, and the enabled ones must be the same at `g·ℓ`.
//!
//! That local condition is **checked, not assumed** ([`Packed::check_values`]): whenever the
//! search memoises a move (instance, local state, event), the same event is fired at every
//! image of the local state under the group (for an outsider, every combination of the
//! members' rotation amounts and, while its owner variable names nobody, every assignment of
//! its rotated variables), and any difference refuses the check with
//! [`Limit::ValueSymmetry`]. Every move the search uses is one it memoised, so the relation
//! is a bisimulation on every state the search meets. (The docking platform, for example,
//! compares a request's session with `sess` only when the sender is `blocked_for`, and never
//! reads `sess` while `blocked_for` is `Nobody`; a `Set(sess, Int(1))`, or a guard comparing a
//! payload with a literal, would be caught here.)
//!
//! With the duplicate filter (`--duplicate-filter`) a channel may also hold the content-less
//! copy code ([`Model::copy_code`]): every rotation fixes it (`code_rot` maps it to itself,
//! and the channel tables rotate the codes around it), and the step that discards it pops the
//! head and changes no local state, so it commutes with every group element without a check:
//! the same pop in the rotated state, whose head is the copy too.
//!
//! What the search explores is then the quotient of the states reachable from *any* rotation
//! of the initial state (the rotations of the initial state need not be reachable from it:
//! after a mover's first attempt its session is 1 while the platform has left `Indep` for
//! good). The verdicts are those of the initial state itself, because a rotation maps the
//! states reachable from the initial state onto those reachable from its image and preserves
//! the properties; BFS distances are those of the plain search (a counterexample is as short),
//! and the counterexample is rebuilt from the concrete initial state. The unreduced count (the
//! sum of orbit sizes) would count states reachable from the rotated initial states too, and is
//! not reported.

use super::*;
use crate::protocol::semantics::{NOBODY, Step};

/// No owner: the outsider's owner variable names nobody.
const NOBODY_POS: u8 = u8::MAX - 1;
/// The owner variable names a module outside the group: nothing rotates, nothing resets.
const OTHER_POS: u8 = u8::MAX;
/// Largest table per field or channel (entries per rotation amount).
const MAX_TABLE: usize = 1 << 20;
/// Largest number of group elements tried per memoised move.
const MAX_ELEMENTS: usize = 1 << 14;

/// Rotation tables on packed field values, built once per [`Packed`].
#[derive(Clone, Debug)]
pub(super) struct Values {
    sym: ValueSym,
    /// Group members (instances), in group order.
    members: Vec<u8>,
    /// Per instance: its position in `members` (`u8::MAX`: an outsider).
    pos: Vec<u8>,
    /// Per module: the position of its member (`u8::MAX`: not a member).
    pos_of_module: [u8; MAX_SYSTEM_MODULES],
    /// Per instance: field values (size of the tables below).
    nfv: Vec<usize>,
    /// Per member (instance index): the amount that brings its first rotated variable to `lo`,
    /// per field value.
    norm: Vec<Vec<u8>>,
    /// Per instance: `rot[k * nfv + fv]`, the field value with its rotated variables rotated
    /// by `k` (members: always; outsiders: all of their rotated variables).
    rot: Vec<Vec<u64>>,
    /// Per outsider with rotated variables: its owner's position per field value
    /// ([`NOBODY_POS`], [`OTHER_POS`]), and the field value with the variables reset.
    owner: Vec<Vec<u8>>,
    reset: Vec<Vec<u64>>,
    /// Outsiders with rotated variables.
    owners: Vec<usize>,
    /// Per member position: its channels to and from outsiders.
    chans: Vec<Vec<u8>>,
    /// Per channel: contents rotated by `k` (`k * n_contents + v`; empty for channels that no
    /// member is on).
    chan_rot: Vec<Vec<u64>>,
    chan_n: Vec<usize>,
    /// Global code rotated by `k`: `k * n_codes + code`.
    code_rot: Vec<u16>,
    n_codes: usize,
}

impl Values {
    fn rot_code(&self, code: u16, k: u8) -> u16 {
        self.code_rot[k as usize * self.n_codes + code as usize]
    }
}

/// `x` rotated by `k` within `lo .. lo + n`.
#[inline]
pub(super) fn rot_val(x: i8, k: u8, lo: i8, n: u8) -> i8 {
    let off = (x as i16 - lo as i16).rem_euclid(n as i16);
    (lo as i16 + (off + k as i16) % n as i16) as i8
}

/// Every global code rotated by each amount: `k * n_codes + code` (a duplicate copy has no
/// content: every rotation fixes it).
fn code_rotations(m: &Model, sym: &ValueSym) -> Result<Vec<u16>, VerifyError> {
    let (lo, n) = (sym.lo, sym.n);
    let n_codes = m.decode.len();
    let mut code_rot = vec![0u16; n as usize * n_codes];
    for k in 0..n {
        for c in 0..n_codes {
            let w = m.wire(c as u16);
            // A duplicate copy has no content: every rotation fixes it.
            let r = if c != 0 && !m.is_copy(c as u16) && sym.msgs[w.msg as usize] {
                m.code(crate::protocol::semantics::WireMessage {
                    msg: w.msg,
                    payload: rot_val(w.payload, k, lo, n),
                })?
            } else {
                c as u16
            };
            code_rot[k as usize * n_codes + c] = r;
        }
    }
    Ok(code_rot)
}

/// A refusal of value symmetry.
fn refuse(why: String) -> VerifyError {
    VerifyError::Limit(Limit::ValueSymmetry(why))
}

/// The per-instance rotation tables of [`Values`] (fields of the same names).
#[derive(Default)]
struct FieldTables {
    nfv: Vec<usize>,
    norm: Vec<Vec<u8>>,
    rot: Vec<Vec<u64>>,
    owner: Vec<Vec<u8>>,
    reset: Vec<Vec<u64>>,
    owners: Vec<usize>,
}

/// The per-channel rotation tables of [`Values`] (fields of the same names).
struct ChanTables {
    chans: Vec<Vec<u8>>,
    chan_rot: Vec<Vec<u64>>,
    chan_n: Vec<usize>,
}

/// The tables of one instance with rotated variables: `rot`, then `norm` (a member) or
/// `owner` and `reset` (an outsider).
struct InstRotation {
    rot: Vec<u64>,
    norm: Vec<u8>,
    owner: Vec<u8>,
    reset: Vec<u64>,
}

impl Packed {
    /// Build the rotation tables of `m.values` (no-op without value symmetry).
    pub(super) fn values_layout(&mut self, m: &Model) -> Result<(), VerifyError> {
        let Some(sym) = m.values.clone() else {
            return Ok(());
        };
        let g = &m.groups[0];
        let mut pos = vec![u8::MAX; m.n_inst];
        let mut pos_of_module = [u8::MAX; MAX_SYSTEM_MODULES];
        for (p, &x) in g.iter().enumerate() {
            pos[x as usize] = p as u8;
            pos_of_module[m.sys.instances[x as usize].binding.module as usize] = p as u8;
        }
        let n_codes = m.decode.len();
        let code_rot = code_rotations(m, &sym)?;
        let f = self.field_tables(m, &sym, &pos, &pos_of_module)?;
        let c = self.chan_tables(m, g, sym.n, &code_rot)?;
        self.values = Some(Box::new(Values {
            sym,
            members: g.clone(),
            pos,
            pos_of_module,
            nfv: f.nfv,
            norm: f.norm,
            rot: f.rot,
            owner: f.owner,
            reset: f.reset,
            owners: f.owners,
            chans: c.chans,
            chan_rot: c.chan_rot,
            chan_n: c.chan_n,
            code_rot,
            n_codes,
        }));
        Ok(())
    }

    /// The field tables of every instance ([`Packed::inst_rotation`] for those with rotated
    /// variables).
    fn field_tables(
        &self,
        m: &Model,
        sym: &ValueSym,
        pos: &[u8],
        pos_of_module: &[u8; MAX_SYSTEM_MODULES],
    ) -> Result<FieldTables, VerifyError> {
        let mut t = FieldTables {
            nfv: vec![0usize; m.n_inst],
            norm: vec![vec![]; m.n_inst],
            rot: vec![vec![]; m.n_inst],
            owner: vec![vec![]; m.n_inst],
            reset: vec![vec![]; m.n_inst],
            owners: vec![],
        };
        for (i, &p) in pos.iter().enumerate() {
            let l = &self.inst[i];
            let count = match l.codec {
                Some(c) => self.codecs[c].id_to_raw.len(),
                None if l.fw <= 20 => 1usize << l.fw,
                None => {
                    return Err(refuse(format!(
                        "the local field of `{}` is too wide for rotation tables",
                        m.sys.automaton(i).name
                    )));
                }
            };
            t.nfv[i] = count;
            if sym.vars[i].is_empty() {
                continue;
            }
            if count > MAX_TABLE {
                return Err(refuse(format!(
                    "`{}` has too many local states for rotation tables",
                    m.sys.automaton(i).name
                )));
            }
            let member = p != u8::MAX;
            let r = self.inst_rotation(m, sym, i, count, member, pos_of_module)?;
            t.rot[i] = r.rot;
            if member {
                t.norm[i] = r.norm;
            } else {
                t.owner[i] = r.owner;
                t.reset[i] = r.reset;
                t.owners.push(i);
            }
        }
        Ok(t)
    }

    /// The tables of instance `i` (`count` field values; a member of the group or not).
    fn inst_rotation(
        &self,
        m: &Model,
        sym: &ValueSym,
        i: usize,
        count: usize,
        member: bool,
        pos_of_module: &[u8; MAX_SYSTEM_MODULES],
    ) -> Result<InstRotation, VerifyError> {
        let (lo, n) = (sym.lo, sym.n);
        let rv = &sym.vars[i];
        let a = m.sys.automaton(i);
        let name = a.name.clone();
        let field_of = |p: &Packed, x: &Instance, fallback: u64| -> Result<u64, VerifyError> {
            match p.encode_local(i, x).ok().and_then(|raw| p.fv_of(i, raw)) {
                Some(v) => Ok(v),
                None if p.inst[i].codec.is_none() => Ok(fallback),
                None => Err(refuse(format!(
                    "a rotated local state of `{name}` is outside its local closure"
                ))),
            }
        };
        let mut r = vec![0u64; n as usize * count];
        let mut nm = vec![0u8; if member { count } else { 0 }];
        let mut ow = vec![0u8; if member { 0 } else { count }];
        let mut rs = vec![0u64; if member { 0 } else { count }];
        for fv in 0..count {
            let x = self.decode_local(i, self.raw_of(i, fv as u64));
            for k in 0..n {
                let mut y = x;
                for &v in rv {
                    y.vars[v as usize] = rot_val(x.vars[v as usize], k, lo, n);
                }
                r[k as usize * count + fv] = if k == 0 {
                    fv as u64
                } else {
                    field_of(self, &y, fv as u64)?
                };
            }
            if member {
                let off = (x.vars[rv[0] as usize] as i16 - lo as i16).rem_euclid(n as i16);
                nm[fv] = ((n as i16 - off) % n as i16) as u8;
            } else {
                let ov = sym.owner[i].map_or(NOBODY, |v| x.vars[v as usize]);
                ow[fv] = if ov == NOBODY {
                    NOBODY_POS
                } else if ov >= 0 && pos_of_module[ov as usize] != u8::MAX {
                    pos_of_module[ov as usize]
                } else {
                    OTHER_POS
                };
                let mut y = x;
                if ow[fv] == NOBODY_POS {
                    for &v in rv {
                        y.vars[v as usize] = a.vars[v as usize].init;
                    }
                }
                rs[fv] = field_of(self, &y, fv as u64)?;
            }
        }
        Ok(InstRotation {
            rot: r,
            norm: nm,
            owner: ow,
            reset: rs,
        })
    }

    /// The tables of the members' channels to and from outsiders: their contents rotated by
    /// each amount (`code_rot`: the global codes rotated).
    fn chan_tables(
        &self,
        m: &Model,
        g: &[u8],
        n: u8,
        code_rot: &[u16],
    ) -> Result<ChanTables, VerifyError> {
        let n_codes = m.decode.len();
        let mut chans = vec![vec![]; g.len()];
        let mut chan_rot = vec![vec![]; m.chans.len()];
        let mut chan_n = vec![0usize; m.chans.len()];
        for (p, &x) in g.iter().enumerate() {
            let (outs, ins) = &m.key_chans[x as usize];
            chans[p] = outs.iter().chain(ins).copied().collect();
        }
        for c in chans.iter().flatten() {
            let c = *c as usize;
            let q = self.chan_codecs[c];
            let count = q.off[q.cap as usize + 1] as usize;
            if count > MAX_TABLE {
                return Err(refuse(format!(
                    "channel {c} has too many contents for rotation tables"
                )));
            }
            let mut t = vec![0u64; n as usize * count];
            for v in 0..count {
                for k in 0..n {
                    let mut x = v as u64;
                    let mut out = 0u64;
                    while x != 0 {
                        let (head, rest) = q.pop(x);
                        let code =
                            code_rot[k as usize * n_codes + self.alpha[c][head as usize] as usize];
                        let local = self.to_local[c].get(code as usize).copied().unwrap_or(0);
                        if local == 0 {
                            return Err(refuse(format!(
                                "a rotated message is outside the alphabet of channel {c}"
                            )));
                        }
                        out = q.push(out, local as u64);
                        x = rest;
                    }
                    t[k as usize * count + v] = out;
                }
            }
            chan_rot[c] = t;
            chan_n[c] = count;
        }
        Ok(ChanTables {
            chans,
            chan_rot,
            chan_n,
        })
    }

    /// Rotate every member so that its first rotated variable holds the domain's lowest value
    /// (with its channels and the outsider variables it owns), and reset the outsider
    /// variables whose owner variable names nobody: the value-symmetry part of the canonical
    /// form (no-op without value symmetry).
    #[inline(always)]
    pub(super) fn normalise_values(&self, key: &mut [u64]) {
        if let Some(v) = &self.values {
            self.normalise_values_with(v, key);
        }
    }

    /// [`Packed::normalise_values`] with the tables (kept out of line: the common path, without
    /// value symmetry, is one test).
    #[inline(never)]
    fn normalise_values_with(&self, v: &Values, key: &mut [u64]) {
        for (p, &x) in v.members.iter().enumerate() {
            let x = x as usize;
            let f = self.inst[x].field;
            let fv = f.get(key) as usize;
            let k = v.norm[x][fv];
            if k == 0 {
                continue;
            }
            f.set(key, v.rot[x][k as usize * v.nfv[x] + fv]);
            for &c in &v.chans[p] {
                let c = c as usize;
                let cf = self.ch[c];
                let cv = cf.get(key) as usize;
                if cv != 0 {
                    cf.set(key, v.chan_rot[c][k as usize * v.chan_n[c] + cv]);
                }
            }
            for &o in &v.owners {
                let of = self.inst[o].field;
                let ov = of.get(key) as usize;
                if v.owner[o][ov] == p as u8 {
                    of.set(key, v.rot[o][k as usize * v.nfv[o] + ov]);
                }
            }
        }
        for &o in &v.owners {
            let of = self.inst[o].field;
            let ov = of.get(key) as usize;
            if v.owner[o][ov] == NOBODY_POS {
                of.set(key, v.reset[o][ov]);
            }
        }
    }

    /// Check that the memoised move of instance `i` in local state `x` on event `ev` (with a
    /// (module, global code): the reception of that code from that module; otherwise a
    /// spontaneous event), whose result is `step`, commutes with every element of the value-symmetry
    /// group (module docs); with `spont` (the spontaneous events enabled at `x`), also that
    /// the same ones are enabled at every image of `x`; without `ev`, only that. No-op without
    /// value symmetry.
    pub(super) fn check_values(
        &self,
        m: &Model,
        i: usize,
        x: &Instance,
        ev: Option<(&Event, Option<(u8, u16)>)>,
        step: &Step,
        spont: Option<&[Event]>,
    ) -> Result<(), VerifyError> {
        let Some(v) = &self.values else {
            return Ok(());
        };
        let me = v.pos[i];
        let nmem = v.members.len();
        let mut c = Commute {
            m,
            v,
            i,
            rv: &v.sym.vars[i],
            me,
            nmem,
            lo: v.sym.lo,
            n: v.sym.n,
            name: &m.sys.automaton(i).name,
            x,
            recv: ev.and_then(|e| e.1),
            ev: ev.map(|e| e.0),
            step,
            spont,
            want_next: step.next,
            free: false,
        };
        let n = c.n;
        // Group elements: a rotation amount per member (a member's own step: only its own
        // amount matters) and, for an ownerless outsider, values for its rotated variables.
        let mut want_next = step.next;
        c.reset(&mut want_next);
        c.want_next = want_next;
        let dims = if me != u8::MAX { 1 } else { nmem };
        let elements = (n as usize).saturating_pow(dims as u32);
        // Assignments of the rotated variables of an ownerless outsider.
        c.free = me == u8::MAX && c.owner_of(x) == NOBODY_POS;
        let assignments = if c.free {
            (n as usize).saturating_pow(c.rv.len() as u32)
        } else {
            1
        };
        if elements.saturating_mul(assignments) > MAX_ELEMENTS {
            return c.fail("too many group elements to check");
        }
        let mut evs = vec![];
        let mut ks = vec![0u8; nmem];
        for e in 0..elements {
            let mut r = e;
            if me != u8::MAX {
                ks[me as usize] = (r % n as usize) as u8;
            } else {
                for k in ks.iter_mut() {
                    *k = (r % n as usize) as u8;
                    r /= n as usize;
                }
            }
            for a in 0..assignments {
                if e == 0 && a == 0 {
                    continue;
                }
                c.check_image(&ks, a, &mut evs)?;
            }
        }
        Ok(())
    }
}

/// One memoised move under check by [`Packed::check_values`]: instance `i` in local state `x`
/// (its rotated variables `rv`, its position `me` in the group, `u8::MAX` for an outsider),
/// the event, the result `step`, and the spontaneous events enabled at `x`.
struct Commute<'a> {
    m: &'a Model,
    v: &'a Values,
    i: usize,
    rv: &'a [u8],
    me: u8,
    nmem: usize,
    lo: i8,
    n: u8,
    name: &'a str,
    x: &'a Instance,
    recv: Option<(u8, u16)>,
    ev: Option<&'a Event>,
    step: &'a Step,
    spont: Option<&'a [Event]>,
    /// `step.next`, reset.
    want_next: Instance,
    /// An ownerless outsider: every assignment of its rotated variables is tried.
    free: bool,
}

impl Commute<'_> {
    fn fail(&self, what: &str) -> Result<(), VerifyError> {
        Err(VerifyError::Limit(Limit::ValueSymmetry(format!(
            "a step of `{name}` ({what}) does not commute with rotating the values; \
             check without --value-symmetry",
            name = self.name
        ))))
    }

    /// The position of the member that owns `y`'s rotated variables.
    fn owner_of(&self, y: &Instance) -> u8 {
        let v = self.v;
        match v.sym.owner[self.i] {
            Some(ov) if !self.rv.is_empty() => {
                let o = y.vars[ov as usize];
                if o == NOBODY {
                    NOBODY_POS
                } else if o >= 0 && v.pos_of_module[o as usize] != u8::MAX {
                    v.pos_of_module[o as usize]
                } else {
                    OTHER_POS
                }
            }
            _ => OTHER_POS,
        }
    }

    fn reset(&self, y: &mut Instance) {
        if self.owner_of(y) == NOBODY_POS {
            for &r in self.rv {
                y.vars[r as usize] = self.m.sys.automaton(self.i).vars[r as usize].init;
            }
        }
    }

    /// The group element `ks` applied to a local state of the instance.
    fn apply(&self, y: &Instance, ks: &[u8]) -> Instance {
        let k = if self.me != u8::MAX {
            ks[self.me as usize]
        } else {
            match self.owner_of(y) {
                p if (p as usize) < self.nmem => ks[p as usize],
                _ => 0,
            }
        };
        let mut z = *y;
        for &r in self.rv {
            z.vars[r as usize] = rot_val(y.vars[r as usize], k, self.lo, self.n);
        }
        z
    }

    fn amount_to(&self, to: u8, ks: &[u8]) -> u8 {
        if self.me != u8::MAX {
            return ks[self.me as usize];
        }
        match self.v.pos_of_module.get(to as usize) {
            Some(&p) if p != u8::MAX => ks[p as usize],
            _ => 0,
        }
    }

    fn sends_of(&self, s: &Step, ks: Option<&[u8]>) -> Result<Vec<(u8, u16)>, VerifyError> {
        let mut out = vec![];
        self.m.for_each_send(self.i, &s.outputs, |to, code| {
            let code = match ks {
                Some(ks) => self.v.rot_code(code, self.amount_to(to, ks)),
                None => code,
            };
            out.push((to, code));
            Ok(())
        })?;
        Ok(out)
    }

    /// Compare the move with its image under the group element `ks` (and assignment `a` of
    /// the rotated variables of an ownerless outsider).
    fn check_image(&self, ks: &[u8], a: usize, evs: &mut Vec<Event>) -> Result<(), VerifyError> {
        let (m, v, i, n) = (self.m, self.v, self.i, self.n);
        let mut y = self.apply(self.x, ks);
        if self.free {
            let mut r = a;
            for &rvar in self.rv {
                y.vars[rvar as usize] = (self.lo as i16 + (r % n as usize) as i16) as i8;
                r /= n as usize;
            }
        }
        let ev2 = match self.recv {
            Some((from, code)) => {
                let k = if self.me != u8::MAX {
                    ks[self.me as usize]
                } else {
                    match v.pos_of_module.get(from as usize) {
                        Some(&p) if p != u8::MAX => ks[p as usize],
                        _ => 0,
                    }
                };
                match m.sys.receive_event(i, from, m.wire(v.rot_code(code, k))) {
                    Some(e2) => e2,
                    None => return self.fail("a rotated message is unknown"),
                }
            }
            None => match self.ev {
                Some(e) => *e,
                None => Event::Timeout(TimerId(0)), // not fired: only the events are compared
            },
        };
        if let Some(sp) = self.spont {
            evs.clear();
            m.sys.automaton(i).spontaneous_events(&y, evs);
            if evs.as_slice() != sp {
                return self.fail("the spontaneous events enabled differ");
            }
        }
        if self.ev.is_none() {
            return Ok(());
        }
        let s2 = m.sys.fire(i, &y, &ev2);
        if s2.transition != self.step.transition {
            return self.fail("another transition fires");
        }
        let mut got = s2.next;
        self.reset(&mut got);
        let mut want = self.apply(&self.want_next, ks);
        self.reset(&mut want);
        if got != want {
            return self.fail("the next local states differ");
        }
        if self.sends_of(&s2, None)? != self.sends_of(self.step, Some(ks))? {
            return self.fail("the sends differ");
        }
        Ok(())
    }
}
