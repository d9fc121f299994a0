//! The simulated network: per-link latency, jitter, loss, duplication, partitions.
