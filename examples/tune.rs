//! The tuning search behind the shipped gains: the DSC and the PID baseline searched under the
//! same constraints on the same scenario and seeds, and the frontier of both (RMS position error
//! against RMS thrust rate) drawn as an SVG.
//!
//!     cargo run --release --example tune
//!     cargo run --release --example tune -- --seeds 101,102,103 --from 60 --svg docs/figures/tuning_frontier.svg
//!
//! Procedure (docs/control-comparison.md, "The tuning search"):
//!
//! 1. Surge/sway stage. Each law's surge/sway grid (yaw held at the law's nominal yaw gains):
//!    PID pole placement ω_n × ζ × κ (k_i = κ ω_n k_p) over the whole grid, ζ down to 0.4 (no
//!    corner of the baseline's space left out); DSC pole placement λ × ρ × Tω
//!    (`DscGains::pole_placement`), optionally × the bias adaptation gain Γ_b of eq (25)
//!    (`--dsc-gamma-bias`, the DSC's integral-like knob, as κ is the PID's).
//! 2. A candidate is *admissible* when, on every tuning seed, it settles within `--settle-s`, its
//!    RMS thrust rate is ≤ `--budget-force` and its RMS moment rate ≤ `--budget-moment`, and it
//!    also settles within `--settle-s` with the controller's (and observer's) model off by ±30 %
//!    (M×1.3, D×0.7 and M×0.7, D×1.3; first tuning seed).
//! 3. The DSC is the admissible candidate with the lowest RMS position error; the PID is the
//!    admissible candidate with the lowest RMS position error **at equal or lower thrust and
//!    moment rates than the chosen DSC** (the comparison the issue asks for). Also printed: the
//!    best PID within the budgets alone.
//! 4. Yaw stage, the same with the yaw grids, the surge/sway choice fixed, on RMS yaw error.
//!
//! Statistics from max(settle, `--from`) to the end (true LF state, every step). Output: every
//! candidate on stdout, the chosen gains as RON (`out/tune/dsc.ron`, `out/tune/pid.ron`),
//! `out/tune/candidates.json`, and the frontier SVG (`--svg`).

use clap::Parser;
use flotilla::control::pid::{PidSpec, PidTuning};
use flotilla::control::{ControllerModel, DscGains, DscLaw, ModelError};
use flotilla::sim::LoadedScenario;
use plotters::prelude::*;
use std::path::PathBuf;

#[path = "common/laws.rs"]
mod laws;
use laws::{Metrics, load, parse_seeds, pid_law, run_law};

type Res<T> = Result<T, Box<dyn std::error::Error>>;

#[derive(Parser)]
#[command(about = "Search the DSC and the PID under the same constraints; draw the frontier")]
struct Args {
    /// Scenario RON file.
    #[arg(long, default_value = "examples/scenarios/fig4_single_dp.ron")]
    scenario: PathBuf,
    /// Tuning seeds (the evaluation of docs/control-comparison.md uses 1–5, none shared).
    #[arg(long, default_value = "101,102,103")]
    seeds: String,
    /// Statistics start no earlier than this time (s).
    #[arg(long, default_value_t = 60.0)]
    from: f64,
    /// Budget on the RMS thrust rate (N/s), both laws.
    #[arg(long, default_value_t = 2.0)]
    budget_force: f64,
    /// Budget on the RMS moment rate (N·m/s), both laws.
    #[arg(long, default_value_t = 0.2)]
    budget_moment: f64,
    /// Settle-time bound (s), nominal and with the ±30 % model error.
    #[arg(long, default_value_t = 60.0)]
    settle_s: f64,
    /// PID ω_n grid (rad/s), surge/sway and yaw.
    #[arg(long, default_value = "0.3,0.4,0.5,0.6,0.7")]
    pid_omega: String,
    /// PID ζ grid.
    #[arg(long, default_value = "0.4,0.55,0.7,1.0")]
    pid_zeta: String,
    /// PID κ grid (k_i = κ ω_n k_p).
    #[arg(long, default_value = "0.05,0.1,0.2")]
    pid_ki: String,
    /// DSC λ grid (rad/s), surge/sway and yaw.
    #[arg(long, default_value = "0.3,0.4,0.5,0.6,0.7")]
    dsc_omega: String,
    /// DSC inner-pole ratio ρ grid.
    #[arg(long, default_value = "0.5,1,2")]
    dsc_rho: String,
    /// DSC filter Tω grid.
    #[arg(long, default_value = "0.5,1,2")]
    dsc_t_omega: String,
    /// DSC surge/sway bias adaptation gain Γ_b grid (eq 25; the DSC's integral-like knob, as κ
    /// is the PID's); default: the scenario's own Γ_b only. Adaptive law only.
    #[arg(long)]
    dsc_gamma_bias: Option<String>,
    /// Yaw grid ω (rad/s), both laws.
    #[arg(long, default_value = "0.5,0.7,0.85,1.0")]
    yaw_omega: String,
    /// Frontier SVG.
    #[arg(long, default_value = "out/tune/frontier.svg")]
    svg: PathBuf,
    /// Output folder for the chosen gains and the candidate list.
    #[arg(long, default_value = "out/tune")]
    out: PathBuf,
    /// Instead of tuning: the phase margins of the coordinated modes of a three-module chain
    /// with the scenario's law, linearised per axis, for the paper's coupling and the
    /// normalised one (neighbour filter `--neighbour-filter-s`).
    #[arg(long)]
    margins: bool,
    /// Neighbour filter time constant for `--margins` (s).
    #[arg(long, default_value_t = 0.0)]
    neighbour_filter_s: f64,
}

type C64 = nalgebra::Complex<f64>;

/// Open loop G(jω) from the first surface s1 to the pose, one axis, linearised about a set
/// point (T → the filter, C(ν)ν ≈ 0, bias adaptation and integral left out): DSC
/// G = λ(m s + K_D)/((1 + T s)(m s² + (d + K_D) s)) from eqs (7), (9), (11), (16); PID
/// G = K_p/(m s² + (d + K_d) s).
fn open_loop(law: &DscLaw, model: &ControllerModel, axis: usize, w: f64) -> Res<C64> {
    let m = model.m[(axis, axis)];
    let d = model.linear_damping()[(axis, axis)];
    let s = C64::new(0.0, w);
    Ok(match law {
        DscLaw::Robust(g) | DscLaw::Adaptive(g, _) => {
            let (l, kd, t) = (g.l1[axis], g.kd[axis], g.t_filter_s[axis]);
            (s * m + kd) * l / ((s * t + 1.0) * (s * s * m + s * (d + kd)))
        }
        DscLaw::Pid(p) => {
            let g = p.resolve(model)?;
            C64::new(g.kp[axis], 0.0) / (s * s * m + s * (d + g.kd[axis]))
        }
        DscLaw::NonlinearDamping(_) => return Err("--margins: robust, adaptive or PID law".into()),
    })
}

/// (crossover ω, phase margin °) of the mode loop L = k(jω) G(jω) (first crossing of |L| = 1
/// from above, over 1e-3–1e2 rad/s).
fn margin(l: impl Fn(f64) -> Res<C64>) -> Res<Option<(f64, f64)>> {
    let mut cross = None;
    let mut prev: Option<(f64, f64)> = None;
    for k in 0..=5000 {
        let w = 10f64.powf(-3.0 + 5.0 * k as f64 / 5000.0);
        let v = l(w)?;
        let a = v.norm();
        if let Some((_, pa)) = prev
            && pa >= 1.0
            && a < 1.0
            && cross.is_none()
        {
            let mut ph = v.arg().to_degrees();
            if ph > 0.0 {
                ph -= 360.0;
            }
            cross = Some((w, 180.0 + ph));
        }
        prev = Some((w, a));
    }
    Ok(cross)
}

fn margins(args: &Args, base: &LoadedScenario) -> Res<()> {
    let model = ControllerModel::from_params(&base.vessel, &base.scenario.controller.model_error)?;
    let law = &base.scenario.controller.law;
    let l_r = law.l_r();
    let tf = args.neighbour_filter_s;
    println!(
        "coordinated modes of a three-module chain, {} law, L_r {:?}; linearised per axis",
        args.scenario.display(),
        l_r
    );
    for (axis, name) in ["surge", "sway", "yaw"].iter().enumerate() {
        let l = l_r[axis];
        let f = |w: f64| C64::new(1.0, 0.0) / (C64::new(0.0, w * tf) + 1.0);
        // paper: A = I + L_r Lap, Laplacian eigenvalues 0, 1, 3
        for mu in [0.0, 1.0, 3.0] {
            let c = margin(|w| Ok(open_loop(law, &model, axis, w)? * (1.0 + l * mu)))?;
            println!(
                "{name}: paper, mode gain 1 + L_r·{mu}: crossover {}",
                c.map(|(w, pm)| format!("{w:.3} rad/s, phase margin {pm:.1}°"))
                    .unwrap_or_else(|| "none".into())
            );
        }
        // normalised: A(s) = I − F(s) W, W = D⁻¹ L_r Adj, eigenvalues 0, ±√(2ab)
        let (a, b) = (l / (1.0 + l), l / (1.0 + 2.0 * l));
        let lam = (2.0 * a * b).sqrt();
        for wk in [lam, 0.0, -lam] {
            let c =
                margin(
                    |w| Ok(open_loop(law, &model, axis, w)? * (C64::new(1.0, 0.0) - f(w) * wk)),
                )?;
            println!(
                "{name}: normalised (F: {tf} s), mode 1 − F·{wk:+.3}: crossover {}",
                c.map(|(w, pm)| format!("{w:.3} rad/s, phase margin {pm:.1}°"))
                    .unwrap_or_else(|| "none".into())
            );
        }
    }
    Ok(())
}

/// One evaluated candidate.
#[derive(Clone, Debug, serde::Serialize)]
struct Candidate {
    law: &'static str,
    stage: &'static str,
    /// Human-readable parameters.
    params: String,
    #[serde(skip)]
    spec: DscLaw,
    admissible: bool,
    why_not: String,
    m: Metrics,
}

fn list(s: &str) -> Res<Vec<f64>> {
    Ok(s.split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()?)
}

struct Ctx<'a> {
    args: &'a Args,
    base: &'a LoadedScenario,
    seeds: Vec<u64>,
}

impl Ctx<'_> {
    /// Metrics on the tuning seeds (mean; settle: latest) and the admissibility verdict.
    fn eval(&self, law: &DscLaw) -> Res<(Metrics, bool, String)> {
        let (m, _) = run_law(self.base, law, &self.seeds, self.args.from, false)?;
        let m = m[0].clone();
        let a = self.args;
        let mut why = Vec::new();
        if m.settle_s.is_none_or(|t| t > a.settle_s) {
            why.push(format!("settle {:?}", m.settle_s));
        }
        if m.rms_rate_n_s.is_nan() || m.rms_rate_n_s > a.budget_force {
            why.push(format!("dF/dt {:.3}", m.rms_rate_n_s));
        }
        if m.rms_moment_rate_nm_s.is_nan() || m.rms_moment_rate_nm_s > a.budget_moment {
            why.push(format!("dN/dt {:.4}", m.rms_moment_rate_nm_s));
        }
        if why.is_empty() {
            for (mass_scale, damping_scale) in [(1.3, 0.7), (0.7, 1.3)] {
                let mut b = self.base.clone();
                b.scenario.controller.model_error = ModelError {
                    mass_scale,
                    damping_scale,
                };
                let (r, _) = run_law(&b, law, &self.seeds[..1], a.from, false)?;
                if r[0].settle_s.is_none_or(|t| t > a.settle_s) {
                    why.push(format!(
                        "M×{mass_scale} D×{damping_scale}: settle {:?}",
                        r[0].settle_s
                    ));
                }
            }
        }
        Ok((m, why.is_empty(), why.join(", ")))
    }
}

fn report(c: &Candidate) {
    println!(
        "{:4} {:5} {:44} pos {:6.3} mm  max {:6.2} mm  yaw {:.4}°  dF/dt {:6.3} N/s  dN/dt {:.4} N·m/s  {}",
        c.law,
        c.stage,
        c.params,
        c.m.rms_pos_mm,
        c.m.max_pos_mm,
        c.m.rms_yaw_deg,
        c.m.rms_rate_n_s,
        c.m.rms_moment_rate_nm_s,
        if c.admissible {
            "ok".to_string()
        } else {
            format!("- {}", c.why_not)
        }
    );
}

/// Lowest `key` among admissible candidates of `law` in `stage` whose rates are ≤ `cap`.
fn best<'a>(
    cs: &'a [Candidate],
    law: &str,
    stage: &str,
    cap: (f64, f64),
    key: fn(&Metrics) -> f64,
) -> Option<&'a Candidate> {
    cs.iter()
        .filter(|c| c.law == law && c.stage == stage && c.admissible)
        .filter(|c| c.m.rms_rate_n_s <= cap.0 && c.m.rms_moment_rate_nm_s <= cap.1)
        .min_by(|a, b| key(&a.m).total_cmp(&key(&b.m)))
}

/// Pareto front (rate ascending, error strictly decreasing) of the admissible points.
fn front(pts: &mut [(f64, f64)]) -> Vec<(f64, f64)> {
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut f: Vec<(f64, f64)> = Vec::new();
    for &p in pts.iter() {
        if f.last().is_none_or(|l| p.1 < l.1) {
            f.push(p);
        }
    }
    f
}

fn frontier_svg(path: &std::path::Path, cs: &[Candidate], chosen: &[&Candidate]) -> Res<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let pts = |law: &str| -> Vec<(f64, f64)> {
        cs.iter()
            .filter(|c| c.law == law && c.stage == "xy" && c.admissible)
            .map(|c| (c.m.rms_rate_n_s, c.m.rms_pos_mm))
            .collect()
    };
    let (mut pd, mut pp) = (pts("dsc"), pts("pid"));
    let all: Vec<_> = pd.iter().chain(pp.iter()).copied().collect();
    let xmax = all.iter().map(|p| p.0).fold(0.1, f64::max) * 1.05;
    let ymin = all
        .iter()
        .map(|p| p.1)
        .fold(f64::INFINITY, f64::min)
        .min(10.0)
        * 0.95;
    let ymax = all.iter().map(|p| p.1).fold(0.0, f64::max).max(ymin + 0.1) * 1.05;
    let root = SVGBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Fig. 4 tuning frontier: RMS position error vs RMS thrust rate (admissible candidates)",
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..xmax, ymin..ymax)?;
    chart
        .configure_mesh()
        .x_desc("RMS thrust rate dF/dt (N/s)")
        .y_desc("RMS position error (mm)")
        .draw()?;
    for (name, pts, c) in [("DSC", &mut pd, BLUE), ("PID", &mut pp, RED)] {
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 3, c.mix(0.35).filled())))?
            .label(format!("{name} candidates"))
            .legend(move |(x, y)| Circle::new((x + 9, y), 3, c.mix(0.35).filled()));
        let f = front(pts);
        chart
            .draw_series(LineSeries::new(f, ShapeStyle::from(&c).stroke_width(2)))?
            .label(format!("{name} frontier"))
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], c));
    }
    for c in chosen {
        let col = if c.law == "dsc" { BLUE } else { RED };
        chart.draw_series(std::iter::once(TriangleMarker::new(
            (c.m.rms_rate_n_s, c.m.rms_pos_mm),
            9,
            col.filled(),
        )))?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()?;
    root.present()?;
    Ok(())
}

fn main() -> Res<()> {
    let args = Args::parse();
    let base = load(&args.scenario)?;
    if args.margins {
        return margins(&args, &base);
    }
    let cx = Ctx {
        args: &args,
        base: &base,
        seeds: parse_seeds(&args.seeds)?,
    };
    let model = ControllerModel::from_params(&base.vessel, &base.scenario.controller.model_error)?;
    let l_r = base.scenario.controller.law.l_r();
    let adapt = match &base.scenario.controller.law {
        DscLaw::Adaptive(_, a) => Some(*a),
        _ => None,
    };
    // Γ_b (surge, sway) of the candidate; `None`: the scenario's.
    let dsc = |w: [f64; 3], rho: [f64; 3], tw: [f64; 3], gb: Option<f64>| -> Res<DscLaw> {
        let g = DscGains::pole_placement(&model.m, w, rho, tw, l_r)?;
        Ok(match adapt {
            Some(mut a) => {
                if let Some(gb) = gb {
                    a.gamma_bias[0] = gb;
                    a.gamma_bias[1] = gb;
                }
                DscLaw::Adaptive(g, a)
            }
            None => DscLaw::Robust(g),
        })
    };
    let gammas: Vec<Option<f64>> = match (&args.dsc_gamma_bias, adapt) {
        (None, _) => vec![None],
        (Some(_), None) => {
            return Err("--dsc-gamma-bias: the scenario's law is not adaptive".into());
        }
        (Some(l), Some(_)) => list(l)?.into_iter().map(Some).collect(),
    };
    let pid_base = match pid_law(l_r)? {
        DscLaw::Pid(PidSpec::PolePlacement(t)) => t,
        _ => return Err("examples/laws/pid.ron must be Pid(PolePlacement(..))".into()),
    };
    let pid = |w: [f64; 3], z: [f64; 3], k: f64| {
        DscLaw::Pid(PidSpec::PolePlacement(PidTuning {
            omega_n: w,
            zeta: z,
            ki_ratio: k,
            ..pid_base
        }))
    };
    println!(
        "tuning {} on seeds {:?}, from {} s; both laws: settle ≤ {} s (also at M×1.3 D×0.7, M×0.7 D×1.3), RMS dF/dt ≤ {} N/s, RMS dN/dt ≤ {} N·m/s",
        args.scenario.display(),
        cx.seeds,
        args.from,
        args.settle_s,
        args.budget_force,
        args.budget_moment
    );
    let mut cs: Vec<Candidate> = Vec::new();
    let push = |cs: &mut Vec<Candidate>,
                law: &'static str,
                stage: &'static str,
                params: String,
                spec: DscLaw|
     -> Res<()> {
        let (m, admissible, why_not) = cx.eval(&spec)?;
        let c = Candidate {
            law,
            stage,
            params,
            spec,
            admissible,
            why_not,
            m,
        };
        report(&c);
        cs.push(c);
        Ok(())
    };
    // nominal yaw during the surge/sway stage
    let (pid_yaw, dsc_yaw) = ((0.7, 1.0), (0.85, 1.0, 2.0));
    for &w in &list(&args.pid_omega)? {
        for &z in &list(&args.pid_zeta)? {
            for &k in &list(&args.pid_ki)? {
                let spec = pid([w, w, pid_yaw.0], [z, z, pid_yaw.1], k);
                push(&mut cs, "pid", "xy", format!("ω_n {w} ζ {z} κ {k}"), spec)?;
            }
        }
    }
    for &w in &list(&args.dsc_omega)? {
        for &rho in &list(&args.dsc_rho)? {
            for &tw in &list(&args.dsc_t_omega)? {
                for &gb in &gammas {
                    let spec = dsc(
                        [w, w, dsc_yaw.0],
                        [rho, rho, dsc_yaw.1],
                        [tw, tw, dsc_yaw.2],
                        gb,
                    )?;
                    let params = match gb {
                        Some(gb) => format!("λ {w} ρ {rho} Tω {tw} Γ_b {gb}"),
                        None => format!("λ {w} ρ {rho} Tω {tw}"),
                    };
                    push(&mut cs, "dsc", "xy", params, spec)?;
                }
            }
        }
    }
    let budgets = (args.budget_force, args.budget_moment);
    let d_xy = best(&cs, "dsc", "xy", budgets, |m| m.rms_pos_mm)
        .ok_or("no admissible DSC candidate")?
        .clone();
    let p_any = best(&cs, "pid", "xy", budgets, |m| m.rms_pos_mm).cloned();
    let p_xy = best(&cs, "pid", "xy", (d_xy.m.rms_rate_n_s, budgets.1), |m| {
        m.rms_pos_mm
    })
    .ok_or("no admissible PID candidate at the DSC's thrust rate")?
    .clone();
    println!("\nsurge/sway stage:");
    report(&d_xy);
    report(&p_xy);
    if let Some(p) = &p_any {
        println!("(best PID within the budgets alone:)");
        report(p);
    }
    // yaw stage
    let (DscLaw::Pid(PidSpec::PolePlacement(pt)), Some((dw, drho, dtw))) = (
        &p_xy.spec,
        match &d_xy.spec {
            DscLaw::Adaptive(g, _) | DscLaw::Robust(g) => Some((
                g.l1[0],
                g.kd[0] / (model.m[(0, 0)] * g.l1[0]),
                g.t_filter_s[0] * g.l1[0],
            )),
            _ => None,
        },
    ) else {
        return Err("unexpected law kinds".into());
    };
    let pt = *pt;
    // the surge/sway Γ_b of the chosen DSC carries over to the yaw stage
    let dgb = match (&d_xy.spec, args.dsc_gamma_bias.is_some()) {
        (DscLaw::Adaptive(_, a), true) => Some(a.gamma_bias[0]),
        _ => None,
    };
    for &w in &list(&args.yaw_omega)? {
        for &z in &list(&args.pid_zeta)? {
            let spec = pid(
                [pt.omega_n[0], pt.omega_n[1], w],
                [pt.zeta[0], pt.zeta[1], z],
                pt.ki_ratio,
            );
            push(&mut cs, "pid", "yaw", format!("yaw ω_n {w} ζ {z}"), spec)?;
        }
        for &rho in &list(&args.dsc_rho)? {
            for &tw in &list(&args.dsc_t_omega)? {
                let spec = dsc([dw, dw, w], [drho, drho, rho], [dtw, dtw, tw], dgb)?;
                push(
                    &mut cs,
                    "dsc",
                    "yaw",
                    format!("yaw λ {w} ρ {rho} Tω {tw}"),
                    spec,
                )?;
            }
        }
    }
    let d = best(&cs, "dsc", "yaw", budgets, |m| m.rms_yaw_deg)
        .ok_or("no admissible DSC yaw candidate")?
        .clone();
    let p = best(
        &cs,
        "pid",
        "yaw",
        (d.m.rms_rate_n_s, d.m.rms_moment_rate_nm_s),
        |m| m.rms_yaw_deg,
    )
    .ok_or("no admissible PID yaw candidate at the DSC's rates")?
    .clone();
    println!("\nchosen (tuning seeds):");
    report(&d);
    report(&p);
    println!(
        "DSC vs PID at equal or lower rates: RMS position {:+.1} %, RMS yaw {:+.1} %, max position {:+.1} %",
        100.0 * (d.m.rms_pos_mm / p.m.rms_pos_mm - 1.0),
        100.0 * (d.m.rms_yaw_deg / p.m.rms_yaw_deg - 1.0),
        100.0 * (d.m.max_pos_mm / p.m.max_pos_mm - 1.0),
    );
    std::fs::create_dir_all(&args.out)?;
    for (name, c) in [("dsc", &d), ("pid", &p)] {
        let text = flotilla::ronfile::to_string(&c.spec)?;
        let f = args.out.join(format!("{name}.ron"));
        std::fs::write(
            &f,
            format!("// {}: {}\n{text}\n", c.params, args.scenario.display()),
        )?;
        println!("{name}: {text}\nwrote {}", f.display());
    }
    std::fs::write(
        args.out.join("candidates.json"),
        serde_json::to_string_pretty(&cs)?,
    )?;
    frontier_svg(&args.svg, &cs, &[&d_xy, &p_xy])?;
    println!("wrote {}", args.svg.display());
    Ok(())
}
