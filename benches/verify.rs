//! Model-checker throughput for the docking protocol: states, transitions, time, states/s and
//! bytes per stored state, K = 1..4 movers, capacity 1 and 2, lossless / lossy / lossy and
//! duplicating links, with and without symmetry reduction, on 1 and 2 threads.
//!
//! `cargo bench --bench verify` prints one markdown table row per configuration (exploration
//! with the declared properties evaluated on every state, no edge graph), with the load
//! average before and after, then lets criterion time the smaller configurations. The
//! multi-minute, multi-gigabyte configurations (K = 2 at capacity 2 lossy and duplicating,
//! K = 3 at capacity 2, K = 4 lossy) run only with `VERIFY_BENCH_ALL=1`;
//! `VERIFY_BENCH_QUICK=1` skips K = 4 and K = 2 at capacity 2 duplicating.

use criterion::{Criterion, criterion_group, criterion_main};
use flotilla::verify::{CheckOptions, Limits, check_prepared, prepare};
use std::path::PathBuf;
use std::time::Duration;

/// Links: lossless, lossy, duplicating, lossy and duplicating.
#[derive(Clone, Copy)]
enum Net {
    Lossless,
    Lossy,
    Dup,
    LossyDup,
}

impl Net {
    fn name(self) -> &'static str {
        match self {
            Net::Lossless => "lossless",
            Net::Lossy => "lossy",
            Net::Dup => "dup",
            Net::LossyDup => "lossy+dup",
        }
    }
}

fn opts(k: usize, cap: usize, net: Net, symmetry: bool) -> CheckOptions {
    CheckOptions {
        paths: vec![PathBuf::from("automata/docking")],
        movers: k,
        capacity: cap,
        lossy: matches!(net, Net::Lossy | Net::LossyDup),
        duplicating: matches!(net, Net::Dup | Net::LossyDup),
        duplicate_filter: false,
        symmetry,
        max_states: 400_000_000,
        max_seconds: None,
        threads: 1,
        recoverability: false,
        instances: None,
        replicate: Vec::new(),
        bitstate: None,
        manoeuvre_dir: None,
        initial_manoeuvre: None,
        por: false,
        value_symmetry: false,
    }
}

/// One table row per configuration and thread count.
fn summary() {
    let all = std::env::var("VERIFY_BENCH_ALL").is_ok();
    let quick = std::env::var("VERIFY_BENCH_QUICK").is_ok();
    let mut configs: Vec<(usize, usize, Net, bool, &[usize])> = vec![];
    for cap in [1, 2] {
        for net in [Net::Lossless, Net::Lossy, Net::LossyDup] {
            configs.push((1, cap, net, false, &[1]));
        }
    }
    for net in [Net::Lossless, Net::Lossy, Net::LossyDup] {
        for sym in [false, true] {
            configs.push((2, 1, net, sym, &[1, 2]));
        }
    }
    for net in [Net::Lossless, Net::Lossy] {
        for sym in [false, true] {
            configs.push((2, 2, net, sym, &[1, 2]));
        }
    }
    for net in [Net::Lossless, Net::Lossy] {
        for sym in [false, true] {
            configs.push((3, 1, net, sym, &[1, 2]));
        }
    }
    if !quick {
        configs.push((4, 1, Net::Lossless, true, &[1, 2]));
        // The "K = 2, capacity 2, duplicating in <= 60 s" (44.5 M reduced states).
        configs.push((2, 2, Net::Dup, true, &[1, 2]));
    }
    if all {
        configs.push((4, 1, Net::Lossy, true, &[1, 2]));
        configs.push((2, 2, Net::LossyDup, true, &[1, 2]));
        configs.push((3, 2, Net::Lossless, true, &[2]));
    }
    let load = || std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    eprintln!("load average before: {}", load().trim());
    eprintln!(
        "| K | cap | network | symmetry | threads | states (unreduced) | transitions | time (s) \
         | states/s | bytes/state | load (1 min) |"
    );
    eprintln!("|---|---|---|---|---|---|---|---|---|---|---|");
    for (k, cap, net, sym, threads) in configs {
        let o = opts(k, cap, net, sym);
        let p = prepare(&o).expect("docking automata load");
        for &t in threads {
            let limits = Limits {
                threads: t,
                ..Limits::states(o.max_states)
            };
            let r = check_prepared(&p, false, limits, &mut |_| {}).expect("explores");
            let states = match r.full_states {
                Some(f) if sym => format!("{} ({f})", r.states),
                _ => r.states.to_string(),
            };
            let load1 = load().split_whitespace().next().unwrap_or("?").to_string();
            eprintln!(
                "| {k} | {cap} | {} | {} | {t} | {states} | {} | {:.3} | {:.2} M | {:.1} | {load1} |",
                net.name(),
                if sym { "yes" } else { "no" },
                r.transitions,
                r.wall_s,
                r.states_per_s / 1e6,
                r.bytes_per_state
            );
        }
    }
    eprintln!("load average after: {}", load().trim());
}

fn bench(c: &mut Criterion) {
    summary();
    let mut g = c.benchmark_group("verify");
    g.sample_size(10).measurement_time(Duration::from_secs(5));
    for (k, net, sym) in [
        (2, Net::Lossless, false),
        (2, Net::Lossy, false),
        (3, Net::Lossy, true),
    ] {
        let p = prepare(&opts(k, 1, net, sym)).expect("docking automata load");
        for t in [1, 2] {
            let limits = Limits {
                threads: t,
                ..Limits::states(400_000_000)
            };
            g.bench_function(
                format!("explore_k{k}_{}_sym{sym}_threads{t}", net.name()),
                |b| b.iter(|| check_prepared(&p, false, limits, &mut |_| {}).expect("explores")),
            );
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
