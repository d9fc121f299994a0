//! The analysis of a compiled automaton: overlapping transitions, unreachable states, timers
//! never started.

use super::overlap::{jointly_satisfiable, triggers_overlap};
use super::*;

pub(super) fn analyse(c: &Compiled, src: &Src2, report: &mut ValidationReport) {
    // Overlapping transitions.
    for (s, list) in c.by_state.iter().enumerate() {
        for (x, &i) in list.iter().enumerate() {
            for &j in &list[x + 1..] {
                let (ta, tb) = (&c.transitions[i as usize], &c.transitions[j as usize]);
                if !triggers_overlap(c, &ta.trigger, &tb.trigger) {
                    continue;
                }
                let verdict = jointly_satisfiable(c, ta, tb);
                if verdict == Some(false) {
                    continue;
                }
                let r = src.range(&Locus::Item("transitions", j as usize), None);
                let (line_i, _) = line_col(
                    src.text,
                    src.range(&Locus::Item("transitions", i as usize), None)
                        .start,
                );
                let (sev, msg) = match verdict {
                    Some(_) => (
                        Severity::Error,
                        format!(
                            "in state `{}`, transitions #{} (line {line_i}) and #{} can both fire on the same event (guards not mutually exclusive)",
                            c.states[s], i, j
                        ),
                    ),
                    None => (
                        Severity::Warning,
                        format!(
                            "in state `{}`, could not decide whether transitions #{i} and #{j} are exclusive (guard domain too large)",
                            c.states[s]
                        ),
                    ),
                };
                report.push(
                    src.finding(
                        sev,
                        msg,
                        r,
                        "overlaps an earlier transition",
                        Some(
                            "make the guards exclusive, e.g. add the negation of the other guard"
                                .into(),
                        ),
                    ),
                );
            }
        }
    }
    // Reachability (ignoring guards).
    let mut seen = vec![false; c.states.len()];
    let mut stack = vec![c.initial];
    while let Some(s) = stack.pop() {
        if std::mem::replace(&mut seen[s.index()], true) {
            continue;
        }
        for &ti in &c.by_state[s.index()] {
            if let Some(t) = c.transitions[ti as usize].to
                && !seen[t.index()]
            {
                stack.push(t);
            }
        }
    }
    for (i, s) in c.states.iter().enumerate() {
        if !seen[i] {
            let r = src.range(&Locus::Item("states", i), Some(s));
            report.push(src.finding(
                Severity::Warning,
                format!(
                    "state `{s}` is unreachable from the initial state `{}`",
                    c.states[c.initial.index()]
                ),
                r,
                "unreachable",
                None,
            ));
        }
    }
    // Timeouts of timers nobody starts.
    for (ti, t) in c.transitions.iter().enumerate() {
        if let CompiledTrigger::Timeout(k) = t.trigger {
            let started = c.transitions.iter().any(|t| {
                t.actions
                    .iter()
                    .any(|a| matches!(a, crate::protocol::semantics::Act::Start(x) if *x == k))
            });
            if !started {
                let name = &c.timers[k.index()].0;
                let r = src.range(&Locus::Item("transitions", ti), Some(name));
                report.push(src.finding(
                    Severity::Warning,
                    format!("timer `{name}` is never started: this transition can never fire"),
                    r,
                    "never started",
                    None,
                ));
            }
        }
    }
    let _ = CmpOp::Eq;
}
