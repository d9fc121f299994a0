//! Azimuth thrusters and thrust allocation: from the DSC's τ to per-thruster thrust and angle.
