//! Partial-order reduction (`flotilla check --por`): ample sets of one instance's steps.
//!
//! At a state `s` the search may expand, instead of every successor, only the steps of one
//! instance `P` (its *ample set*) when all of these hold (checked by `Packed::ample`):
//!
//! 1. every inbound channel of `P` is non-empty, so every step `P` can take before it moves is
//!    enabled now (a receive from an empty channel, which another instance could enable by a
//!    send, would be a step of `P` outside the set) and none of them can be disabled or changed
//!    by another instance (only `P` pops its inbound channels; others only append behind the
//!    head; `P`'s spontaneous events depend on its local state only);
//! 2. every step of `P` is *invisible*: it changes none of the atomic propositions of the
//!    properties that name `P` (`InState`, `VarEq` of `P`; properties reading channels,
//!    `ChannelsEmpty` and `Home`, are refused);
//! 3. every send of every step of `P` fits its channel with room to spare (length + 2 × sends
//!    on duplicating links, + 1 × otherwise, ≤ capacity): only `P` appends to its outbound
//!    channels, so they still fit after any steps of the others, and the receiver popping the
//!    head commutes with `P`'s append;
//! 4. the links are lossy (`--lossy`, else refused): a step of `P` that pops a channel
//!    `Q → P` and a send of `Q` on it commute *up to the network outcome*: if the send found the
//!    channel full (dropped) before the pop, the same step of `Q` after the pop has the outcome
//!    "lost", which leaves the same state; a duplicate that only half fitted is, after the pop,
//!    the outcome "queued once". The local effect of `Q`'s step does not depend on the channel.
//!    So every path of the others followed by a step of `P` is matched by that step of `P`
//!    followed by the same local steps of the others (other network outcomes), ending in the
//!    same state, with the same atomic propositions along the way (they read local states only).
//!
//! (1–4 make the set *persistent*: no step outside it that depends on it can happen before a
//! step of it — the conditions C0, C1 and, with 2, C2 of Clarke, Grumberg and Peled, *Model
//! Checking*, ch. 10, with commutation up to network outcome.) The cycle proviso C3 for a
//! breadth-first search: the ample set is taken only if *every* one of its successors is a state
//! not stored before the expansion (and none is the state itself); otherwise the state is fully
//! expanded. Then every edge leaving a reduced state goes one BFS level down, so every cycle of
//! the reduced graph has a fully expanded state and no step is postponed forever. Invariants,
//! `Reachable` goals and deadlocks are preserved: a state violating an invariant (or a deadlock)
//! is reachable iff one is reachable in the reduced graph. Counterexamples are real paths
//! (rebuilt through concrete successors) but not necessarily the shortest ones.
//!
//! With symmetry the ample set is chosen at the canonical representative and applies to its
//! whole orbit (the conditions are invariant under permuting the members), and the proviso is
//! taken on the quotient's BFS levels, so the argument carries over to the quotient graph.
//!
//! Recoverability and `AlwaysReachable` need the complete graph and are refused
//! ([`Limit::PorProperty`]).

use super::error::Limit;
use super::props::{CheckKind, CompiledPredicate, CompiledProperty};
use crate::protocol::semantics::Instance;

/// An atomic proposition about one instance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Atom {
    /// Its state is in the mask.
    State(u64),
    /// Its variable equals the value.
    Var(u8, i8),
}

impl Atom {
    fn eval(self, x: &Instance) -> bool {
        match self {
            Atom::State(mask) => mask & (1u64 << x.state.0) != 0,
            Atom::Var(v, val) => x.vars[v as usize] == val,
        }
    }
}

/// The atomic propositions of the properties, per instance: what a step must leave unchanged
/// to be invisible.
#[derive(Clone, Debug, Default)]
pub(crate) struct PorAtoms {
    per_inst: Vec<Vec<Atom>>,
}

impl PorAtoms {
    /// The atoms of `props` over `n_inst` instances; refuses properties that need the complete
    /// graph or read the channels.
    pub(crate) fn new(props: &[CompiledProperty], n_inst: usize) -> Result<PorAtoms, Limit> {
        let mut per_inst = vec![vec![]; n_inst];
        for p in props {
            if p.kind == CheckKind::AlwaysReachable {
                return Err(Limit::PorProperty(format!("property `{}`", p.name)));
            }
            for (_, g) in &p.goals {
                collect(g, &mut per_inst)
                    .map_err(|()| Limit::PorProperty(format!("property `{}`", p.name)))?;
            }
        }
        Ok(PorAtoms { per_inst })
    }

    /// Do `a` and `b` (local states of instance `i`) agree on every atom of `i`?
    pub(crate) fn same(&self, i: usize, a: &Instance, b: &Instance) -> bool {
        self.per_inst
            .get(i)
            .is_none_or(|v| v.iter().all(|t| t.eval(a) == t.eval(b)))
    }
}

fn collect(p: &CompiledPredicate, out: &mut [Vec<Atom>]) -> Result<(), ()> {
    let mut push = |i: u8, a: Atom| {
        let v = out.get_mut(i as usize).ok_or(())?;
        if !v.contains(&a) {
            v.push(a);
        }
        Ok(())
    };
    match p {
        CompiledPredicate::Const(_) => Ok(()),
        CompiledPredicate::InState(i, mask) => push(*i, Atom::State(*mask)),
        CompiledPredicate::VarEq(i, v, x) => push(*i, Atom::Var(*v, *x)),
        CompiledPredicate::And(v)
        | CompiledPredicate::Or(v)
        | CompiledPredicate::AtMost(_, v)
        | CompiledPredicate::AtLeast(_, v) => v.iter().try_for_each(|q| collect(q, out)),
        CompiledPredicate::Not(q) => collect(q, out),
        CompiledPredicate::ChannelsEmpty | CompiledPredicate::Home => Err(()),
    }
}
