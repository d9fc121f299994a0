//! The `flotilla` command-line program. Each subcommand is a thin shell over the library; new
//! subcommands live in their own file beside this one (one `mod` line and one enum variant here).
//!
//! The `flotilla` command line: run scenarios, validate and model-check protocol automata.
//!
//! Only this file prints; the library returns typed errors.

mod campaign;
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
use flotilla::sim::{LoadedScenario, RunOutput, Simulation, plot};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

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
    Check {
        /// Folder or files (automata and property files).
        #[arg(required = true)]
        paths: Vec<PathBuf>,
        /// Instances of ROLE (repeatable: `--replicate moving=3 --replicate stationary=1`).
        /// Roles not named run `--movers` times if their automaton declares peer slots, once
        /// otherwise.
        #[arg(long, value_name = "ROLE=K", value_parser = parse_replicate)]
        replicate: Vec<(String, usize)>,
        /// Shorthand: instances of every role whose automaton declares peer slots (for the
        /// docking automata, the `moving` role).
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
        /// The receiving stack's duplicate filter (with --duplicating): the second copy of a
        /// duplicated message is discarded by its receiver, as the onboard stack's per-sender
        /// sequence numbers do on FIFO links; the automata never see it. The verdicts are
        /// then those of the automata with that filter.
        #[arg(long, requires = "duplicating")]
        duplicate_filter: bool,
        /// Symmetry reduction over identical instances.
        #[arg(long)]
        symmetry: bool,
        /// Stop after this many states (violations found so far are still reported; what is
        /// not decided is "inconclusive", exit status 3).
        #[arg(long, default_value_t = 20_000_000)]
        max_states: usize,
        /// Stop after this many seconds of search (as --max-states).
        #[arg(long)]
        max_seconds: Option<f64>,
        /// Search threads (default: the machine's cores); any number gives the same counts
        /// and counterexamples.
        #[arg(long)]
        threads: Option<usize>,
        /// Skip the recoverability check (no edge graph: faster, less memory).
        #[arg(long)]
        no_recoverability: bool,
        /// Bitstate (supertrace) search with a bit array of 2^BITS bits instead of the
        /// visited states (BITS in 16..=40; 33 = 1 GiB): approximate, never proves a
        /// property (exit status 3 unless a violation is found); needs --no-recoverability.
        #[arg(long, value_name = "BITS")]
        bitstate: Option<u32>,
        /// Partial-order reduction: expand only one module's invisible steps where that is
        /// sound (ample sets, cycle proviso): fewer states, the same verdicts for invariants,
        /// reachability and deadlocks; counterexamples not necessarily shortest. Needs
        /// --lossy and --no-recoverability.
        #[arg(long)]
        por: bool,
        /// Value symmetry (with --symmetry): each mover's values of its one Range domain
        /// (the docking session numbers) are rotated to a canonical form, its messages' and
        /// the platform's copies with them; every step is checked to commute with the
        /// rotations (refused otherwise). The same verdicts; no unreduced count.
        #[arg(long, requires = "symmetry")]
        value_symmetry: bool,
        /// An explicit instance mix (RON `(instances: [(module, automaton, peers), ..])`)
        /// instead of one instance per role and `--movers` movers.
        #[arg(long, conflicts_with = "movers")]
        instances: Option<PathBuf>,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
        /// Also write the counterexamples as a message sequence chart (HTML) to this file.
        #[arg(long, value_name = "FILE")]
        html: Option<PathBuf>,
        /// A folder of manoeuvre specs the automata may command, besides the default spec of
        /// each kind (a scenario's `manoeuvres: Dir(..)`).
        #[arg(long, value_name = "DIR")]
        manoeuvre_dir: Option<PathBuf>,
        /// Dense-time check (zones): clocks for the timers, the messages in flight (delivered
        /// within [--latency, --latency + --jitter]) and the running manoeuvres (their
        /// duration contracts, from --manoeuvre-dir or `manoeuvres/` beside the automata);
        /// adds Within and NoSpuriousTimeout properties and timed counterexamples.
        #[arg(long)]
        timed: bool,
        /// With --timed: earliest delivery of a message (s).
        #[arg(long, default_value_t = 0.1, requires = "timed")]
        latency: f64,
        /// With --timed: a message not lost is delivered by latency + jitter (s).
        #[arg(long, default_value_t = 0.02, requires = "timed")]
        jitter: f64,
        /// With --timed: the time unit of the zones (s); every duration must be a multiple.
        #[arg(long, default_value_t = 0.01, requires = "timed")]
        resolution: f64,
        /// With --timed: explore only nominal runs (no message lost, duplicated or dropped,
        /// no manoeuvre ending early): the same Within and NoSpuriousTimeout verdicts, far
        /// fewer states; invariants and deadlocks then cover the nominal runs only.
        #[arg(long, requires = "timed")]
        nominal_only: bool,
        /// The manoeuvre every module's supervisor runs at the start, for the
        /// transition-table check `commands_accepted` (default `dp`, as `startup: DpAtStart`).
        #[arg(long, value_name = "NAME")]
        initial_manoeuvre: Option<String>,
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
        None => run(None, None, false, None, false),
        Some(Command::Run {
            scenario,
            out,
            json,
            threads,
            html,
        }) => run(scenario.as_deref(), out, json, threads, html),
        Some(Command::View { out_dir }) => view::view(&out_dir),
        Some(Command::Validate {
            paths,
            manoeuvre_dir,
        }) => validate(&paths, manoeuvre_dir.as_deref()),
        Some(Command::Campaign(args)) => campaign::campaign(args),
        Some(Command::Check {
            paths,
            movers,
            capacity,
            lossy,
            duplicating,
            duplicate_filter,
            symmetry,
            max_states,
            max_seconds,
            threads,
            no_recoverability,
            bitstate,
            por,
            value_symmetry,
            instances,
            json,
            replicate,
            html,
            manoeuvre_dir,
            timed,
            latency,
            jitter,
            resolution,
            nominal_only,
            initial_manoeuvre,
        }) => {
            // bounded before anything is built: the model holds at most MAX_INST instances
            // (issue 12: `--movers 2^64-1` used to allocate first)
            if movers > flotilla::verify::model::MAX_INST {
                eprintln!(
                    "error: --movers {movers}: at most {} instances in a checked system",
                    flotilla::verify::model::MAX_INST
                );
                return ExitCode::from(2);
            }
            if let Some(t) = threads
                && (t == 0 || t > flotilla::verify::max_threads())
            {
                eprintln!(
                    "error: --threads {t}: give 1..={} (4 × this machine's cores)",
                    flotilla::verify::max_threads()
                );
                return ExitCode::from(2);
            }
            if let Some((r, k)) = replicate
                .iter()
                .find(|(_, k)| *k > flotilla::verify::model::MAX_INST)
            {
                eprintln!(
                    "error: --replicate {r}={k}: at most {} instances in a checked system",
                    flotilla::verify::model::MAX_INST
                );
                return ExitCode::from(2);
            }
            if let Some((_, (r, _))) = replicate
                .iter()
                .enumerate()
                .find(|(n, (r, _))| replicate[..*n].iter().any(|(q, _)| q == r))
            {
                eprintln!("error: --replicate names role `{r}` twice: give one count per role");
                return ExitCode::from(2);
            }
            if duplicating && capacity < 2 && !json {
                eprintln!(
                    "warning: --duplicating at --capacity 1 changes nothing: a duplicated \
                     message's second copy never fits a channel of one message (use --capacity 2)"
                );
            }
            let opts = flotilla::verify::CheckOptions {
                paths,
                movers,
                capacity,
                lossy,
                duplicating,
                duplicate_filter,
                symmetry,
                max_states,
                max_seconds,
                threads: threads
                    .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
                recoverability: !no_recoverability,
                instances,
                bitstate,
                por,
                value_symmetry,
                replicate,
                manoeuvre_dir,
                initial_manoeuvre,
            };
            if timed {
                let t = flotilla::verify::timed::TimedOptions {
                    latency_s: latency,
                    jitter_s: jitter,
                    resolution_s: resolution,
                    manoeuvre_dir: None,
                    nominal_only,
                };
                return match check_timed(&opts, &t, json, html.as_deref()) {
                    Ok(c) => c,
                    Err(e) => {
                        eprintln!("error: {e}");
                        ExitCode::FAILURE
                    }
                };
            }
            check(&opts, json, html.as_deref())
        }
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

/// `ROLE=K` for `--replicate`.
fn parse_replicate(s: &str) -> Result<(String, usize), String> {
    let (r, k) = s
        .split_once('=')
        .ok_or_else(|| format!("`{s}`: expected ROLE=K, e.g. moving=3"))?;
    let k: usize = k
        .trim()
        .parse()
        .map_err(|_| format!("`{s}`: K must be a whole number"))?;
    if r.trim().is_empty() || k == 0 {
        return Err(format!("`{s}`: expected a role name and K ≥ 1"));
    }
    Ok((r.trim().to_string(), k))
}

/// Expand folders into their `*.ron` files (sorted, so output order is stable).
fn check(
    opts: &flotilla::verify::CheckOptions,
    json: bool,
    html: Option<&Path>,
) -> AnyResult<ExitCode> {
    let bar = if json {
        indicatif::ProgressBar::hidden()
    } else {
        let b = indicatif::ProgressBar::new(opts.max_states as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {pos}/{len} states, {msg}",
            )
            .expect("static template")
            .progress_chars("=> "),
        );
        b
    };
    let mut last = (0u64, 0.0f64);
    let mut on_progress = |p: &flotilla::verify::Progress| {
        let dt = p.elapsed_s - last.1;
        if dt > 0.0 {
            let rate = (p.states - last.0) as f64 / dt;
            bar.set_message(format!("depth {}, {:.2} M states/s", p.depth, rate / 1e6));
            last = (p.states, p.elapsed_s);
        }
        bar.set_position(p.states);
    };
    let report = match flotilla::verify::run_check(opts, &mut on_progress) {
        Ok(r) => r,
        Err(e) => {
            bar.finish_and_clear();
            eprintln!("{:?}", miette::Report::new(e));
            return Ok(ExitCode::from(2));
        }
    };
    bar.finish_and_clear();
    if json {
        emit(&format!(
            "{}\n",
            serde_json::to_string_pretty(&report_json(&report))?
        ));
    } else {
        emit(&format!("{report}"));
    }
    if let Some(f) = html {
        if let Some(d) = f.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(d).map_err(|e| format!("{}: {e}", d.display()))?;
        }
        std::fs::write(f, flotilla::viewer::check_html(&report))?;
        if !json {
            eprintln!("wrote {}", f.display());
        }
    }
    // 0 verified, 1 violated, 3 inconclusive (stopped early, nothing violated); 2 is an
    // error (above, and clap's own usage errors).
    Ok(ExitCode::from(report.outcome.exit_code()))
}

/// `flotilla check --timed`.
fn check_timed(
    opts: &flotilla::verify::CheckOptions,
    t: &flotilla::verify::timed::TimedOptions,
    json: bool,
    html: Option<&Path>,
) -> AnyResult<ExitCode> {
    let report = match flotilla::verify::timed::run_timed_check(opts, t) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("{:?}", miette::Report::new(e));
            return Ok(ExitCode::from(2));
        }
    };
    if json {
        emit(&format!("{}\n", serde_json::to_string_pretty(&report)?));
    } else {
        emit(&format!("{report}"));
    }
    if let Some(f) = html {
        std::fs::write(f, flotilla::viewer::timed_check_html(&report))?;
        if !json {
            eprintln!("wrote {}", f.display());
        }
    }
    Ok(ExitCode::from(report.exit_code()))
}

/// The report as JSON: a property the check did not decide has `"holds": null` (its
/// `verdict` is `inconclusive`), so a script reading `holds` is not told `false` (issue 24).
fn report_json(report: &flotilla::verify::CheckReport) -> serde_json::Value {
    let mut v = serde_json::to_value(report).unwrap_or(serde_json::Value::Null);
    if let Some(props) = v.get_mut("properties").and_then(|p| p.as_array_mut()) {
        for (p, r) in props.iter_mut().zip(&report.properties) {
            if r.verdict == flotilla::verify::Verdict::Inconclusive
                && let Some(h) = p.get_mut("holds")
            {
                *h = serde_json::Value::Null;
            }
        }
    }
    v
}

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

fn run(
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

fn write_outputs(o: &RunOutput, out: &Path, name: &str, force_limit: [f64; 3]) -> AnyResult<()> {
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

/// Print without panicking on a closed pipe (`flotilla run | head`).
fn emit(text: &str) {
    use std::io::Write;
    let _ = std::io::stdout().lock().write_all(text.as_bytes());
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

fn print_summary(o: &RunOutput, out: &Path) {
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
