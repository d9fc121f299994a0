//! Graphviz DOT output: one automaton, or the reachable graph of a small check.

use crate::protocol::semantics::Compiled;

use super::counterexample::describe_state;
use super::report::describe_transition;
use super::{CheckOptions, VerifyError, explore, prepare};

fn dot_escape(s: &str) -> String {
    s.replace('\\', "\\\\").replace('"', "\\\"")
}

/// One automaton as Graphviz DOT: states as nodes (home states doubled, the initial state
/// bold), transitions as edges labelled by trigger.
pub fn automaton_dot(a: &Compiled) -> String {
    let mut s = format!("digraph \"{}\" {{\n  rankdir=LR;\n", dot_escape(&a.name));
    for (i, name) in a.states.iter().enumerate() {
        let mut attrs = vec![];
        if a.home_states[i] || a.final_states[i] {
            attrs.push("shape=doublecircle".to_string());
        } else {
            attrs.push("shape=circle".to_string());
        }
        if i == a.initial.index() {
            attrs.push("style=bold".to_string());
        }
        s += &format!("  \"{}\" [{}];\n", dot_escape(name), attrs.join(", "));
    }
    for (t, tr) in a.transitions.iter().enumerate() {
        let d = describe_transition(a, t);
        let label = d
            .split(" on ")
            .nth(1)
            .unwrap_or("")
            .split(" -> ")
            .next()
            .unwrap_or("");
        for &from in &tr.from {
            let to = tr.to.unwrap_or(from);
            s += &format!(
                "  \"{}\" -> \"{}\" [label=\"#{t} {}\"];\n",
                dot_escape(&a.states[from.index()]),
                dot_escape(&a.states[to.index()]),
                dot_escape(label)
            );
        }
    }
    s += "}\n";
    s
}

/// Largest reachable graph [`reachable_dot`] draws.
pub const DOT_MAX_STATES: usize = 2000;

/// The reachable graph of a check as Graphviz DOT (refused beyond [`DOT_MAX_STATES`] states).
pub fn reachable_dot(opts: &CheckOptions) -> Result<String, VerifyError> {
    let p = prepare(opts)?;
    let m = &p.model;
    let ex = explore::explore(
        m,
        &[],
        true,
        explore::Limits::states(DOT_MAX_STATES),
        &mut |_| {},
    )?;
    if ex.stopped.is_some() {
        return Err(VerifyError::GraphTooLarge {
            states: DOT_MAX_STATES + 1,
            limit: DOT_MAX_STATES,
        });
    }
    let mut s = String::from("digraph reachable {\n  node [shape=box, fontsize=9];\n");
    for id in 0..ex.len {
        let st = ex.state(m, id);
        let label = describe_state(m, &st).join("\\n");
        let extra = if m.is_home(&st) {
            ", peripheries=2"
        } else {
            ""
        };
        s += &format!(
            "  s{id} [label=\"{}\"{extra}];\n",
            dot_escape(&label).replace("\\\\n", "\\n")
        );
    }
    if let Some(g) = &ex.graph {
        for a in 0..g.node_count() as u32 {
            for b in g.neighbors_slice(a) {
                s += &format!("  s{a} -> s{b};\n");
            }
        }
    }
    s += "}\n";
    Ok(s)
}
