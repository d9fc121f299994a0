//! Model-checker throughput: states/s (single thread) and bytes per stored state for the
//! docking protocol, K = 1..4 movers (K = 4 with symmetry reduction unless VERIFY_BENCH_ALL=1),
//! capacity 1 and 2, lossless and lossy, and the explicit two-platform mix (printed as K=0).
//!
//! `cargo bench --bench verify` prints one summary line per configuration (exploration only,
//! no edge graph, no symmetry, declared properties evaluated on every state), then lets
//! criterion time the smaller configurations.

use criterion::{Criterion, criterion_group, criterion_main};
use flotilla::verify::{CheckOptions, check_prepared, prepare};
use std::path::PathBuf;
use std::time::Duration;

fn opts(k: usize, cap: usize, lossy: bool) -> CheckOptions {
    opts_sym(k, cap, lossy, false)
}

fn opts_sym(k: usize, cap: usize, lossy: bool, symmetry: bool) -> CheckOptions {
    CheckOptions {
        paths: vec![PathBuf::from("automata/docking")],
        movers: k,
        capacity: cap,
        lossy,
        duplicating: false,
        symmetry,
        max_states: 200_000_000,
        recoverability: false,
        instances: None,
        replicate: Vec::new(),
    }
}

/// One summary line per configuration. K = 3 at capacity 2 and K = 4 without symmetry take
/// minutes and gigabytes: only with `VERIFY_BENCH_ALL=1`.
fn summary() {
    let all = std::env::var("VERIFY_BENCH_ALL").is_ok();
    let mut configs = vec![];
    for k in 1..=4 {
        for cap in [1, 2] {
            for lossy in [false, true] {
                let big = (k == 3 && cap == 2) || k == 4;
                if !big || all {
                    configs.push((k, cap, lossy, false));
                }
            }
        }
    }
    configs.push((3, 1, false, true));
    configs.push((3, 1, true, true));
    configs.push((4, 1, false, true));
    configs.push((4, 1, true, true));
    // K = 0: the explicit mix examples/systems/two_stations.ron (2 platforms, 3 movers).
    configs.push((0, 1, false, true));
    for (k, cap, lossy, sym) in configs {
        let mut o = opts_sym(k.max(1), cap, lossy, sym);
        if k == 0 {
            o.instances = Some(PathBuf::from("examples/systems/two_stations.ron"));
        }
        let p = prepare(&o).expect("docking automata load");
        let r = check_prepared(&p, false, 400_000_000, &mut |_| {}).expect("explores");
        eprintln!(
            "K={k} cap={cap} lossy={lossy:<5} sym={sym:<5} states={:>10} (full {:>10}) \
             transitions={:>11} depth={:>3} time={:>7.3}s states/s={:>10.0} \
             bytes/state={:>5.1} (packed {} B)",
            r.states,
            r.full_states.unwrap_or(r.states),
            r.transitions,
            r.max_depth,
            r.wall_s,
            r.states_per_s,
            r.bytes_per_state,
            r.state_bytes
        );
    }
}

fn bench(c: &mut Criterion) {
    summary();
    let mut g = c.benchmark_group("verify");
    g.sample_size(10).measurement_time(Duration::from_secs(5));
    for (k, cap, lossy) in [(2, 1, false), (2, 1, true), (3, 1, false)] {
        let p = prepare(&opts(k, cap, lossy)).expect("docking automata load");
        g.bench_function(format!("explore_k{k}_cap{cap}_lossy{lossy}"), |b| {
            b.iter(|| check_prepared(&p, false, 200_000_000, &mut |_| {}).expect("explores"))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
