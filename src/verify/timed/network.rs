//! A plain network of timed automata (locations with invariants, edges with clock guards,
//! integer-variable guards and updates, clock resets, binary synchronisation), the textbook
//! model of UPPAAL and TChecker. The shipped protocol automata are checked through
//! [`super::protocol`]; this form states the classic benchmarks of the literature (Fischer's
//! mutual exclusion, the train–gate controller: [`fischer`], [`train_gate`]) on the same
//! zone-graph search and the same integer-clock oracle, so the engine is tested against
//! results that are known independently of Flotilla.

use super::system::{Atom, Cmp, Edge, TimedSystem};
use crate::verify::VerifyError;

/// A guard or update on the shared integer variables.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VarTest {
    /// `v == c`.
    Eq(usize, i32),
    /// `v != c`.
    Ne(usize, i32),
}

/// Synchronisation of an edge.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sync {
    /// Internal.
    None,
    /// `ch!`.
    Send(usize),
    /// `ch?`.
    Recv(usize),
}

/// An edge of one automaton.
#[derive(Clone, Debug)]
pub struct TaEdge {
    /// Source location.
    pub from: usize,
    /// Target location.
    pub to: usize,
    /// Clock guard.
    pub guard: Vec<Atom>,
    /// Variable guard.
    pub vars: Vec<VarTest>,
    /// Synchronisation.
    pub sync: Sync,
    /// Variable assignments `v := c`.
    pub set: Vec<(usize, i32)>,
    /// Clocks reset.
    pub resets: Vec<usize>,
}

/// One automaton.
#[derive(Clone, Debug)]
pub struct Ta {
    /// Name.
    pub name: String,
    /// Location names.
    pub locations: Vec<String>,
    /// Invariant per location.
    pub invariants: Vec<Vec<Atom>>,
    /// Initial location.
    pub initial: usize,
    /// Edges.
    pub edges: Vec<TaEdge>,
}

/// A network: automata, clocks (1-based names), shared variables, goals (each a set of
/// `(automaton, location)` that must all hold at once).
#[derive(Clone, Debug)]
pub struct TaNetwork {
    /// Automata.
    pub automata: Vec<Ta>,
    /// Clock names (clock `k + 1` is `clocks[k]`).
    pub clocks: Vec<String>,
    /// Variables: (name, initial value).
    pub vars: Vec<(String, i32)>,
    /// Goals: conjunctions of locations.
    pub goals: Vec<Vec<(usize, usize)>>,
}

/// A step of the network: the automata that moved and their edges.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TaLabel {
    /// (automaton, edge index), one or two (a synchronisation).
    pub moves: Vec<(usize, usize)>,
}

impl TaNetwork {
    /// "name.location" of each moved automaton's target, for traces.
    pub fn describe(&self, l: &TaLabel) -> String {
        l.moves
            .iter()
            .map(|&(a, e)| {
                let t = &self.automata[a];
                let ed = &t.edges[e];
                format!(
                    "{}: {} -> {}",
                    t.name, t.locations[ed.from], t.locations[ed.to]
                )
            })
            .collect::<Vec<_>>()
            .join(" & ")
    }

    fn var_ok(&self, s: &[i32], e: &TaEdge) -> bool {
        let n = self.automata.len();
        e.vars.iter().all(|t| match *t {
            VarTest::Eq(v, c) => s[n + v] == c,
            VarTest::Ne(v, c) => s[n + v] != c,
        })
    }

    fn push(&self, s: &[i32], moves: &[(usize, usize)], out: &mut Vec<Edge<Vec<i32>, TaLabel>>) {
        let n = self.automata.len();
        let mut t = s.to_vec();
        let mut guard = vec![];
        let mut resets = 0u64;
        for &(a, ei) in moves {
            let e = &self.automata[a].edges[ei];
            t[a] = e.to as i32;
            guard.extend_from_slice(&e.guard);
            for &(v, c) in &e.set {
                t[n + v] = c;
            }
            for &x in &e.resets {
                resets |= 1u64 << x;
            }
        }
        out.push(Edge {
            label: TaLabel {
                moves: moves.to_vec(),
            },
            guard,
            copies: vec![],
            resets,
            target: t,
            goals: 0,
        });
    }
}

impl TimedSystem for TaNetwork {
    type State = Vec<i32>;
    type Label = TaLabel;

    fn clocks(&self) -> usize {
        self.clocks.len()
    }

    fn max_constants(&self) -> Vec<i32> {
        let mut m = vec![0; self.clocks.len() + 1];
        for a in &self.automata {
            let atoms = a
                .invariants
                .iter()
                .flatten()
                .chain(a.edges.iter().flat_map(|e| e.guard.iter()));
            for at in atoms {
                let x = at.clock as usize;
                m[x] = m[x].max(at.c);
            }
        }
        m
    }

    fn goals(&self) -> usize {
        self.goals.len()
    }

    fn initial(&self) -> Vec<i32> {
        self.automata
            .iter()
            .map(|a| a.initial as i32)
            .chain(self.vars.iter().map(|v| v.1))
            .collect()
    }

    fn active(&self, _: &Vec<i32>) -> u64 {
        ((1u64 << self.clocks.len()) - 1) << 1
    }

    fn invariant(&self, s: &Vec<i32>, out: &mut Vec<Atom>) {
        for (a, t) in self.automata.iter().enumerate() {
            out.extend_from_slice(&t.invariants[s[a] as usize]);
        }
    }

    fn edges(
        &self,
        s: &Vec<i32>,
        out: &mut Vec<Edge<Vec<i32>, TaLabel>>,
    ) -> Result<(), VerifyError> {
        for (a, t) in self.automata.iter().enumerate() {
            for (ei, e) in t.edges.iter().enumerate() {
                if e.from as i32 != s[a] || !self.var_ok(s, e) {
                    continue;
                }
                match e.sync {
                    Sync::None => self.push(s, &[(a, ei)], out),
                    Sync::Send(ch) => {
                        for (b, u) in self.automata.iter().enumerate() {
                            if b == a {
                                continue;
                            }
                            for (fi, f) in u.edges.iter().enumerate() {
                                if f.from as i32 == s[b]
                                    && f.sync == Sync::Recv(ch)
                                    && self.var_ok(s, f)
                                {
                                    self.push(s, &[(a, ei), (b, fi)], out);
                                }
                            }
                        }
                    }
                    Sync::Recv(_) => {}
                }
            }
        }
        Ok(())
    }

    fn state_goals(&self, s: &Vec<i32>) -> u64 {
        let mut bits = 0;
        for (g, conj) in self.goals.iter().enumerate() {
            if conj.iter().all(|&(a, l)| s[a] == l as i32) {
                bits |= 1u64 << g;
            }
        }
        bits
    }

    fn zone_goals(&self, _: &Vec<i32>, _: &mut Vec<(u16, Vec<Atom>)>) {}

    fn is_final(&self, _: &Vec<i32>) -> bool {
        false
    }
}

fn edge(from: usize, to: usize) -> TaEdge {
    TaEdge {
        from,
        to,
        guard: vec![],
        vars: vec![],
        sync: Sync::None,
        set: vec![],
        resets: vec![],
    }
}

/// Fischer's mutual exclusion protocol for `n` processes (Lamport 1987; the UPPAAL and
/// TChecker benchmark). Process `i` with clock `x_i`: `A → req` when `id = 0` (reset `x_i`);
/// in `req` it must write within `set_delay` (invariant `x_i ≤ set_delay`): `req → wait`,
/// `id := i`, reset `x_i`; from `wait`, after at least `wait_delay` (`x_i ≥ wait_delay`) and
/// if `id = i`, `wait → cs`; `wait → req` when `id = 0` again; `cs → A`, `id := 0`.
/// Goal 0: two processes (the first two) in `cs` at once. The literature's verdict, for
/// these closed constraints: mutual exclusion holds exactly when `wait_delay > set_delay`.
pub fn fischer(n: usize, set_delay: i32, wait_delay: i32) -> TaNetwork {
    let (a, req, wait, cs) = (0, 1, 2, 3);
    let automata = (0..n)
        .map(|i| {
            let x = i + 1;
            let pid = i as i32 + 1;
            let mut e0 = edge(a, req);
            e0.vars = vec![VarTest::Eq(0, 0)];
            e0.resets = vec![x];
            let mut e1 = edge(req, wait);
            e1.set = vec![(0, pid)];
            e1.resets = vec![x];
            let mut e2 = edge(wait, cs);
            e2.guard = vec![Atom::new(x, Cmp::Ge, wait_delay)];
            e2.vars = vec![VarTest::Eq(0, pid)];
            let mut e3 = edge(wait, req);
            e3.vars = vec![VarTest::Eq(0, 0)];
            e3.resets = vec![x];
            let mut e4 = edge(cs, a);
            e4.set = vec![(0, 0)];
            Ta {
                name: format!("P{pid}"),
                locations: ["A", "req", "wait", "cs"].map(String::from).to_vec(),
                invariants: vec![
                    vec![],
                    vec![Atom::new(x, Cmp::Le, set_delay)],
                    vec![],
                    vec![],
                ],
                initial: a,
                edges: vec![e0, e1, e2, e3, e4],
            }
        })
        .collect();
    TaNetwork {
        automata,
        clocks: (1..=n).map(|i| format!("x{i}")).collect(),
        vars: vec![("id".into(), 0)],
        goals: vec![vec![(0, cs), (1, cs)]],
    }
}

/// The train–gate controller of Alur and Dill (1994), one train. Train (clock `x`): `far →
/// near` on `approach!` (reset `x`), `near` (`x ≤ 5`) `→ in` when `x ≥ enter` , `in` (`x ≤ 5`)
/// `→ far` on `exit!`. Controller (clock `z`): `idle → about` on `approach?` (reset `z`), `about`
/// (`z ≤ delay`) `→ idle` on `lower!` at `z = delay`; `idle → leaving` on `exit?` (reset `z`),
/// `leaving` (`z ≤ 1`) `→ idle` on `raise!`. Gate (clock `y`): `up → lowering` on `lower?`
/// (reset `y`), `lowering` (`y ≤ 1`) `→ down`, `down → raising` on `raise?` (reset `y`),
/// `raising` (`y ≤ 2`) `→ up` when `y ≥ 1`. Goal 0 (a violation): the train in the crossing
/// while the gate is not down; goal 1 (a witness): the train in the crossing. The paper's
/// controller (`enter` > 2 in their strict form: here `enter = 3`, `delay = 1`) is safe: the
/// gate is down at most 2 after the approach, the train enters after more than 2; a
/// controller that lowers the gate only after `delay ≥ enter − 1` lets the train in first.
pub fn train_gate(enter: i32, delay: i32) -> TaNetwork {
    let (approach, exit, lower, raise) = (0, 1, 2, 3);
    let (x, y, z) = (1, 2, 3);
    let mut t0 = edge(0, 1);
    t0.sync = Sync::Send(approach);
    t0.resets = vec![x];
    let mut t1 = edge(1, 2);
    t1.guard = vec![Atom::new(x, Cmp::Ge, enter)];
    let mut t2 = edge(2, 0);
    t2.sync = Sync::Send(exit);
    let train = Ta {
        name: "train".into(),
        locations: ["far", "near", "in"].map(String::from).to_vec(),
        invariants: vec![
            vec![],
            vec![Atom::new(x, Cmp::Le, 5)],
            vec![Atom::new(x, Cmp::Le, 5)],
        ],
        initial: 0,
        edges: vec![t0, t1, t2],
    };
    let mut c0 = edge(0, 1);
    c0.sync = Sync::Recv(approach);
    c0.resets = vec![z];
    let mut c1 = edge(1, 0);
    c1.guard = vec![Atom::new(z, Cmp::Eq, delay)];
    c1.sync = Sync::Send(lower);
    let mut c2 = edge(0, 2);
    c2.sync = Sync::Recv(exit);
    c2.resets = vec![z];
    let mut c3 = edge(2, 0);
    c3.sync = Sync::Send(raise);
    let controller = Ta {
        name: "controller".into(),
        locations: ["idle", "about", "leaving"].map(String::from).to_vec(),
        invariants: vec![
            vec![],
            vec![Atom::new(z, Cmp::Le, delay)],
            vec![Atom::new(z, Cmp::Le, 1)],
        ],
        initial: 0,
        edges: vec![c0, c1, c2, c3],
    };
    let mut g0 = edge(0, 1);
    g0.sync = Sync::Recv(lower);
    g0.resets = vec![y];
    let g1 = edge(1, 2);
    let mut g2 = edge(2, 3);
    g2.sync = Sync::Recv(raise);
    g2.resets = vec![y];
    let mut g3 = edge(3, 0);
    g3.guard = vec![Atom::new(y, Cmp::Ge, 1)];
    // a gate that is told to lower while raising (or raise while lowering) obeys at once
    let mut g4 = edge(3, 1);
    g4.sync = Sync::Recv(lower);
    g4.resets = vec![y];
    let mut g5 = edge(1, 3);
    g5.sync = Sync::Recv(raise);
    g5.resets = vec![y];
    let gate = Ta {
        name: "gate".into(),
        locations: ["up", "lowering", "down", "raising"]
            .map(String::from)
            .to_vec(),
        invariants: vec![
            vec![],
            vec![Atom::new(y, Cmp::Le, 1)],
            vec![],
            vec![Atom::new(y, Cmp::Le, 2)],
        ],
        initial: 0,
        edges: vec![g0, g1, g2, g3, g4, g5],
    };
    TaNetwork {
        automata: vec![train, controller, gate],
        clocks: vec!["x".into(), "y".into(), "z".into()],
        vars: vec![],
        goals: vec![
            vec![(0, 2), (2, 0)],
            vec![(0, 2), (2, 1)],
            vec![(0, 2), (2, 3)],
            vec![(0, 2)],
        ],
    }
}
