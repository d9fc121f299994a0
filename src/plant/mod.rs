//! The plant: the 3-DOF low-frequency vessel model (eqs 1–3), its environment, sensors.
