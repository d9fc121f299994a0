//! The `flotilla` command-line program. Each subcommand is a thin shell over the library; new
//! subcommands live in their own file beside this one (one `mod` line and one enum variant here).
//!
//! The `flotilla` command line: run scenarios, validate and model-check protocol automata.
//!
//! Only this file prints; the library returns typed errors.

#[cfg(feature = "zenoh")]
mod fleet;
#[cfg(feature = "zenoh")]
mod net;
#[cfg(feature = "zenoh")]
mod node;
#[cfg(feature = "zenoh")]
mod op;
#[cfg(feature = "zenoh")]
mod world;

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
        /// Threads for stepping large fleets (default: every core; results are identical for
        /// any count).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Model-check protocol automata (a folder or files; `properties.ron` declares properties).
    Check {
        /// Folder or files (automata and property files).
        #[arg(required = true)]
        paths: Vec<PathBuf>,
        /// Instances of each replicated role (the movers).
        #[arg(long, default_value_t = 2)]
        movers: usize,
        /// Capacity of every channel (1..=4).
        #[arg(long, default_value_t = 1)]
        capacity: usize,
        /// A send may be lost.
        #[arg(long)]
        lossy: bool,
        /// A send may be duplicated.
        #[arg(long)]
        duplicating: bool,
        /// Symmetry reduction over identical instances.
        #[arg(long)]
        symmetry: bool,
        /// Give up beyond this many states.
        #[arg(long, default_value_t = 20_000_000)]
        max_states: usize,
        /// Skip the recoverability check (no edge graph: faster, less memory).
        #[arg(long)]
        no_recoverability: bool,
        /// An explicit instance mix (RON `(instances: [(module, automaton, peers), ..])`)
        /// instead of one instance per role and `--movers` movers.
        #[arg(long, conflicts_with = "movers")]
        instances: Option<PathBuf>,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Graphviz DOT: an automaton, the reachable graph of a protocol (`--reachable`), or the
    /// manoeuvre transition table (`--manoeuvres`).
    Dot {
        /// An automaton file, or with --reachable the folder/files to explore.
        paths: Vec<PathBuf>,
        /// Render the reachable state graph (small protocols only).
        #[arg(long)]
        reachable: bool,
        /// Instances of each replicated role, with --reachable.
        #[arg(long, default_value_t = 1)]
        movers: usize,
        /// Render the supervisor's manoeuvre transition table.
        #[arg(long)]
        manoeuvres: bool,
    },
    /// Validate protocol automata (RON files or folders of them); errors refuse, warnings don't.
    Validate {
        /// Files or folders.
        #[arg(required = true)]
        paths: Vec<PathBuf>,
    },
    /// The world of a scenario (plant, environment, sensors) as a process over zenoh.
    #[cfg(feature = "zenoh")]
    World(world::WorldArgs),
    /// One module's onboard stack as a process over zenoh.
    #[cfg(feature = "zenoh")]
    Node(node::NodeArgs),
    /// The world and one node per module on this machine; Ctrl-C stops them all.
    #[cfg(feature = "zenoh")]
    Fleet(fleet::FleetArgs),
    /// Send an operator command to a live node (e.g. `dock`).
    #[cfg(feature = "zenoh")]
    Op(op::OpArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        None => run(None, None, false, None),
        Some(Command::Run {
            scenario,
            out,
            json,
            threads,
        }) => run(scenario.as_deref(), out, json, threads),
        Some(Command::Validate { paths }) => validate(&paths),
        Some(Command::Check {
            paths,
            movers,
            capacity,
            lossy,
            duplicating,
            symmetry,
            max_states,
            no_recoverability,
            instances,
            json,
        }) => {
            let opts = flotilla::verify::CheckOptions {
                paths,
                movers,
                capacity,
                lossy,
                duplicating,
                symmetry,
                max_states,
                recoverability: !no_recoverability,
                instances,
            };
            check(&opts, json)
        }
        Some(Command::Dot {
            paths,
            reachable,
            movers,
            manoeuvres,
        }) => dot(&paths, reachable, movers, manoeuvres),
        #[cfg(feature = "zenoh")]
        Some(Command::World(a)) => world::world(a),
        #[cfg(feature = "zenoh")]
        Some(Command::Node(a)) => node::node(a),
        #[cfg(feature = "zenoh")]
        Some(Command::Fleet(a)) => fleet::fleet(a),
        #[cfg(feature = "zenoh")]
        Some(Command::Op(a)) => op::op(a),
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

fn check(opts: &flotilla::verify::CheckOptions, json: bool) -> AnyResult<ExitCode> {
    let bar = if json {
        indicatif::ProgressBar::hidden()
    } else {
        let b = indicatif::ProgressBar::new_spinner();
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} exploring: {pos} states ({per_sec}) {elapsed}",
            )
            .expect("static template"),
        );
        b
    };
    let report = match flotilla::verify::run_check(opts, &mut |n| bar.set_position(n)) {
        Ok(r) => r,
        Err(e) => {
            bar.finish_and_clear();
            eprintln!("error: {e}");
            return Ok(ExitCode::from(2));
        }
    };
    bar.finish_and_clear();
    if json {
        emit(&format!("{}\n", serde_json::to_string_pretty(&report)?));
    } else {
        emit(&format!("{report}"));
    }
    Ok(if report.all_hold() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

fn dot(paths: &[PathBuf], reachable: bool, movers: usize, manoeuvres: bool) -> AnyResult<ExitCode> {
    if manoeuvres {
        emit(&flotilla::supervisor::transition_table_dot());
        return Ok(ExitCode::SUCCESS);
    }
    if paths.is_empty() {
        return Err("give an automaton file (or --manoeuvres)".into());
    }
    if reachable {
        let opts = flotilla::verify::CheckOptions {
            paths: paths.to_vec(),
            movers,
            ..Default::default()
        };
        emit(&flotilla::verify::reachable_dot(&opts)?);
        return Ok(ExitCode::SUCCESS);
    }
    for p in expand(paths)? {
        let names = flotilla::protocol::validate::default_manoeuvres();
        match flotilla::protocol::validate::load(&p, &names) {
            Ok((c, _)) => emit(&flotilla::verify::automaton_dot(&c)),
            Err(report) => {
                for f in &report.errors {
                    eprintln!("{:?}", miette::Report::new(f.clone()));
                }
                return Ok(ExitCode::FAILURE);
            }
        }
    }
    Ok(ExitCode::SUCCESS)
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

fn run(
    path: Option<&Path>,
    out: Option<PathBuf>,
    json: bool,
    threads: Option<usize>,
) -> AnyResult<ExitCode> {
    let loaded = match path {
        Some(p) => LoadedScenario::load(p)?,
        None => LoadedScenario::default_scenario()?,
    };
    let name = loaded.scenario.name.clone();
    let out = out.unwrap_or_else(|| PathBuf::from("out").join(&name));
    std::fs::create_dir_all(&out)?;
    let threads = threads.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
    });
    let sim = Simulation::new(loaded)?.with_threads(threads)?;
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
