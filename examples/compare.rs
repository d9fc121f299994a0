//! Head to head: run one scenario with several feedback laws on the same seeds and write one
//! table (stdout, `table.md`, `table.json`) and overlay SVG plots per module.
//!
//!     cargo run --release --example compare -- examples/scenarios/fig4_single_dp.ron --laws dsc,pid
//!     cargo run --release --example compare -- SCENARIO --laws dsc,pid --seeds 1,2,3,4,5 --from 60
//!     cargo run --release --example compare -- SCENARIO --law 'fast=Pid(PolePlacement((omega_n: (0.6, 0.6, 0.8), zeta: (1.0, 1.0, 1.0))))'
//!     cargo run --release --example compare -- SCENARIO --tune --seeds 101,102,103 --budget-force 0.5 --budget-moment 0.1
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
//! `--tune` is the fair tuning procedure of docs/control-comparison.md: for each law, a grid over
//! the pole-placement parameters, on the given (tuning) seeds, keeping the candidates whose RMS
//! thrust rate and RMS moment rate are within the same budgets for both laws, and choosing the
//! lowest RMS position error (surge/sway grid) and RMS yaw error (yaw grid). The PID is tuned
//! first, within `--budget-force` / `--budget-moment`; the DSC is then tuned within the rates the
//! chosen PID actually reached, so it never gets more thrust chatter than the baseline. A
//! candidate must also settle within `--robust-settle-s` with its model off by ±30 %.

use clap::Parser;
use flotilla::control::pid::{PidSpec, PidTuning};
use flotilla::control::{ControllerModel, DscGains, DscLaw};
use flotilla::sim::{LoadedScenario, RunOutput, Simulation};
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

const PID_DEFAULT: &str = include_str!("laws/pid.ron");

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
    /// Run the tuning grid instead (on `--seeds`).
    #[arg(long)]
    tune: bool,
    /// Tuning budget on the RMS thrust rate after settling (N/s).
    #[arg(long, default_value_t = 0.5)]
    budget_force: f64,
    /// Tuning budget on the RMS moment rate after settling (N·m/s).
    #[arg(long, default_value_t = 0.1)]
    budget_moment: f64,
    /// Tuning: a candidate must settle within this time (s) with the model off by ±30 %.
    #[arg(long, default_value_t = 60.0)]
    robust_settle_s: f64,
    /// Tuning grid: natural frequencies ω (rad/s), comma-separated.
    #[arg(long, default_value = "0.15,0.2,0.3,0.4,0.5,0.7,1.0")]
    grid_omega: String,
    /// Tuning grid: PID relative damping ζ.
    #[arg(long, default_value = "0.8,1.0")]
    grid_zeta: String,
    /// Tuning grid: DSC inner-pole ratio ρ.
    #[arg(long, default_value = "1,2,4")]
    grid_rho: String,
    /// Tuning grid: DSC filter T ω.
    #[arg(long, default_value = "0.05,0.2,0.5")]
    grid_t_omega: String,
}

/// Figures of one module in one run.
#[derive(Clone, Debug, Default, serde::Serialize)]
struct Metrics {
    settle_s: Option<f64>,
    rms_pos_mm: f64,
    max_pos_mm: f64,
    rms_yaw_deg: f64,
    max_yaw_deg: f64,
    rms_force_n: f64,
    force_std_n: f64,
    mean_force_n: f64,
    rms_rate_n_s: f64,
    rms_moment_rate_nm_s: f64,
    energy_j: f64,
    impulse_ns: f64,
    sat_s: f64,
    sat_steps_under_1cm: u64,
    /// (manoeuvre, force standard deviation (N), samples)
    std_by_mode: Vec<(String, f64, u64)>,
}

fn metrics(out: &RunOutput, module: u32, dt: f64, from: f64, limit: [f64; 3]) -> Metrics {
    let rows: Vec<_> = out.log.module_rows(module).collect();
    let summary = &out.summary.modules[module as usize];
    let mut m = Metrics {
        settle_s: summary.settle_time_s,
        ..Default::default()
    };
    let at_limit = |t: &flotilla::math::Vec3| (0..3).any(|i| t[i].abs() >= limit[i] * (1.0 - 1e-9));
    for r in &rows {
        if at_limit(&r.tau) {
            m.sat_s += dt;
            if r.err.x.hypot(r.err.y) < 0.01 {
                m.sat_steps_under_1cm += 1;
            }
        }
    }
    let Some(settle) = summary.settle_time_s else {
        for v in [
            &mut m.rms_pos_mm,
            &mut m.max_pos_mm,
            &mut m.rms_yaw_deg,
            &mut m.max_yaw_deg,
        ] {
            *v = f64::NAN;
        }
        return m;
    };
    let t0 = settle.max(from);
    let win: Vec<_> = rows.iter().filter(|r| r.t >= t0 - 1e-9).collect();
    let n = win.len().max(1) as f64;
    let (mut sp, mut sy, mut sf, mut fx, mut fy, mut fx2, mut fy2) =
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let (mut sr, mut sm) = (0.0, 0.0);
    for (k, r) in win.iter().enumerate() {
        let p = r.err.x.hypot(r.err.y);
        sp += p * p;
        m.max_pos_mm = m.max_pos_mm.max(p * 1e3);
        sy += r.err.z * r.err.z;
        m.max_yaw_deg = m.max_yaw_deg.max(r.err.z.abs().to_degrees());
        sf += r.tau.x * r.tau.x + r.tau.y * r.tau.y;
        fx += r.tau.x;
        fy += r.tau.y;
        fx2 += r.tau.x * r.tau.x;
        fy2 += r.tau.y * r.tau.y;
        m.energy_j += (r.tau.dot(&r.nu)).abs() * dt;
        m.impulse_ns += r.tau.x.hypot(r.tau.y) * dt;
        if k > 0 {
            let q = win[k - 1];
            let (dx, dy, dz) = (r.tau.x - q.tau.x, r.tau.y - q.tau.y, r.tau.z - q.tau.z);
            sr += (dx * dx + dy * dy) / (dt * dt);
            sm += dz * dz / (dt * dt);
        }
    }
    m.rms_pos_mm = (sp / n).sqrt() * 1e3;
    m.rms_yaw_deg = (sy / n).sqrt().to_degrees();
    m.rms_force_n = (sf / n).sqrt();
    let (mx, my) = (fx / n, fy / n);
    m.mean_force_n = mx.hypot(my);
    m.force_std_n = ((fx2 / n - mx * mx) + (fy2 / n - my * my)).max(0.0).sqrt();
    let nr = (win.len().max(2) - 1) as f64;
    m.rms_rate_n_s = (sr / nr).sqrt();
    m.rms_moment_rate_nm_s = (sm / nr).sqrt();
    // per manoeuvre: samples in the 2 cm band, ≥ 20 s after the manoeuvre started
    let mut entry = f64::NEG_INFINITY;
    let mut acc: Vec<(u16, f64, f64, f64, f64, u64)> = Vec::new();
    for (k, r) in rows.iter().enumerate() {
        if k == 0 || rows[k - 1].mode != r.mode {
            entry = r.t;
        }
        if r.t - entry < 20.0 || r.err.x.abs() > 0.02 || r.err.y.abs() > 0.02 {
            continue;
        }
        let a = match acc.iter_mut().find(|a| a.0 == r.mode) {
            Some(a) => a,
            None => {
                acc.push((r.mode, 0.0, 0.0, 0.0, 0.0, 0));
                acc.last_mut().unwrap()
            }
        };
        a.1 += r.tau.x;
        a.2 += r.tau.y;
        a.3 += r.tau.x * r.tau.x;
        a.4 += r.tau.y * r.tau.y;
        a.5 += 1;
    }
    for (mode, sx, sy, sx2, sy2, c) in acc {
        let n = c as f64;
        let var = (sx2 / n - (sx / n).powi(2)) + (sy2 / n - (sy / n).powi(2));
        let name = out
            .log
            .modes
            .get(mode as usize)
            .cloned()
            .unwrap_or_default();
        m.std_by_mode.push((name, var.max(0.0).sqrt(), c));
    }
    m
}

/// Mean over seeds (max errors: max over seeds; settle: the latest, None if any never settled).
fn combine(runs: &[Metrics]) -> Metrics {
    let n = runs.len() as f64;
    let mean = |f: fn(&Metrics) -> f64| runs.iter().map(f).sum::<f64>() / n;
    let max = |f: fn(&Metrics) -> f64| runs.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
    let settle = runs
        .iter()
        .map(|m| m.settle_s)
        .try_fold(0.0f64, |a, s| s.map(|s| a.max(s)));
    let mut modes: Vec<(String, f64, u64)> = Vec::new();
    for r in runs {
        for (name, s, c) in &r.std_by_mode {
            match modes.iter_mut().find(|m| &m.0 == name) {
                Some(m) => {
                    m.1 += s / n;
                    m.2 += c;
                }
                None => modes.push((name.clone(), s / n, *c)),
            }
        }
    }
    Metrics {
        settle_s: settle,
        rms_pos_mm: mean(|m| m.rms_pos_mm),
        max_pos_mm: max(|m| m.max_pos_mm),
        rms_yaw_deg: mean(|m| m.rms_yaw_deg),
        max_yaw_deg: max(|m| m.max_yaw_deg),
        rms_force_n: mean(|m| m.rms_force_n),
        force_std_n: mean(|m| m.force_std_n),
        mean_force_n: mean(|m| m.mean_force_n),
        rms_rate_n_s: mean(|m| m.rms_rate_n_s),
        rms_moment_rate_nm_s: mean(|m| m.rms_moment_rate_nm_s),
        energy_j: mean(|m| m.energy_j),
        impulse_ns: mean(|m| m.impulse_ns),
        sat_s: mean(|m| m.sat_s),
        sat_steps_under_1cm: runs.iter().map(|m| m.sat_steps_under_1cm).sum(),
        std_by_mode: modes,
    }
}

fn load(path: &Path) -> Result<LoadedScenario, Box<dyn std::error::Error>> {
    Ok(LoadedScenario::load(path)?)
}

fn pid_law(l_r: [f64; 3]) -> Result<DscLaw, Box<dyn std::error::Error>> {
    let mut law: DscLaw = flotilla::ronfile::from_str(PID_DEFAULT, Path::new("laws/pid.ron"))?;
    *law.l_r_mut() = l_r;
    Ok(law)
}

/// Run `base` with `law` on every seed; per module combined metrics, and the first seed's output.
fn run_law(
    base: &LoadedScenario,
    law: &DscLaw,
    seeds: &[u64],
    from: f64,
    raw: bool,
) -> Result<(Vec<Metrics>, RunOutput), Box<dyn std::error::Error>> {
    let mut per_seed: Vec<Vec<Metrics>> = Vec::new();
    let mut first = None;
    for &seed in seeds {
        let mut l = base.clone();
        l.scenario.seed = seed;
        l.scenario.controller.law = law.clone();
        l.scenario.log.every_n_steps = 1;
        if raw {
            l.scenario.estimator = flotilla::sim::scenario::EstimatorSpec::Raw;
        }
        let dt = l.scenario.dt_s.get();
        let limit = if l.scenario.thrusters.is_some() {
            [f64::INFINITY; 3]
        } else {
            l.scenario.controller.force_limit
        };
        let out = Simulation::new(l)?.run(|_| {})?;
        let n = out.summary.modules.len().min(out.log.modules.len()) as u32;
        per_seed.push((0..n).map(|i| metrics(&out, i, dt, from, limit)).collect());
        if first.is_none() {
            first = Some(out);
        }
    }
    let modules = per_seed[0].len();
    let combined = (0..modules)
        .map(|i| combine(&per_seed.iter().map(|s| s[i].clone()).collect::<Vec<_>>()))
        .collect();
    Ok((combined, first.expect("at least one seed")))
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

fn parse_seeds(s: &str) -> Result<Vec<u64>, Box<dyn std::error::Error>> {
    Ok(s.split(',')
        .map(|x| x.trim().parse::<u64>())
        .collect::<Result<_, _>>()?)
}

/// The fair tuning grid (see the module docs).
fn tune(
    args: &Args,
    base: &LoadedScenario,
    seeds: &[u64],
) -> Result<(), Box<dyn std::error::Error>> {
    let model = ControllerModel::from_params(&base.vessel, &base.scenario.controller.model_error)?;
    let l_r = base.scenario.controller.law.l_r();
    let adapt = match &base.scenario.controller.law {
        DscLaw::Adaptive(_, a) => Some(*a),
        _ => None,
    };
    let dsc =
        |w: [f64; 3], rho: [f64; 3], tw: [f64; 3]| -> Result<DscLaw, Box<dyn std::error::Error>> {
            let g = DscGains::pole_placement(&model.m, w, rho, tw, l_r)?;
            Ok(match adapt {
                Some(a) => DscLaw::Adaptive(g, a),
                None => DscLaw::Robust(g),
            })
        };
    let pid_base = match pid_law(l_r)? {
        DscLaw::Pid(PidSpec::PolePlacement(t)) => t,
        _ => return Err("examples/laws/pid.ron must be Pid(PolePlacement(..))".into()),
    };
    let pid = |w: [f64; 3], z: [f64; 3]| {
        DscLaw::Pid(PidSpec::PolePlacement(PidTuning {
            omega_n: w,
            zeta: z,
            ..pid_base
        }))
    };
    // a candidate is admissible only if it also settles within `robust_settle_s` with the
    // controller's (and observer's) model off by ±30 % (M×1.3, D×0.7 and M×0.7, D×1.3, first
    // seed), as tests/fig4_single_dp.rs demands of the shipped law
    let eval = |law: &DscLaw| -> Result<Metrics, Box<dyn std::error::Error>> {
        let (m, _) = run_law(base, law, seeds, args.from, args.raw)?;
        let mut m = m[0].clone();
        for (mass_scale, damping_scale) in [(1.3, 0.7), (0.7, 1.3)] {
            let mut b = base.clone();
            b.scenario.controller.model_error = flotilla::control::ModelError {
                mass_scale,
                damping_scale,
            };
            let (r, _) = run_law(&b, law, &seeds[..1], args.from, args.raw)?;
            if r[0].settle_s.is_none_or(|t| t > args.robust_settle_s) {
                m.settle_s = None;
            }
        }
        Ok(m)
    };
    let ok = |m: &Metrics| {
        m.settle_s.is_some()
            && m.rms_rate_n_s <= args.budget_force
            && m.rms_moment_rate_nm_s <= args.budget_moment
    };
    println!(
        "tuning on seeds {seeds:?}, budgets: RMS dF/dt ≤ {} N/s, RMS dN/dt ≤ {} N·m/s, window from {} s",
        args.budget_force, args.budget_moment, args.from
    );
    let list = |s: &str| -> Result<Vec<f64>, Box<dyn std::error::Error>> {
        Ok(s.split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()?)
    };
    let ws = list(&args.grid_omega)?;
    let zetas = list(&args.grid_zeta)?;
    let rhos = list(&args.grid_rho)?;
    let tws = list(&args.grid_t_omega)?;
    // --- PID: ζ ∈ {0.8, 1}, ω_n surge/sway then yaw
    let mut best_p: Option<([f64; 3], [f64; 3], Metrics)> = None;
    for &z in &zetas {
        for &w in &ws {
            let (wv, zv) = ([w, w, 0.5], [z, z, 1.0]);
            let m = eval(&pid(wv, zv))?;
            println!(
                "pid  ω=({w}, {w}, 0.5) ζ={z}: rms pos {:.3} mm, rms yaw {:.4}°, dF/dt {:.3}, dN/dt {:.4} {}",
                m.rms_pos_mm,
                m.rms_yaw_deg,
                m.rms_rate_n_s,
                m.rms_moment_rate_nm_s,
                if ok(&m) { "ok" } else { "-" }
            );
            if m.settle_s.is_some()
                && m.rms_rate_n_s <= args.budget_force
                && best_p
                    .as_ref()
                    .is_none_or(|b| m.rms_pos_mm < b.2.rms_pos_mm)
            {
                best_p = Some((wv, zv, m));
            }
        }
    }
    let (mut pw, mut pz, _) = best_p.ok_or("no PID candidate within the force budget")?;
    let mut best_yaw: Option<(f64, f64, Metrics)> = None;
    for &z in &zetas {
        for &w in &ws {
            let m = eval(&pid([pw[0], pw[1], w], [pz[0], pz[1], z]))?;
            println!(
                "pid  yaw ω={w} ζ={z}: rms yaw {:.4}°, dN/dt {:.4}, rms pos {:.3} mm, dF/dt {:.3} {}",
                m.rms_yaw_deg,
                m.rms_moment_rate_nm_s,
                m.rms_pos_mm,
                m.rms_rate_n_s,
                if ok(&m) { "ok" } else { "-" }
            );
            if ok(&m)
                && best_yaw
                    .as_ref()
                    .is_none_or(|b| m.rms_yaw_deg < b.2.rms_yaw_deg)
            {
                best_yaw = Some((w, z, m));
            }
        }
    }
    let (yw, yz, pm) = best_yaw.ok_or("no PID yaw candidate within the budgets")?;
    pw[2] = yw;
    pz[2] = yz;
    println!(
        "PID chosen: omega_n: {pw:?}, zeta: {pz:?} → rms pos {:.3} mm, rms yaw {:.4}°, dF/dt {:.3} N/s, dN/dt {:.4} N·m/s",
        pm.rms_pos_mm, pm.rms_yaw_deg, pm.rms_rate_n_s, pm.rms_moment_rate_nm_s
    );
    // --- DSC: ω (λ), ρ (inner pole ratio), τ_ω (T ω), within the PID's *achieved* rates: the
    // DSC never gets more thrust chatter than the baseline (conservative for the DSC)
    let (bf, bm) = (pm.rms_rate_n_s, pm.rms_moment_rate_nm_s);
    println!(
        "DSC budgets = the PID's achieved rates: RMS dF/dt ≤ {bf:.3} N/s, RMS dN/dt ≤ {bm:.4} N·m/s"
    );
    let dok =
        |m: &Metrics| m.settle_s.is_some() && m.rms_rate_n_s <= bf && m.rms_moment_rate_nm_s <= bm;
    let mut best_d: Option<(f64, f64, f64, Metrics)> = None;
    for &rho in &rhos {
        for &tw in &tws {
            for &w in &ws {
                let m = eval(&dsc([w, w, 0.5], [rho, rho, 2.0], [tw, tw, 0.2])?)?;
                println!(
                    "dsc  λ={w} ρ={rho} Tω={tw}: rms pos {:.3} mm, rms yaw {:.4}°, dF/dt {:.3}, dN/dt {:.4} {}",
                    m.rms_pos_mm,
                    m.rms_yaw_deg,
                    m.rms_rate_n_s,
                    m.rms_moment_rate_nm_s,
                    if dok(&m) { "ok" } else { "-" }
                );
                if m.settle_s.is_some()
                    && m.rms_rate_n_s <= bf
                    && best_d
                        .as_ref()
                        .is_none_or(|b| m.rms_pos_mm < b.3.rms_pos_mm)
                {
                    best_d = Some((w, rho, tw, m));
                }
            }
        }
    }
    let (dw, drho, dtw, _) = best_d.ok_or("no DSC candidate within the force budget")?;
    let mut best_dy: Option<(f64, f64, f64, Metrics)> = None;
    for &rho in &rhos {
        for &tw in &tws {
            for &w in &ws {
                let m = eval(&dsc([dw, dw, w], [drho, drho, rho], [dtw, dtw, tw])?)?;
                println!(
                    "dsc  yaw λ={w} ρ={rho} Tω={tw}: rms yaw {:.4}°, dN/dt {:.4}, rms pos {:.3} mm, dF/dt {:.3} {}",
                    m.rms_yaw_deg,
                    m.rms_moment_rate_nm_s,
                    m.rms_pos_mm,
                    m.rms_rate_n_s,
                    if dok(&m) { "ok" } else { "-" }
                );
                if dok(&m)
                    && best_dy
                        .as_ref()
                        .is_none_or(|b| m.rms_yaw_deg < b.3.rms_yaw_deg)
                {
                    best_dy = Some((w, rho, tw, m));
                }
            }
        }
    }
    let (yw, yrho, ytw, dm) = best_dy.ok_or("no DSC yaw candidate within the budgets")?;
    let g = DscGains::pole_placement(
        &model.m,
        [dw, dw, yw],
        [drho, drho, yrho],
        [dtw, dtw, ytw],
        l_r,
    )?;
    println!(
        "DSC chosen: ω {:?}, ρ {:?}, Tω {:?} → l1: {:?}, kd: {:?}, t_filter_s: {:?} → rms pos {:.3} mm, rms yaw {:.4}°, dF/dt {:.3} N/s, dN/dt {:.4} N·m/s",
        [dw, dw, yw],
        [drho, drho, yrho],
        [dtw, dtw, ytw],
        g.l1,
        g.kd,
        g.t_filter_s,
        dm.rms_pos_mm,
        dm.rms_yaw_deg,
        dm.rms_rate_n_s,
        dm.rms_moment_rate_nm_s
    );
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let base = load(&args.scenario)?;
    let seeds = match &args.seeds {
        Some(s) => parse_seeds(s)?,
        None => vec![base.scenario.seed],
    };
    if args.tune {
        return tune(&args, &base, &seeds);
    }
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
