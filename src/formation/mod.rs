//! Formations: neighbour graphs with desired relative poses δ_ij (eqs 17–19) and generators.
