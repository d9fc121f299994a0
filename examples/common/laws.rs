//! Shared by `examples/compare.rs` and `examples/tune.rs`: run a scenario with a feedback law on
//! several seeds and measure each module (see `compare.rs` for the metric definitions).

#![allow(dead_code)]

use flotilla::control::DscLaw;
use flotilla::sim::{LoadedScenario, RunOutput, Simulation};
use std::path::Path;

/// `examples/laws/pid.ron`.
pub const PID_DEFAULT: &str = include_str!("../laws/pid.ron");

/// Figures of one module in one run.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Metrics {
    pub settle_s: Option<f64>,
    pub rms_pos_mm: f64,
    pub max_pos_mm: f64,
    pub rms_yaw_deg: f64,
    pub max_yaw_deg: f64,
    pub rms_force_n: f64,
    pub force_std_n: f64,
    pub mean_force_n: f64,
    pub rms_rate_n_s: f64,
    pub rms_moment_rate_nm_s: f64,
    pub energy_j: f64,
    pub impulse_ns: f64,
    pub sat_s: f64,
    pub sat_steps_under_1cm: u64,
    /// (manoeuvre, force standard deviation (N), samples)
    pub std_by_mode: Vec<(String, f64, u64)>,
}

pub fn metrics(out: &RunOutput, module: u32, dt: f64, from: f64, limit: [f64; 3]) -> Metrics {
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
pub fn combine(runs: &[Metrics]) -> Metrics {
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

pub fn load(path: &Path) -> Result<LoadedScenario, Box<dyn std::error::Error>> {
    Ok(LoadedScenario::load(path)?)
}

pub fn pid_law(l_r: [f64; 3]) -> Result<DscLaw, Box<dyn std::error::Error>> {
    let mut law: DscLaw = flotilla::ronfile::from_str(PID_DEFAULT, Path::new("laws/pid.ron"))?;
    *law.l_r_mut() = l_r;
    Ok(law)
}

/// Run `base` with `law` on every seed; per module combined metrics, and the first seed's output.
pub fn run_law(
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

/// `1,2,3` → [1, 2, 3].
pub fn parse_seeds(s: &str) -> Result<Vec<u64>, Box<dyn std::error::Error>> {
    Ok(s.split(',')
        .map(|x| x.trim().parse::<u64>())
        .collect::<Result<_, _>>()?)
}
