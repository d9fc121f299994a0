//! The checker's transition system: instances + bounded FIFO channels, message codes,
//! successor enumeration with labels, and the symmetric groups (canonicalisation itself works on
//! packed keys, in `packed.rs`).
//!
//! Semantics (see `docs/model-checking.md`):
//! - a global step is one instance reacting to one event: a spontaneous event (a running
//!   timer's time-out, or a supervisor / operator / condition trigger of its current state), or
//!   the message at the head of one of its inbound channels (consumed even when ignored);
//! - the step's sends are appended to the per ordered pair FIFO channel; each send is, as a
//!   nondeterministic choice, queued, lost (`lossy`) or queued twice (`duplicating`);
//! - a send into a full channel is dropped (`Overflow`), in lossless mode too: capacity is the
//!   buffer of a real link, and blocking the sender would add deadlocks that a real link does
//!   not have;
//! - with the duplicate filter (`NetOptions::duplicate_filter`), the second copy of a
//!   duplicated send is queued as the content-less code [`Model::copy_code`], and the receiver
//!   has one more step whenever a copy heads one of its inbound channels: it pops the copy
//!   and changes nothing else ([`Cause::Discard`]).

use crate::protocol::semantics::{
    Act, DestC, Dom, Event, Instance, MAX_SYSTEM_MODULES, Output, System, WireMessage,
};

use super::VerifyError;
use super::error::{Internal, Limit};

/// Maximum instances in a checked system.
pub const MAX_INST: usize = 8;
/// Maximum channels.
pub const MAX_CH: usize = 16;
/// Maximum channel capacity.
pub const MAX_CAP: usize = 4;
/// Maximum sends (after broadcast expansion) of one step.
pub const MAX_SENDS: usize = 16;
/// Maximum nondeterministic network outcomes of one step.
const MAX_COMBOS: usize = 4096;

/// One FIFO channel: message codes (1-based, see [`Model::code`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Chan {
    /// Number of queued messages.
    pub len: u8,
    /// Queued codes, head first.
    pub items: [u16; MAX_CAP],
}

/// An unpacked global state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct State {
    /// Instance states (only the first `n_inst` are used).
    pub inst: [Instance; MAX_INST],
    /// Channels (only the first `n_ch` are used).
    pub ch: [Chan; MAX_CH],
}

/// What happened to one send.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Fate {
    /// Appended to the channel.
    Queued,
    /// Lost by the network.
    Lost,
    /// Appended twice (the network duplicated it).
    Duplicated,
    /// Dropped: the channel was full.
    Overflow,
    /// Dropped: no instance runs on the receiving module.
    NoReceiver,
}

/// What caused a step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cause {
    /// A spontaneous event.
    Spont(Event),
    /// The head of channel `ch`, code `code`, was consumed.
    Recv {
        /// Channel.
        ch: u8,
        /// Message code.
        code: u16,
    },
    /// The head of channel `ch` was a duplicate copy and the receiver's duplicate filter
    /// discarded it (`--duplicate-filter`): nothing else changed.
    Discard {
        /// Channel.
        ch: u8,
    },
}

/// A labelled step.
#[derive(Clone, Copy, Debug)]
pub struct Label {
    /// Moving instance.
    pub inst: u8,
    /// Trigger.
    pub cause: Cause,
    /// Transition fired (None: ignored).
    pub transition: Option<u16>,
    /// Number of sends.
    pub nsend: u8,
    /// Sends: (receiving module, code, fate).
    pub sends: [(u8, u16, Fate); MAX_SENDS],
}

/// Network options of the model.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NetOptions {
    /// Channel capacity (messages per ordered pair).
    pub capacity: usize,
    /// A send may be lost.
    pub lossy: bool,
    /// A send may be duplicated.
    pub duplicating: bool,
    /// The receivers' duplicate filter (`--duplicate-filter`, needs `duplicating`): the
    /// second copy of a duplicated send is queued as a content-less copy, which its receiver
    /// discards.
    pub duplicate_filter: bool,
}

/// The transition system.
#[derive(Clone, Debug)]
pub struct Model {
    /// The bound automata.
    pub sys: System,
    /// Number of instances.
    pub n_inst: usize,
    /// Channels as (from instance, to instance).
    pub chans: Vec<(u8, u8)>,
    /// `chan_idx[from][to]` (u8::MAX: none).
    pub(super) chan_idx: Vec<[u8; MAX_INST]>,
    /// Inbound channels per instance.
    pub(super) inbound: Vec<Vec<u8>>,
    /// Instance of each module (u8::MAX: none).
    pub(super) inst_of_module: [u8; MAX_SYSTEM_MODULES],
    /// Network options.
    pub net: NetOptions,
    /// Per global message: (first code, lowest payload, number of payload values, payload is a
    /// module identity).
    pub(super) msg_codes: Vec<(u16, i8, u16, bool)>,
    /// Code → wire message.
    pub(super) decode: Vec<WireMessage>,
    /// Symmetric groups of instances (each sorted ascending), when symmetry is on.
    pub groups: Vec<Vec<u8>>,
    /// Per instance, variable indices whose domain is a module identity.
    pub(super) peer_vars: Vec<Vec<u8>>,
    /// Per group member: its channels to, then from, instances outside its group.
    pub(super) key_chans: Vec<(Vec<u8>, Vec<u8>)>,
    /// Per group: (outsider instance, peer variable) pairs that may name a member.
    pub(super) outsider_refs: Vec<Vec<(u8, u8)>>,
    /// Value symmetry (`--value-symmetry`, [`Model::value_symmetry`]): which variables and
    /// payloads rotate (`None`: off).
    pub values: Option<ValueSym>,
    /// The code of a duplicate copy (`--duplicate-filter`; `u16::MAX`: off), one past the
    /// message codes: no content, never handed to an automaton ([`Model::copy_code`]).
    pub(super) copy: u16,
}

/// What value symmetry rotates (`flotilla check --value-symmetry`; the argument and the
/// checks are in `packed/values.rs`): the values `lo .. lo + n` of one `Range` domain, per
/// member of the symmetric group independently: every variable of the members with that
/// domain, the payloads of that domain on the member's channels, and each outsider's
/// variables of that domain while the outsider's owner variable names the member.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ValueSym {
    /// Lowest value of the rotated domain.
    pub lo: i8,
    /// Number of values (≥ 2).
    pub n: u8,
    /// Per instance: its rotated variables (members: every variable of the domain; an
    /// outsider: its variables of the domain, which belong to the member its owner variable
    /// names, and are reset to their initial values while it names nobody).
    pub vars: Vec<Vec<u8>>,
    /// Per instance: the peer variable that names the owner of an outsider's rotated
    /// variables (`None` for members and for outsiders without rotated variables).
    pub owner: Vec<Option<u8>>,
    /// Per global message: does its payload rotate (its payload domain is the rotated one)?
    pub msgs: Vec<bool>,
}

/// The wire message behind [`Model::copy_code`]: a message id no system has (receiving it
/// yields no event), never shown as a message.
const COPY_WIRE: WireMessage = WireMessage {
    msg: u16::MAX,
    payload: 0,
};

pub(super) fn dom_values(d: &Dom, n_modules: usize) -> (i8, u16, bool) {
    match d {
        Dom::Bool => (0, 2, false),
        Dom::Range(lo, hi) => (*lo, (*hi as i16 - *lo as i16 + 1) as u16, false),
        Dom::Enum(s) => (0, s.len().max(1) as u16, false),
        Dom::Peer(_) => (-1, n_modules as u16 + 1, true),
    }
}

/// Refuse a system or network the packed state cannot hold.
fn check_limits(sys: &System, net: &NetOptions) -> Result<(), VerifyError> {
    let n = sys.instances.len();
    if n == 0 || n > MAX_INST {
        return Err(VerifyError::Limit(Limit::Instances(n)));
    }
    if net.capacity == 0 || net.capacity > MAX_CAP {
        return Err(VerifyError::Limit(Limit::Capacity(net.capacity)));
    }
    if net.duplicate_filter && !net.duplicating {
        return Err(VerifyError::Limit(Limit::DuplicateFilterNeedsDuplicating));
    }
    for i in 0..n {
        let a = sys.automaton(i);
        if a.timers.len() > 16 || a.vars.len() > 8 || a.states.len() > 64 {
            return Err(VerifyError::Limit(Limit::Automaton(a.name.clone())));
        }
    }
    Ok(())
}

/// The may-send relation between instances, `can[from][to]` (fixpoint: `Sender` answers
/// whoever may send to us).
fn may_send(sys: &System, inst_of_module: &[u8; MAX_SYSTEM_MODULES]) -> Vec<[bool; MAX_INST]> {
    let n = sys.instances.len();
    let mut can = vec![[false; MAX_INST]; n];
    loop {
        let mut changed = false;
        for i in 0..n {
            let a = sys.automaton(i);
            let b = &sys.instances[i].binding;
            for t in &a.transitions {
                for act in &t.actions {
                    let Act::Send { to, .. } = act else { continue };
                    let mut dests: Vec<u8> = vec![];
                    match *to {
                        DestC::Peer(s) => dests.push(b.peers[s as usize]),
                        DestC::Role(r) => dests.extend(b.recipients(r)),
                        DestC::Var(v) => {
                            if let Dom::Peer(r) = a.vars[v as usize].dom {
                                dests.extend(b.recipients(r));
                            }
                        }
                        DestC::Sender => {
                            for (j, row) in can.iter().enumerate() {
                                if row[i] {
                                    dests.push(sys.instances[j].module);
                                }
                            }
                        }
                    }
                    for m in dests {
                        let j = inst_of_module[m as usize];
                        if j != u8::MAX && j as usize != i && !can[i][j as usize] {
                            can[i][j as usize] = true;
                            changed = true;
                        }
                    }
                }
            }
        }
        if !changed {
            return can;
        }
    }
}

/// Channels of the may-send relation `can`, ordered by receiver then sender: the channels
/// (from, to), the channel index of each pair (`u8::MAX`: none) and each instance's inbound
/// channels.
#[allow(clippy::type_complexity)]
fn channels(
    can: &[[bool; MAX_INST]],
) -> Result<(Vec<(u8, u8)>, Vec<[u8; MAX_INST]>, Vec<Vec<u8>>), VerifyError> {
    let n = can.len();
    let mut chans = vec![];
    let mut chan_idx = vec![[u8::MAX; MAX_INST]; n];
    let mut inbound = vec![vec![]; n];
    for to in 0..n {
        for (from, row) in can.iter().enumerate() {
            if row[to] {
                if chans.len() >= MAX_CH {
                    return Err(VerifyError::Limit(Limit::Channels));
                }
                chan_idx[from][to] = chans.len() as u8;
                inbound[to].push(chans.len() as u8);
                chans.push((from as u8, to as u8));
            }
        }
    }
    Ok((chans, chan_idx, inbound))
}

/// Message codes: per global message its first code, lowest payload, number of payload
/// values and whether the payload is a peer; and the wire message of each code (code 0: an
/// empty slot).
#[allow(clippy::type_complexity)]
fn message_codes(sys: &System) -> (Vec<(u16, i8, u16, bool)>, Vec<WireMessage>) {
    let nm = sys.modules.len();
    let mut msg_codes = vec![];
    let mut decode = vec![WireMessage { msg: 0, payload: 0 }]; // code 0 = empty
    for (g, name) in sys.messages.iter().enumerate() {
        let mut lo = 0i8;
        let mut cnt = 1u16;
        let mut peer = false;
        let mut first = true;
        for a in &sys.automata {
            if let Some((_, Some(d))) = a.messages.iter().find(|m| &m.0 == name) {
                let (l, c, p) = dom_values(d, nm);
                let hi = l as i16 + c as i16 - 1;
                if first {
                    (lo, cnt, peer) = (l, c, p);
                    first = false;
                } else {
                    let nlo = lo.min(l);
                    let nhi = (lo as i16 + cnt as i16 - 1).max(hi);
                    lo = nlo;
                    cnt = (nhi - nlo as i16 + 1) as u16;
                    peer |= p;
                }
            }
        }
        msg_codes.push((decode.len() as u16, lo, cnt, peer));
        for k in 0..cnt {
            decode.push(WireMessage {
                msg: g as u16,
                payload: (lo as i16 + k as i16) as i8,
            });
        }
    }
    (msg_codes, decode)
}

impl Model {
    /// Build the model of `sys` (every module must run an instance or be a silent receiver).
    pub fn new(sys: System, net: NetOptions, symmetry: bool) -> Result<Model, VerifyError> {
        let n = sys.instances.len();
        check_limits(&sys, &net)?;
        let mut inst_of_module = [u8::MAX; MAX_SYSTEM_MODULES];
        for (i, b) in sys.instances.iter().enumerate() {
            inst_of_module[b.module as usize] = i as u8;
        }
        let can = may_send(&sys, &inst_of_module);
        let (chans, chan_idx, inbound) = channels(&can)?;
        let (msg_codes, mut decode) = message_codes(&sys);
        // The duplicate copy: one code past the messages, with a wire message no automaton
        // knows (docs/model-checking.md, "The system that is checked").
        let copy = if net.duplicate_filter {
            decode.push(COPY_WIRE);
            (decode.len() - 1) as u16
        } else {
            u16::MAX
        };
        let peer_vars: Vec<Vec<u8>> = (0..n)
            .map(|i| {
                sys.automaton(i)
                    .vars
                    .iter()
                    .enumerate()
                    .filter(|v| matches!(v.1.dom, Dom::Peer(_)))
                    .map(|v| v.0 as u8)
                    .collect()
            })
            .collect();
        let mut m = Model {
            sys,
            n_inst: n,
            chans,
            chan_idx,
            inbound,
            inst_of_module,
            net,
            msg_codes,
            decode,
            groups: vec![],
            peer_vars,
            key_chans: vec![],
            outsider_refs: vec![],
            values: None,
            copy,
        };
        if symmetry {
            m.add_symmetry();
        }
        Ok(m)
    }

    /// The symmetric groups, each member's channels to and from outsiders (its key
    /// channels) and the outsiders' peer variables that may name a member.
    fn add_symmetry(&mut self) {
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
    fn symmetric_groups(&self) -> Vec<Vec<u8>> {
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
                .map(|&i| self.sys.instances[i as usize].module)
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

    /// The code of a duplicate copy in the channels (`--duplicate-filter`; `None`: the filter
    /// is off). It has no content: what matters about a copy is that it takes a slot and
    /// that its receiver discards it, never what it copies.
    pub fn copy_code(&self) -> Option<u16> {
        (self.copy != u16::MAX).then_some(self.copy)
    }

    /// Is `code` a duplicate copy (`--duplicate-filter`)?
    #[inline]
    pub fn is_copy(&self, code: u16) -> bool {
        code == self.copy
    }

    /// Message code of a wire message.
    pub fn code(&self, w: WireMessage) -> Result<u16, VerifyError> {
        let (base, lo, cnt, _) = *self
            .msg_codes
            .get(w.msg as usize)
            .ok_or(VerifyError::Internal(Internal::MessageId(w.msg)))?;
        let k = w.payload as i16 - lo as i16;
        if k < 0 || k >= cnt as i16 {
            return Err(VerifyError::Internal(Internal::Payload {
                message: self.sys.messages[w.msg as usize].clone(),
                payload: w.payload,
            }));
        }
        Ok(base + k as u16)
    }

    /// Wire message of a code.
    pub fn wire(&self, code: u16) -> WireMessage {
        self.decode[code as usize]
    }

    /// Instance running on module `m`, if any.
    pub fn inst_of(&self, m: u8) -> Option<usize> {
        let i = *self.inst_of_module.get(m as usize)?;
        (i != u8::MAX).then_some(i as usize)
    }

    /// The initial state.
    pub fn initial(&self) -> State {
        let mut s = State {
            inst: [Instance::default(); MAX_INST],
            ch: [Chan::default(); MAX_CH],
        };
        for (i, x) in self.sys.initial().into_iter().enumerate() {
            s.inst[i] = x;
        }
        s
    }

    /// Are all channels empty?
    pub fn channels_empty(&self, s: &State) -> bool {
        s.ch[..self.chans.len()].iter().all(|c| c.len == 0)
    }

    /// Every instance in a home state (an automaton without home states: its initial state),
    /// and every channel empty.
    pub fn is_home(&self, s: &State) -> bool {
        self.channels_empty(s)
            && (0..self.n_inst).all(|i| {
                let a = self.sys.automaton(i);
                let st = s.inst[i].state;
                if a.home_states.iter().any(|&h| h) {
                    a.home_states[st as usize]
                } else {
                    st == a.initial
                }
            })
    }

    /// Every instance in a final or home state and every channel empty (a state allowed to
    /// have no successor).
    pub fn is_final(&self, s: &State) -> bool {
        self.channels_empty(s)
            && (0..self.n_inst).all(|i| {
                let a = self.sys.automaton(i);
                let st = s.inst[i].state as usize;
                a.final_states[st] || a.home_states[st]
            })
    }

    /// Enumerate the successors of `s`, calling `f(label, successor)` for each.
    pub fn successors<F: FnMut(&Label, &State)>(
        &self,
        s: &State,
        evs: &mut Vec<Event>,
        mut f: F,
    ) -> Result<(), VerifyError> {
        for i in 0..self.n_inst {
            let inst = s.inst[i];
            let a = self.sys.automaton(i);
            evs.clear();
            a.spontaneous_events(&inst, evs);
            for ev in evs.iter() {
                let step = self.sys.fire(i, &inst, ev);
                if step.transition.is_none() && step.next == inst {
                    continue;
                }
                let mut s1 = *s;
                s1.inst[i] = step.next;
                self.emit(
                    i,
                    Cause::Spont(*ev),
                    step.transition,
                    &step.outputs,
                    &s1,
                    &mut f,
                )?;
            }
            for &c in &self.inbound[i] {
                let ch = &s.ch[c as usize];
                if ch.len == 0 {
                    continue;
                }
                let code = ch.items[0];
                let mut s1 = *s;
                {
                    let q = &mut s1.ch[c as usize];
                    q.items.copy_within(1.., 0);
                    q.items[MAX_CAP - 1] = 0;
                    q.len -= 1;
                }
                let empty = Default::default();
                if self.is_copy(code) {
                    // The duplicate filter discards the copy: the automaton never sees it.
                    self.emit(i, Cause::Discard { ch: c }, None, &empty, &s1, &mut f)?;
                    continue;
                }
                let from = self.sys.instances[self.chans[c as usize].0 as usize].module;
                let cause = Cause::Recv { ch: c, code };
                match self.sys.receive_event(i, from, self.wire(code)) {
                    None => self.emit(i, cause, None, &empty, &s1, &mut f)?,
                    Some(ev) => {
                        let step = self.sys.fire(i, &inst, &ev);
                        s1.inst[i] = step.next;
                        self.emit(i, cause, step.transition, &step.outputs, &s1, &mut f)?;
                    }
                }
            }
        }
        Ok(())
    }

    /// The channel from instance `i` to module `to` (`None`: no instance runs there, the
    /// message is dropped); a send the channel analysis did not foresee is an internal error.
    pub(super) fn channel_to(&self, i: usize, to: u8) -> Result<Option<u8>, VerifyError> {
        let Some(j) = self.inst_of(to) else {
            return Ok(None);
        };
        match self.chan_idx[i][j] {
            u8::MAX => Err(VerifyError::Internal(Internal::Channel {
                from: self.sys.modules[self.sys.instances[i].module as usize].clone(),
                to: self.sys.modules[to as usize].clone(),
            })),
            c => Ok(Some(c)),
        }
    }

    /// The sends of a step's `outputs` as (receiving module, message code), broadcasts
    /// expanded in ascending module order, in action order; more than [`MAX_SENDS`] is an error.
    pub(super) fn for_each_send(
        &self,
        i: usize,
        outputs: &crate::protocol::semantics::ActionOutputs,
        mut f: impl FnMut(u8, u16) -> Result<(), VerifyError>,
    ) -> Result<(), VerifyError> {
        let b = &self.sys.instances[i];
        let mut n = 0;
        let mut one = |to: u8, msg: u8, payload: i8| {
            if n >= MAX_SENDS {
                return Err(VerifyError::Limit(Limit::Sends));
            }
            n += 1;
            let code = self.code(WireMessage {
                msg: b.to_global[msg as usize],
                payload,
            })?;
            f(to, code)
        };
        for o in outputs.as_slice() {
            match *o {
                Output::Send { msg, to, payload } => one(to, msg, payload)?,
                Output::Broadcast { msg, role, payload } => {
                    for to in b.binding.recipients(role) {
                        one(to, msg, payload)?;
                    }
                }
                _ => {}
            }
        }
        Ok(())
    }

    pub(super) fn emit<F: FnMut(&Label, &State)>(
        &self,
        i: usize,
        cause: Cause,
        transition: Option<u16>,
        outputs: &crate::protocol::semantics::ActionOutputs,
        s1: &State,
        f: &mut F,
    ) -> Result<(), VerifyError> {
        let mut label = Label {
            inst: i as u8,
            cause,
            transition,
            nsend: 0,
            sends: [(0, 0, Fate::Queued); MAX_SENDS],
        };
        self.for_each_send(i, outputs, |to, code| {
            label.sends[label.nsend as usize] = (to, code, Fate::Queued);
            label.nsend += 1;
            Ok(())
        })?;
        let n = label.nsend as usize;
        if n == 0 {
            f(&label, s1);
            return Ok(());
        }
        let mut opts = [Fate::Queued; 3];
        let mut r = 1;
        if self.net.lossy {
            opts[r] = Fate::Lost;
            r += 1;
        }
        if self.net.duplicating {
            opts[r] = Fate::Duplicated;
            r += 1;
        }
        let mut combos = 1usize;
        for _ in 0..n {
            combos = combos.saturating_mul(r);
        }
        if combos > MAX_COMBOS {
            return Err(VerifyError::Limit(Limit::NetworkOutcomes(combos)));
        }
        for mut combo in 0..combos {
            let mut s2 = *s1;
            let mut l = label;
            for k in 0..n {
                let choice = opts[combo % r];
                combo /= r;
                let (to, code, _) = l.sends[k];
                let fate = match self.channel_to(i, to)? {
                    None => Fate::NoReceiver,
                    Some(c) => {
                        let q = &mut s2.ch[c as usize];
                        let cap = self.net.capacity as u8;
                        match choice {
                            Fate::Lost => Fate::Lost,
                            _ if q.len >= cap => Fate::Overflow,
                            Fate::Duplicated if q.len + 2 <= cap => {
                                q.items[q.len as usize] = code;
                                // With the duplicate filter the second copy is a copy.
                                q.items[q.len as usize + 1] = if self.net.duplicate_filter {
                                    self.copy
                                } else {
                                    code
                                };
                                q.len += 2;
                                Fate::Duplicated
                            }
                            _ => {
                                q.items[q.len as usize] = code;
                                q.len += 1;
                                Fate::Queued
                            }
                        }
                    }
                };
                l.sends[k].2 = fate;
            }
            f(&l, &s2);
        }
        Ok(())
    }

    /// Re-encode a message code with its module-identity payload mapped by `map`.
    pub(super) fn remap_code(&self, code: u16, map: &[u8; MAX_SYSTEM_MODULES]) -> u16 {
        if self.is_copy(code) {
            return code; // no content, nothing to remap
        }
        let w = self.decode[code as usize];
        let (base, lo, _, peer) = self.msg_codes[w.msg as usize];
        if !peer || w.payload < 0 {
            return code;
        }
        let p = map[w.payload as usize] as i16;
        base + (p - lo as i16) as u16
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::verify::{CheckOptions, prepare};

    fn model(k: usize, symmetry: bool) -> Model {
        let o = CheckOptions {
            paths: vec!["automata/docking".into()],
            movers: k,
            capacity: 2,
            symmetry,
            ..CheckOptions::default()
        };
        prepare(&o).unwrap().model
    }

    #[test]
    fn channels_follow_the_sends() {
        let m = model(2, false);
        // Each mover talks to the platform and back; the movers never talk to each other.
        assert_eq!(m.chans.len(), 4);
        let st = m.sys.instance_of_module(2).unwrap() as u8;
        assert!(m.chans.iter().all(|&(f, t)| (f == st) != (t == st)));
        assert_eq!(m.inbound[st as usize].len(), 2);
    }
}
