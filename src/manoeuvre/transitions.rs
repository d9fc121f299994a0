//! The declared transition table of the supervisor. statig cannot introspect its own graph, so
//! the allowed (from kind, to kind, cause) triples are declared here, every observed transition
//! is checked against them, commands are refused when their triple is not listed, specs' `next`
//! is validated against them, and the graph is exported as Graphviz DOT.

use crate::types::{ManoeuvreKind, SwitchCause};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

/// The cause of a transition without its payload.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum CauseKind {
    /// A command was accepted.
    Command,
    /// The termination condition held; the spec's `next`.
    Completed,
    /// An invariant failed; fall back to DP at the current pose.
    InvariantViolated,
}

impl CauseKind {
    /// The kind of a [`SwitchCause`].
    pub fn of(cause: &SwitchCause) -> Self {
        match cause {
            SwitchCause::Command => CauseKind::Command,
            SwitchCause::Completed => CauseKind::Completed,
            SwitchCause::InvariantViolated(_) => CauseKind::InvariantViolated,
        }
    }
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            CauseKind::Command => "command",
            CauseKind::Completed => "completed",
            CauseKind::InvariantViolated => "invariant_violated",
        }
    }
}

use CauseKind::{Command as Cmd, Completed as Done, InvariantViolated as Inv};
use ManoeuvreKind::{Assemble, CoordinatedDp, Dp, Off, RotateIntoWind, Separate};

/// Every allowed transition: (from, to, cause). Off and DP-at-current-pose are reachable from
/// every thrusting mode by command (the `engaged` superstate's abort); invariant violations
/// always fall back to DP.
pub const TRANSITIONS: &[(ManoeuvreKind, ManoeuvreKind, CauseKind)] = &[
    (Off, Dp, Cmd),
    (Dp, Off, Cmd),
    (Dp, Dp, Cmd),
    (Dp, CoordinatedDp, Cmd),
    (Dp, Assemble, Cmd),
    (Dp, Separate, Cmd),
    (CoordinatedDp, Off, Cmd),
    (CoordinatedDp, Dp, Cmd),
    (CoordinatedDp, RotateIntoWind, Cmd),
    (CoordinatedDp, Separate, Cmd),
    (Assemble, Off, Cmd),
    (Assemble, Dp, Cmd),
    // joined before the approach reported completion (the docking automaton's Welcome):
    // coordinated DP at the berth, as the approach's `next` would
    (Assemble, CoordinatedDp, Cmd),
    // abort an approach by backing off (the docking automaton's Abort path)
    (Assemble, Separate, Cmd),
    (Separate, Off, Cmd),
    (Separate, Dp, Cmd),
    (RotateIntoWind, Off, Cmd),
    (RotateIntoWind, Dp, Cmd),
    (RotateIntoWind, CoordinatedDp, Cmd),
    (Assemble, CoordinatedDp, Done),
    (Assemble, Dp, Done),
    (Separate, Dp, Done),
    (RotateIntoWind, CoordinatedDp, Done),
    (CoordinatedDp, Dp, Inv),
    (Assemble, Dp, Inv),
    (Separate, Dp, Inv),
    (RotateIntoWind, Dp, Inv),
];

/// True if (from, to, cause) is in [`TRANSITIONS`].
pub fn transition_allowed(from: ManoeuvreKind, to: ManoeuvreKind, cause: CauseKind) -> bool {
    TRANSITIONS
        .iter()
        .any(|&(f, t, c)| f == from && t == to && c == cause)
}

/// The transition table as a Graphviz DOT digraph (nodes = kinds, one edge per row, labelled by
/// the cause; commands solid, completions bold, invariant fallbacks dashed red).
pub fn transition_table_dot() -> String {
    let mut s =
        String::from("digraph manoeuvres {\n  rankdir=LR;\n  node [shape=box, style=rounded];\n");
    s.push_str(
        "  subgraph cluster_engaged {\n    label=\"engaged\";\n    dp; assemble; separate;\n",
    );
    s.push_str(
        "    subgraph cluster_coordinated {\n      label=\"coordinated\";\n      coordinated_dp; rotate_into_wind;\n    }\n  }\n",
    );
    s.push_str("  off;\n");
    for &(f, t, c) in TRANSITIONS {
        let style = match c {
            CauseKind::Command => "",
            CauseKind::Completed => ", style=bold",
            CauseKind::InvariantViolated => ", style=dashed, color=red",
        };
        let _ = writeln!(
            s,
            "  {} -> {} [label=\"{}\"{style}];",
            f.name(),
            t.name(),
            c.name()
        );
    }
    s.push_str("}\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_has_no_duplicates_and_dp_is_reachable_from_every_thrusting_mode() {
        for (i, a) in TRANSITIONS.iter().enumerate() {
            assert!(!TRANSITIONS[i + 1..].contains(a), "duplicate {a:?}");
        }
        for k in ManoeuvreKind::ALL {
            if k != Off {
                assert!(transition_allowed(k, Off, Cmd), "{k:?} -> off");
                assert!(transition_allowed(k, Dp, Cmd), "{k:?} -> dp");
            }
        }
        assert!(!transition_allowed(Off, Assemble, Cmd));
        assert!(!transition_allowed(Dp, Dp, Inv));
    }

    #[test]
    fn dot_lists_every_row() {
        let d = transition_table_dot();
        assert_eq!(d.matches(" -> ").count(), TRANSITIONS.len());
        assert!(d.contains("assemble -> coordinated_dp [label=\"completed\", style=bold];"));
    }
}
