//! Manoeuvres: reference generator + pre-conditions + invariants + termination (§7).
