//! Protocol automata in RON (Figs 6–7): format, validation, runtime engine.
