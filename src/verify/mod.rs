//! Explicit-state model checking of the protocol automata with petgraph.
