//! Head to head: run one scenario with several feedback laws on the same seeds and write one
//! table (stdout, `table.md`, `table.json`) and overlay SVG plots per module.
//!
//!     cargo run --release --example compare -- examples/scenarios/fig4_single_dp.ron --laws dsc,pid
//!     cargo run --release --example compare -- SCENARIO --laws dsc,pid --seeds 1,2,3,4,5 --from 60
//!     cargo run --release --example compare -- SCENARIO --law 'fast=Pid(PolePlacement((omega_n: (0.6, 0.6, 0.8), zeta: (1.0, 1.0, 1.0))))'
//!
//! Laws: `dsc` is the scenario's own controller as shipped; `pid` is the nonlinear PID of
//! `examples/laws/pid.ron` (Fossen 2021 ch. 15, pole placement) with the scenario's L_r; `--law
//! NAME=RON` adds any `DscLaw` written in RON. Everything else (plant, noise, drift, observer,
//! allocation, supervisor, protocol, seeds) is the scenario's.
//!
//! Metrics per module, over the window from max(settle time, `--from`) to the end, from the
//! 100 Hz log of the true low-frequency state: RMS / max horizontal position error and yaw
//! error; the applied horizontal force: RMS, standard deviation ("variation"), |mean| ("need");
//! RMS thrust rate √mean(|Δτ_xy/Δt|²) and RMS moment rate; energy ∫|τ·ν| dt and ∫|τ_xy| dt;
//! time at the per-axis force limit (whole run) and steps at the limit while the position
//! error is under 1 cm. Seeds are averaged (max errors: the max over seeds). With a protocol or
//! manoeuvres, the force standard deviation is also given per manoeuvre (samples in the 2 cm band,
//! ≥ 20 s after the manoeuvre started).
//!
//! The tuning search that chose the shipped gains is `examples/tune.rs`.

use clap::Parser;
use flotilla::control::DscLaw;
use flotilla::sim::RunOutput;
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

#[path = "common/laws.rs"]
mod laws;
use laws::{Metrics, load, parse_seeds, pid_law, run_law};

#[derive(Parser)]
#[command(about = "Run a scenario with several feedback laws on the same seeds and compare")]
struct Args {
    /// Scenario RON file.
    scenario: PathBuf,
    /// Comma-separated laws: `dsc` (the scenario's), `pid` (examples/laws/pid.ron).
    #[arg(long, default_value = "dsc,pid")]
    laws: String,
    /// Extra law `NAME=RON` (a `DscLaw` in RON); repeatable.
    #[arg(long = "law")]
    extra: Vec<String>,
    /// Comma-separated seeds (default: the scenario's seed).
    #[arg(long)]
    seeds: Option<String>,
    /// Statistics start no earlier than this time (s).
    #[arg(long, default_value_t = 0.0)]
    from: f64,
    /// Output folder (default: out/compare/<scenario name>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Use the raw measurement instead of the scenario's estimator.
    #[arg(long)]
    raw: bool,
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map(|t| format!("{t:.1}"))
        .unwrap_or_else(|| "never".into())
}

fn table(rows: &[(String, String, Metrics)]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| law | module | settle s | RMS pos mm | max pos mm | RMS yaw ° | max yaw ° | RMS F N | F std N | mean F N | RMS dF/dt N/s | RMS dN/dt N·m/s | ∫\\|τ·ν\\| J | ∫\\|F\\| N·s | sat s | sat <1 cm (steps) |"
    );
    let _ = writeln!(s, "|{}", "---|".repeat(16));
    for (law, module, m) in rows {
        let _ = writeln!(
            s,
            "| {law} | {module} | {} | {:.2} | {:.2} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.4} | {:.2} | {:.1} | {:.2} | {} |",
            fmt_opt(m.settle_s),
            m.rms_pos_mm,
            m.max_pos_mm,
            m.rms_yaw_deg,
            m.max_yaw_deg,
            m.rms_force_n,
            m.force_std_n,
            m.mean_force_n,
            m.rms_rate_n_s,
            m.rms_moment_rate_nm_s,
            m.energy_j,
            m.impulse_ns,
            m.sat_s,
            m.sat_steps_under_1cm
        );
    }
    let any_modes = rows.iter().any(|r| r.2.std_by_mode.len() > 1);
    if any_modes {
        let _ = writeln!(
            s,
            "\nForce standard deviation per manoeuvre (N; samples in the 2 cm band, ≥ 20 s into the manoeuvre):\n"
        );
        let _ = writeln!(
            s,
            "| law | module | manoeuvre: F std N (samples) |\n|---|---|---|"
        );
        for (law, module, m) in rows {
            let parts: Vec<String> = m
                .std_by_mode
                .iter()
                .map(|(n, v, c)| format!("{n}: {v:.3} ({c})"))
                .collect();
            let _ = writeln!(s, "| {law} | {module} | {} |", parts.join(", "));
        }
    }
    s
}

type Series = Vec<(f64, f64)>;

/// Overlay plot of one module: position error (mm), yaw error (deg), |τ_xy| (N) vs time.
fn overlay(
    path: &Path,
    title: &str,
    runs: &[(String, &RunOutput)],
    module: u32,
) -> Result<(), Box<dyn std::error::Error>> {
    let root = SVGBackend::new(path, (1000, 860)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 22))?;
    let panels = root.split_evenly((3, 1));
    let colours = [BLUE, RED, GREEN, MAGENTA, CYAN, BLACK];
    type Get = fn(&flotilla::sim::log::LogRow) -> f64;
    let getters: [(&str, Get); 3] = [
        ("position error (mm)", |r| r.err.x.hypot(r.err.y) * 1e3),
        ("yaw error (deg)", |r| r.err.z.to_degrees()),
        ("applied |F| (N)", |r| r.tau.x.hypot(r.tau.y)),
    ];
    for (panel, (label, get)) in panels.iter().zip(getters) {
        let series: Vec<(String, Series)> = runs
            .iter()
            .map(|(name, out)| {
                // decimate to ≤ 1500 points per line
                let rows: Vec<_> = out.log.module_rows(module).collect();
                let step = (rows.len() / 1500).max(1);
                let pts = rows.iter().step_by(step).map(|r| (r.t, get(r))).collect();
                (name.clone(), pts)
            })
            .collect();
        let t_end = series
            .iter()
            .flat_map(|s| s.1.last().map(|p| p.0))
            .fold(1.0, f64::max);
        // robust range: 0.5–99.5 % of the samples after the first 5 % of the run
        let mut vals: Vec<f64> = series
            .iter()
            .flat_map(|s| s.1.iter().filter(|p| p.0 > 0.05 * t_end).map(|p| p.1))
            .filter(|v| v.is_finite())
            .collect();
        vals.sort_by(f64::total_cmp);
        let (lo, hi) = if vals.is_empty() {
            (0.0, 1.0)
        } else {
            let lo = vals[vals.len() / 200];
            let hi = vals[vals.len() - 1 - vals.len() / 200];
            let pad = ((hi - lo) * 0.1).max(1e-6);
            (lo - pad, hi + pad)
        };
        let mut chart = ChartBuilder::on(panel)
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t_end, lo..hi)?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc(label)
            .draw()?;
        for (k, (name, pts)) in series.into_iter().enumerate() {
            let c = colours[k % colours.len()];
            chart
                .draw_series(LineSeries::new(
                    pts.into_iter().map(|(t, v)| (t, v.clamp(lo, hi))),
                    ShapeStyle::from(&c).stroke_width(1),
                ))?
                .label(name)
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], c));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()?;
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let base = load(&args.scenario)?;
    let seeds = match &args.seeds {
        Some(s) => parse_seeds(s)?,
        None => vec![base.scenario.seed],
    };
    let mut laws: Vec<(String, DscLaw)> = Vec::new();
    for name in args
        .laws
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
    {
        let law = match name {
            "dsc" => base.scenario.controller.law.clone(),
            "pid" => pid_law(base.scenario.controller.law.l_r())?,
            other => {
                return Err(format!("unknown law '{other}' (dsc, pid, or --law NAME=RON)").into());
            }
        };
        laws.push((name.to_string(), law));
    }
    for e in &args.extra {
        let (name, ron) = e.split_once('=').ok_or("--law wants NAME=RON")?;
        let law: DscLaw = flotilla::ronfile::from_str(ron, Path::new("--law"))?;
        laws.push((name.to_string(), law));
    }
    let name = base.scenario.name.clone();
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out/compare").join(&name));
    std::fs::create_dir_all(&dir)?;
    let mut rows = Vec::new();
    let mut outs = Vec::new();
    for (law_name, law) in &laws {
        let (ms, first) = run_law(&base, law, &seeds, args.from, args.raw)?;
        for (i, m) in ms.into_iter().enumerate() {
            rows.push((law_name.clone(), first.log.modules[i].clone(), m));
        }
        outs.push((law_name.clone(), first));
    }
    let mut text = format!(
        "{name}: seeds {seeds:?}, statistics from max(settle, {} s){}\n\n",
        args.from,
        if args.raw { ", raw measurement" } else { "" }
    );
    text.push_str(&table(&rows));
    print!("{text}");
    std::fs::write(dir.join("table.md"), &text)?;
    let json: Vec<_> = rows
        .iter()
        .map(|(l, m, x)| serde_json::json!({"law": l, "module": m, "metrics": x}))
        .collect();
    std::fs::write(dir.join("table.json"), serde_json::to_string_pretty(&json)?)?;
    let refs: Vec<(String, &RunOutput)> = outs.iter().map(|(n, o)| (n.clone(), o)).collect();
    let n = outs[0]
        .1
        .log
        .modules
        .len()
        .min(outs[0].1.summary.modules.len());
    for i in 0..n {
        let module = &outs[0].1.log.modules[i];
        let f = dir.join(format!("{module}.svg"));
        overlay(
            &f,
            &format!("{name} {module}: {} (seed {})", args.laws, seeds[0]),
            &refs,
            i as u32,
        )?;
        println!("wrote {}", f.display());
    }
    println!("wrote {}", dir.join("table.md").display());
    Ok(())
}
