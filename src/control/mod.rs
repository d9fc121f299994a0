//! Dynamic surface control (DSC): robust (eq 16), adaptive (eqs 21, 25), nonlinear damping
//! (eqs 36–41) and the coordinated first surface (eqs 17–19).
