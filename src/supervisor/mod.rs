//! The manoeuvre supervisor: a statig hierarchical state machine, one per module.
