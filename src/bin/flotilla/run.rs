//! `flotilla run`: one scenario in the simulator, its outputs written (log, trace, summary,
//! plots, and the replay page with `--html`) and its summary printed. `flotilla world` writes
//! and prints the same ([`write_outputs`], [`print_summary`]).

use super::{AnyResult, emit, view};
use flotilla::sim::{LoadedScenario, RunOutput, Simulation, plot};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

pub fn run(
    path: Option<&Path>,
    out: Option<PathBuf>,
    json: bool,
    threads: Option<usize>,
    html: bool,
) -> AnyResult<ExitCode> {
    let loaded = match path {
        Some(p) => LoadedScenario::load(p)?,
        None => LoadedScenario::default_scenario()?,
    };
    let name = loaded.scenario.name.clone();
    // the name was checked at load (one safe path component: never `..`, absolute or with a
    // separator), so the default folder stays under out/
    flotilla::sim::scenario::safe_name(&name).map_err(|e| format!("scenario name: {e}"))?;
    let out = out.unwrap_or_else(|| PathBuf::from("out").join(&name));
    let threads = threads.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
    });
    let sim = Simulation::new(loaded)?.with_threads(threads)?;
    let extras = flotilla::viewer::RunExtras::of(&sim);
    let force_limit = sim.loaded.scenario.controller.force_limit;
    let duration = sim.loaded.scenario.duration_s;
    // created before the run (an unwritable folder fails fast), removed again if the run fails
    let created = !out.exists();
    std::fs::create_dir_all(&out).map_err(|e| format!("output folder {}: {e}", out.display()))?;
    let cleanup = |out: &Path| {
        if created {
            let _ = std::fs::remove_dir_all(out);
        }
    };
    let bar = if json {
        indicatif::ProgressBar::hidden()
    } else {
        let b = indicatif::ProgressBar::new(1000);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "simulating {msg} [{bar:30}] {percent:>3}%, {elapsed} elapsed, about {eta} left",
            )
            .expect("static template")
            .progress_chars("=> "),
        );
        b.set_message(format!("{name} ({duration:.0} s)"));
        b
    };
    let output = match sim.run(|f| bar.set_position((f * 1000.0) as u64)) {
        Ok(o) => o,
        Err(e) => {
            bar.finish_and_clear();
            cleanup(&out);
            return Err(e.into());
        }
    };
    bar.finish_and_clear();
    if let Err(e) = write_outputs(&output, &out, &name, force_limit) {
        cleanup(&out);
        return Err(format!("writing {}: {e}", out.display()).into());
    }
    let data = view::write_replay_json(&output, &extras, &out)?;
    if html {
        let size = view::write_html(&data, &out)?;
        if !json {
            eprintln!(
                "wrote {} ({:.1} MB)",
                out.join("replay.html").display(),
                size as f64 / 1e6
            );
        }
    }
    if json {
        emit(&format!("{}\n", serde_json::to_string(&output.summary)?));
    } else {
        print_summary(&output, &out);
    }
    Ok(ExitCode::SUCCESS)
}

/// Pose and force plots are drawn for at most this many logged modules.
const MAX_MODULE_PLOTS: usize = 12;

pub fn write_outputs(
    o: &RunOutput,
    out: &Path,
    name: &str,
    force_limit: [f64; 3],
) -> AnyResult<()> {
    // every file through a temporary file and a rename: a link planted in the folder is
    // replaced, never written through (issue 24)
    use flotilla::sim::output;
    output::write(out, "trace.ron", o.trace_ron()?.as_bytes())?;
    output::write_with(out, "log.csv", |p| -> AnyResult<()> {
        let csv = std::fs::File::create(p)?;
        o.log.write_csv(std::io::BufWriter::new(csv))?;
        Ok(())
    })?;
    output::write(
        out,
        "summary.json",
        serde_json::to_string_pretty(&o.summary)?.as_bytes(),
    )?;
    let logged = o
        .log
        .rows
        .iter()
        .map(|r| r.module as usize + 1)
        .max()
        .unwrap_or(0);
    for m in 0..logged.min(MAX_MODULE_PLOTS) {
        // module names were checked at load: one safe path component each
        let id = &o.log.modules[m];
        output::write_with(out, &format!("pose_{id}.svg"), |p| -> AnyResult<()> {
            plot::pose_vs_time(
                &o.log,
                m as u32,
                p,
                &format!("{name}: module {id}, pose and reference"),
            )?;
            Ok(())
        })?;
        output::write_with(out, &format!("forces_{id}.svg"), |p| -> AnyResult<()> {
            plot::forces_vs_time(&o.log, m as u32, force_limit, p, &format!("{name}: {id}"))?;
            Ok(())
        })?;
    }
    output::write_with(out, "surge.svg", |p| -> AnyResult<()> {
        plot::surge_all(&o.log, p, &format!("{name}: surge vs time"))?;
        Ok(())
    })?;
    Ok(())
}

/// A real-time factor with two significant digits below 10 (issue 24: 0.11× printed as 0×).
fn real_time(f: f64) -> String {
    if !f.is_finite() {
        "-".into()
    } else if f >= 10.0 {
        format!("{f:.0}")
    } else if f >= 1.0 {
        format!("{f:.1}")
    } else {
        format!("{f:.2}")
    }
}

pub fn print_summary(o: &RunOutput, out: &Path) {
    use std::fmt::Write;
    let s = &o.summary;
    let mut t = String::new();
    let _ = writeln!(
        t,
        "scenario {}: {:.1} s simulated in {} steps, {:.3} s wall ({}× real time), {} module(s)",
        s.scenario,
        s.duration_s,
        s.steps,
        s.wall_s,
        real_time(s.real_time_factor),
        s.module_count
    );
    let _ = writeln!(
        t,
        "{:<8} {:>9} {:>10} {:>10} {:>9} {:>9} {:>8} {:>16} {:>16}",
        "module",
        "settle_s",
        "rms_pos_m",
        "max_pos_m",
        "rms_yaw°",
        "max_yaw°",
        "peak_N",
        "manoeuvre",
        "protocol"
    );
    for m in s.modules.iter().take(20) {
        let settle = m
            .settle_time_s
            .map(|t| format!("{t:.2}"))
            .unwrap_or_else(|| "never".into());
        let _ = writeln!(
            t,
            "{:<8} {:>9} {:>10.4} {:>10.4} {:>9.3} {:>9.3} {:>8.2} {:>16} {:>16}",
            m.id,
            settle,
            m.rms_pos_error_m,
            m.max_pos_error_m,
            m.rms_yaw_error_deg,
            m.max_yaw_error_deg,
            m.peak_force_n,
            m.final_manoeuvre,
            m.protocol_state.as_deref().unwrap_or("-")
        );
    }
    if s.modules.len() > 20 {
        let _ = writeln!(t, "… {} more modules in summary.json", s.modules.len() - 20);
    }
    // refused commands: the vessel did not do what its protocol commanded (issue 24)
    let refused: Vec<(&str, &flotilla::supervisor::Refusal)> = s
        .modules
        .iter()
        .flat_map(|m| m.refusals.iter().map(move |r| (m.id.as_str(), r)))
        .collect();
    if !refused.is_empty() {
        let _ = writeln!(
            t,
            "refused commands: {} (the vessel kept its manoeuvre; summary.json lists them all)",
            refused.len()
        );
        for (id, r) in refused.iter().take(10) {
            let _ = writeln!(
                t,
                "  {id} at {:.2} s: {} refused: {}",
                r.t_s, r.manoeuvre, r.condition
            );
        }
        if refused.len() > 10 {
            let _ = writeln!(t, "  … {} more", refused.len() - 10);
        }
    }
    if !s.edges.is_empty() {
        let _ = writeln!(
            t,
            "formation: peak relative error {:.4} m, final spacing error {:.4} m",
            s.peak_relative_pos_error_m, s.final_spacing_error_m
        );
    }
    if let Some(d) = s.min_separation_m {
        let _ = writeln!(
            t,
            "closest approach between modules (centre to centre): {d:.3} m"
        );
    }
    if let Some(n) = &s.network {
        let _ = writeln!(
            t,
            "network: {} sent, {} dropped, {} duplicated, {} delivered",
            n.sent, n.dropped, n.duplicated, n.delivered
        );
    }
    let _ = writeln!(
        t,
        "wrote {}/{{log.csv, trace.ron, summary.json, replay.json, *.svg}}",
        out.display()
    );
    emit(&t);
}
