//! Figures of the timed check (`flotilla check --timed`) on the shipped docking protocol:
//! symbolic states (zones), transitions, wall time and peak memory, for one configuration
//! per process (peak memory is the process's high-water mark):
//!
//! ```text
//! cargo run --release --example timed_bench -- MOVERS CAPACITY THREADS [all]
//! for k in 2 3; do for c in 1 2; do for t in 1 2; do
//!   cargo run --release --example timed_bench -- $k $c $t; done; done; done
//! ```
//!
//! Lossy links, the shipped properties and `automata/docking/timed/properties.ron`, the
//! default delivery bound ([0.1, 0.12] s) and the shipped contracts.

use std::path::PathBuf;

use flotilla::verify::CheckOptions;
use flotilla::verify::timed::{TimedOptions, run_timed_check};

fn peak_rss_mib() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<usize> = std::env::args()
        .skip(1)
        .take(3)
        .map(|x| x.parse())
        .collect::<Result<_, _>>()?;
    let (k, c, t) = match a.as_slice() {
        [k, c, t] => (*k, *c, *t),
        _ => (2, 1, 1),
    };
    let opts = CheckOptions {
        paths: vec![
            PathBuf::from("automata/docking"),
            PathBuf::from("automata/docking/timed"),
        ],
        movers: k,
        capacity: c,
        lossy: true,
        recoverability: false,
        threads: t,
        max_states: 50_000_000,
        ..CheckOptions::default()
    };
    // nominal runs only (`--nominal-only`) unless a fourth argument says `all`
    let all = std::env::args().nth(4).as_deref() == Some("all");
    let topt = TimedOptions {
        nominal_only: !all,
        ..TimedOptions::default()
    };
    let r = run_timed_check(&opts, &topt)?;
    let verdicts: Vec<String> = r
        .properties
        .iter()
        .map(|p| format!("{}={:?}", p.name, p.verdict))
        .collect();
    println!(
        "K={k} capacity={c} threads={t} runs={}: {} zones, {} transitions, depth {}, {} clocks, {:.2} s, zones {:.1} MiB, peak RSS {:.0} MiB, outcome {:?}{}",
        if all { "all" } else { "nominal" },
        r.zones,
        r.transitions,
        r.depth,
        r.clocks,
        r.wall_s,
        r.zone_bytes as f64 / (1024.0 * 1024.0),
        peak_rss_mib().unwrap_or(0.0),
        r.outcome,
        r.stopped
            .map(|s| format!(" (stopped: {s})"))
            .unwrap_or_default()
    );
    println!("  {}", verdicts.join(" "));
    Ok(())
}
