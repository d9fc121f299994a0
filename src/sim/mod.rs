//! Scenarios and the simulation loop.
