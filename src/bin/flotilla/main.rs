//! The `flotilla` command-line program. Each subcommand is a thin shell over the library; new
//! subcommands live in their own file beside this one (one `mod` line and one enum variant here).
//!
//! The `flotilla` command line: run scenarios, validate and model-check protocol automata.
//!
//! Only this file prints; the library returns typed errors.

mod campaign;
mod check;
#[cfg(feature = "zenoh")]
mod fleet;
#[cfg(feature = "zenoh")]
mod keys;
#[cfg(feature = "zenoh")]
mod net;
#[cfg(feature = "zenoh")]
mod node;
#[cfg(feature = "zenoh")]
mod op;
#[cfg(feature = "zenoh")]
mod world;

use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

mod run;
mod view;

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
        /// Also write `replay.html`, a self-contained replay viewer of the run.
        #[arg(long)]
        html: bool,
    },
    /// Write `replay.html` for a finished run folder (reads its `replay.json`).
    View {
        /// The run's output folder.
        out_dir: PathBuf,
    },
    /// Model-check protocol automata (a folder or files; `properties.ron` declares properties).
    ///
    /// Exit status: 0 every property holds; 1 some property fails (counterexample printed);
    /// 2 the check could not run (invalid files, bad arguments, binding error); 3 inconclusive
    /// (the state or time bound stopped the search before every property was decided).
    Check(check::CheckArgs),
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
        /// A folder of manoeuvre specs the automata may command, besides the default spec of
        /// each kind (a scenario's `manoeuvres: Dir(..)`).
        #[arg(long, value_name = "DIR")]
        manoeuvre_dir: Option<PathBuf>,
    },
    /// Monte-Carlo campaign: a scenario over seeds × a parameter grid, in parallel
    /// (`campaign merge` joins shards).
    Campaign(campaign::CampaignArgs),
    /// Validate protocol automata (RON files or folders of them); errors refuse, warnings don't.
    Validate {
        /// Files or folders.
        #[arg(required = true)]
        paths: Vec<PathBuf>,
        /// A folder of manoeuvre specs the automata may command, besides the default spec of
        /// each kind (a scenario's `manoeuvres: Dir(..)`).
        #[arg(long, value_name = "DIR")]
        manoeuvre_dir: Option<PathBuf>,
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
    /// A fleet's keys for mTLS: `flotilla keys init DIR SCENARIO`.
    #[cfg(feature = "zenoh")]
    Keys(keys::KeysArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // zenoh's own log (links, TLS, access control) when RUST_LOG asks for it
    #[cfg(feature = "zenoh")]
    if std::env::var_os("RUST_LOG").is_some() {
        zenoh::try_init_log_from_env();
    }
    let result = match cli.command {
        None => run::run(None, None, false, None, false),
        Some(Command::Run {
            scenario,
            out,
            json,
            threads,
            html,
        }) => run::run(scenario.as_deref(), out, json, threads, html),
        Some(Command::View { out_dir }) => view::view(&out_dir),
        Some(Command::Validate {
            paths,
            manoeuvre_dir,
        }) => validate(&paths, manoeuvre_dir.as_deref()),
        Some(Command::Campaign(args)) => campaign::campaign(args),
        Some(Command::Check(a)) => check::check_command(a),
        Some(Command::Dot {
            paths,
            reachable,
            movers,
            manoeuvres,
            manoeuvre_dir,
        }) => dot(&paths, reachable, movers, manoeuvres, manoeuvre_dir),
        #[cfg(feature = "zenoh")]
        Some(Command::World(a)) => world::world(a),
        #[cfg(feature = "zenoh")]
        Some(Command::Node(a)) => node::node(a),
        #[cfg(feature = "zenoh")]
        Some(Command::Fleet(a)) => fleet::fleet(a),
        #[cfg(feature = "zenoh")]
        Some(Command::Op(a)) => op::op(a),
        #[cfg(feature = "zenoh")]
        Some(Command::Keys(a)) => keys::keys(a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            let mut shown = e.to_string();
            eprintln!("error: {shown}");
            let mut src = std::error::Error::source(e.as_ref());
            while let Some(s) = src {
                // a cause the message already spells out (e.g. "path: No such file") once
                let text = s.to_string();
                if !shown.contains(&text) {
                    eprintln!("  caused by: {text}");
                    shown = text;
                }
                src = s.source();
            }
            ExitCode::FAILURE
        }
    }
}

type AnyResult<T> = Result<T, Box<dyn std::error::Error>>;

fn dot(
    paths: &[PathBuf],
    reachable: bool,
    movers: usize,
    manoeuvres: bool,
    manoeuvre_dir: Option<PathBuf>,
) -> AnyResult<ExitCode> {
    use flotilla::protocol::loader;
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
            manoeuvre_dir,
            ..Default::default()
        };
        emit(&flotilla::verify::reachable_dot(&opts)?);
        return Ok(ExitCode::SUCCESS);
    }
    // Automata only (a folder's property files are not automata); render everything before
    // printing anything, so a bad file leaves no partial output.
    let result = loader::ManoeuvreNames::from_dir(manoeuvre_dir.as_deref())
        .and_then(|names| loader::load_files(&loader::collect(paths)?.automata, &names));
    match result {
        Ok(automata) => {
            let text: String = automata
                .iter()
                .map(flotilla::verify::automaton_dot)
                .collect();
            emit(&text);
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => {
            eprintln!("{:?}", miette::Report::new(e));
            Ok(ExitCode::FAILURE)
        }
    }
}

fn validate(paths: &[PathBuf], manoeuvre_dir: Option<&Path>) -> AnyResult<ExitCode> {
    use flotilla::protocol::loader;
    // a path that is not there is an error of the command line, not a finding at 0:0
    if let Some(p) = paths.iter().find(|p| std::fs::symlink_metadata(p).is_err()) {
        return Err(format!("{}: no such file or folder", p.display()).into());
    }
    let names = loader::ManoeuvreNames::from_dir(manoeuvre_dir)?;
    let facts = flotilla::verify::commands::Facts::load(manoeuvre_dir, None)?;
    let (n, report) = flotilla::verify::validate::validate_paths_with_table(paths, &names, &facts);
    if n == 0 && report.errors.is_empty() {
        // issue 12: a folder without .ron files is not "0 file(s), 0 errors"
        return Err(format!(
            "no .ron files in {}",
            paths
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )
        .into());
    }
    for f in report.errors.iter().chain(report.warnings.iter()) {
        eprintln!("{:?}", miette::Report::new(f.clone()));
    }
    println!(
        "{} file(s): {} error(s), {} warning(s)",
        n,
        report.errors.len(),
        report.warnings.len()
    );
    Ok(if report.is_ok() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// Print without panicking on a closed pipe (`flotilla run | head`).
fn emit(text: &str) {
    use std::io::Write;
    let _ = std::io::stdout().lock().write_all(text.as_bytes());
}
