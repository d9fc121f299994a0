//! Wave filtering: wave-frequency motion models and the passive nonlinear observer.
