//! Can two transitions from the same state fire on the same event? Triggers, senders and
//! guards (decided exactly over the finite values they mention).

use super::*;

pub(super) fn triggers_overlap(c: &Compiled, a: &CompiledTrigger, b: &CompiledTrigger) -> bool {
    match (a, b) {
        (
            CompiledTrigger::Receive { msg: m1, from: f1 },
            CompiledTrigger::Receive { msg: m2, from: f2 },
        ) => m1 == m2 && sources_overlap(c, f1, f2),
        (CompiledTrigger::Timeout(x), CompiledTrigger::Timeout(y)) => x == y,
        (
            CompiledTrigger::Supervisor {
                kind: k1,
                manoeuvre: m1,
            },
            CompiledTrigger::Supervisor {
                kind: k2,
                manoeuvre: m2,
            },
        ) => k1 == k2 && (m1.is_none() || m2.is_none() || m1 == m2),
        (CompiledTrigger::Operator(x), CompiledTrigger::Operator(y)) => x == y,
        (CompiledTrigger::Condition(x), CompiledTrigger::Condition(y)) => x == y,
        (CompiledTrigger::Lost { from: f1 }, CompiledTrigger::Lost { from: f2 }) => {
            sources_overlap(c, f1, f2)
        }
        _ => false,
    }
}

fn sources_overlap(c: &Compiled, f1: &SourceFilter, f2: &SourceFilter) -> bool {
    match (f1, f2) {
        (SourceFilter::Any, _) | (_, SourceFilter::Any) => true,
        (SourceFilter::Role(x), SourceFilter::Role(y)) => x == y,
        (SourceFilter::Peer(x), SourceFilter::Peer(y)) => x == y,
        (SourceFilter::Peer(p), SourceFilter::Role(r))
        | (SourceFilter::Role(r), SourceFilter::Peer(p)) => c.peers[p.index()].1 == *r,
    }
}

#[derive(Clone, Copy, PartialEq)]
enum Atom {
    Var(VarId),
    Sender,
    Payload,
}

fn atoms(g: &CompiledGuard, out: &mut Vec<Atom>) {
    let mut add = |v: &Operand| {
        let a = match v {
            Operand::Var(i) | Operand::Next(i) => Atom::Var(*i),
            Operand::Sender => Atom::Sender,
            Operand::Payload => Atom::Payload,
            _ => return,
        };
        if !out.contains(&a) {
            out.push(a);
        }
    };
    match g {
        CompiledGuard::True => {}
        CompiledGuard::Cmp(_, l, r) => {
            add(l);
            add(r);
        }
        CompiledGuard::And(v) | CompiledGuard::Or(v) => v.iter().for_each(|g| atoms(g, out)),
        CompiledGuard::Not(g) => atoms(g, out),
    }
}

/// Some(true) = jointly satisfiable, Some(false) = exclusive, None = too large to decide.
pub(super) fn jointly_satisfiable(
    c: &Compiled,
    ta: &crate::protocol::semantics::Transition,
    tb: &crate::protocol::semantics::Transition,
) -> Option<bool> {
    let mut at = vec![];
    atoms(&ta.guard, &mut at);
    atoms(&tb.guard, &mut at);
    let n_peer_atoms = at
        .iter()
        .filter(|a| match a {
            Atom::Sender => true,
            Atom::Var(i) => matches!(c.vars[i.index()].dom, Dom::Peer(_)),
            Atom::Payload => false,
        })
        .count();
    // Abstract module identities: peers are 0..npeers, the rest fresh; NOBODY = -1.
    let peer_hi = (c.peers.len() + n_peer_atoms) as i8;
    let msg = match ta.trigger {
        CompiledTrigger::Receive { msg, .. } => Some(msg),
        _ => None,
    };
    let lost = matches!(ta.trigger, CompiledTrigger::Lost { .. });
    let fixed_sender = [ta.trigger, tb.trigger].iter().find_map(|t| match t {
        CompiledTrigger::Receive {
            from: SourceFilter::Peer(p),
            ..
        }
        | CompiledTrigger::Lost {
            from: SourceFilter::Peer(p),
        } => Some(p.0 as i8),
        _ => None,
    });
    let doms: Vec<(i8, i8)> = at
        .iter()
        .map(|a| match a {
            Atom::Var(i) => match &c.vars[i.index()].dom {
                Dom::Bool => (0, 1),
                Dom::Range(lo, hi) => (*lo, *hi),
                Dom::Enum(s) => (0, s.len() as i8 - 1),
                Dom::Peer(_) => (-1, peer_hi),
            },
            Atom::Sender => match fixed_sender {
                Some(p) => (p, p),
                None => (0, peer_hi),
            },
            Atom::Payload => match msg.and_then(|m| c.messages[m.index()].1.clone()) {
                Some(Dom::Range(lo, hi)) => (lo, hi),
                Some(Dom::Bool) => (0, 1),
                Some(Dom::Enum(s)) => (0, s.len() as i8 - 1),
                Some(Dom::Peer(_)) => (-1, peer_hi),
                None => (0, 0),
            },
        })
        .collect();
    let total: u64 = doms
        .iter()
        .map(|(l, h)| (*h as i64 - *l as i64 + 1) as u64)
        .product();
    if total > 1 << 16 {
        return None;
    }
    let mut peers = [0u8; MAX_PEERS];
    for (i, p) in peers.iter_mut().enumerate() {
        *p = i as u8;
    }
    let b = Binding {
        module: (MAX_SYSTEM_MODULES - 1) as u8,
        peers,
        role_of: [RoleId(0); MAX_SYSTEM_MODULES],
        n_modules: MAX_SYSTEM_MODULES as u8,
    };
    let mut cur: Vec<i8> = doms.iter().map(|d| d.0).collect();
    loop {
        let mut inst = Instance::default();
        let (mut from, mut payload) = (0i8, 0i8);
        for (a, v) in at.iter().zip(&cur) {
            match a {
                Atom::Var(i) => inst.vars[i.index()] = *v,
                Atom::Sender => from = *v,
                Atom::Payload => payload = *v,
            }
        }
        let ev = match msg {
            Some(m) => Event::Receive {
                msg: m,
                from: from as u8,
                payload,
            },
            None if lost => Event::Lost { from: from as u8 },
            None => Event::Operator(OperatorId(0)),
        };
        if c.guard_holds(&b, &inst, &ev, &ta.guard) && c.guard_holds(&b, &inst, &ev, &tb.guard) {
            return Some(true);
        }
        // Next assignment.
        let mut k = 0;
        loop {
            if k == cur.len() {
                return Some(false);
            }
            if cur[k] < doms[k].1 {
                cur[k] += 1;
                break;
            }
            cur[k] = doms[k].0;
            k += 1;
        }
    }
}
