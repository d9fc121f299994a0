//! The `flotilla` command line: run scenarios, validate and model-check protocol automata.
//!
//! Only this file prints; the library returns typed errors.

use clap::{Parser, Subcommand};
use flotilla::sim::{LoadedScenario, RunOutput, Simulation, plot};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "flotilla",
    version,
    about = "Formation control and supervision of vessel fleets (Girard & Hedrick 2003)"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scenario (default: the embedded default scenario) and write CSV, SVG plots, summary.
    Run {
        /// Scenario RON file.
        scenario: Option<PathBuf>,
        /// Output folder (default: out/<scenario name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print the summary as one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Validate protocol automata (RON files or folders of them); errors refuse, warnings don't.
    Validate {
        /// Files or folders.
        #[arg(required = true)]
        paths: Vec<PathBuf>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        None => run(None, None, false),
        Some(Command::Run {
            scenario,
            out,
            json,
        }) => run(scenario.as_deref(), out, json),
        Some(Command::Validate { paths }) => validate(&paths),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e}");
            let mut src = std::error::Error::source(e.as_ref());
            while let Some(s) = src {
                eprintln!("  caused by: {s}");
                src = s.source();
            }
            ExitCode::FAILURE
        }
    }
}

type AnyResult<T> = Result<T, Box<dyn std::error::Error>>;

/// Expand folders into their `*.ron` files (sorted, so output order is stable).
fn expand(paths: &[PathBuf]) -> AnyResult<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in paths {
        if p.is_dir() {
            let mut v: Vec<PathBuf> = std::fs::read_dir(p)?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.extension().is_some_and(|x| x == "ron"))
                .collect();
            v.sort();
            out.extend(v);
        } else {
            out.push(p.clone());
        }
    }
    Ok(out)
}

fn validate(paths: &[PathBuf]) -> AnyResult<ExitCode> {
    let files = expand(paths)?;
    let report = flotilla::protocol::validate::validate_files(&files);
    for f in report.errors.iter().chain(report.warnings.iter()) {
        eprintln!("{:?}", miette::Report::new(f.clone()));
    }
    println!(
        "{} file(s): {} error(s), {} warning(s)",
        files.len(),
        report.errors.len(),
        report.warnings.len()
    );
    Ok(if report.is_ok() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

fn run(path: Option<&Path>, out: Option<PathBuf>, json: bool) -> AnyResult<ExitCode> {
    let loaded = match path {
        Some(p) => LoadedScenario::load(p)?,
        None => LoadedScenario::default_scenario()?,
    };
    let name = loaded.scenario.name.clone();
    let out = out.unwrap_or_else(|| PathBuf::from("out").join(&name));
    std::fs::create_dir_all(&out)?;
    let sim = Simulation::new(loaded)?;
    let bar = if json {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(100)
    };
    let output = sim.run(|f| bar.set_position((f * 100.0) as u64))?;
    bar.finish_and_clear();
    write_outputs(&output, &out, &name)?;
    if json {
        emit(&format!("{}\n", serde_json::to_string(&output.summary)?));
    } else {
        print_summary(&output, &out);
    }
    Ok(ExitCode::SUCCESS)
}

fn write_outputs(o: &RunOutput, out: &Path, name: &str) -> AnyResult<()> {
    std::fs::write(out.join("trace.ron"), o.trace_ron()?)?;
    let csv = std::fs::File::create(out.join("log.csv"))?;
    o.log.write_csv(std::io::BufWriter::new(csv))?;
    std::fs::write(
        out.join("summary.json"),
        serde_json::to_string_pretty(&o.summary)?,
    )?;
    let n = o.log.modules.len().min(3);
    for m in 0..n {
        let file = out.join(format!("pose_{}.svg", o.log.modules[m]));
        plot::pose_vs_time(
            &o.log,
            m as u32,
            &file,
            &format!("{name}: module {}", o.log.modules[m]),
        )?;
    }
    plot::surge_all(
        &o.log,
        &out.join("surge.svg"),
        &format!("{name}: surge vs time"),
    )?;
    Ok(())
}

/// Print without panicking on a closed pipe (`flotilla run | head`).
fn emit(text: &str) {
    use std::io::Write;
    let _ = std::io::stdout().lock().write_all(text.as_bytes());
}

fn print_summary(o: &RunOutput, out: &Path) {
    use std::fmt::Write;
    let s = &o.summary;
    let mut t = String::new();
    let _ = writeln!(
        t,
        "scenario {}: {:.1} s simulated in {} steps, {:.3} s wall ({:.0}× real time), {} module(s)",
        s.scenario, s.duration_s, s.steps, s.wall_s, s.real_time_factor, s.module_count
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
        "wrote {}/{{log.csv, trace.ron, summary.json, *.svg}}",
        out.display()
    );
    emit(&t);
}
