//! `flotilla check`: model-check protocol automata (untimed, or `--timed` with zones). The
//! arguments are bounded before anything is built; the report goes to stdout (text or JSON),
//! the counterexamples optionally to a page.

use super::{AnyResult, emit};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct CheckArgs {
    /// Folder or files (automata and property files).
    #[arg(required = true)]
    pub paths: Vec<PathBuf>,
    /// Instances of ROLE (repeatable: `--replicate moving=3 --replicate stationary=1`).
    /// Roles not named run `--movers` times if their automaton declares peer slots, once
    /// otherwise.
    #[arg(long, value_name = "ROLE=K", value_parser = parse_replicate)]
    pub replicate: Vec<(String, usize)>,
    /// Shorthand: instances of every role whose automaton declares peer slots (for the
    /// docking automata, the `moving` role).
    #[arg(long, default_value_t = 2)]
    pub movers: usize,
    /// Capacity of every channel (1..=4).
    #[arg(long, default_value_t = 1)]
    pub capacity: usize,
    /// A send may be lost.
    #[arg(long)]
    pub lossy: bool,
    /// A send may be duplicated.
    #[arg(long)]
    pub duplicating: bool,
    /// The receiving stack's duplicate filter (with --duplicating): the second copy of a
    /// duplicated message is discarded by its receiver, as the onboard stack's per-sender
    /// sequence numbers do on FIFO links; the automata never see it. The verdicts are
    /// then those of the automata with that filter.
    #[arg(long, requires = "duplicating")]
    pub duplicate_filter: bool,
    /// Symmetry reduction over identical instances.
    #[arg(long)]
    pub symmetry: bool,
    /// Stop after this many states (violations found so far are still reported; what is
    /// not decided is "inconclusive", exit status 3).
    #[arg(long, default_value_t = 20_000_000)]
    pub max_states: usize,
    /// Stop after this many seconds of search (as --max-states).
    #[arg(long)]
    pub max_seconds: Option<f64>,
    /// Search threads (default: the machine's cores); any number gives the same counts
    /// and counterexamples.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Skip the recoverability check (no edge graph: faster, less memory).
    #[arg(long)]
    pub no_recoverability: bool,
    /// Bitstate (supertrace) search with a bit array of 2^BITS bits instead of the
    /// visited states (BITS in 16..=40; 33 = 1 GiB): approximate, never proves a
    /// property (exit status 3 unless a violation is found); needs --no-recoverability.
    #[arg(long, value_name = "BITS")]
    pub bitstate: Option<u32>,
    /// Partial-order reduction: expand only one module's invisible steps where that is
    /// sound (ample sets, cycle proviso): fewer states, the same verdicts for invariants,
    /// reachability and deadlocks; counterexamples not necessarily shortest. Needs
    /// --lossy and --no-recoverability.
    #[arg(long)]
    pub por: bool,
    /// Value symmetry (with --symmetry): each mover's values of its one Range domain
    /// (the docking session numbers) are rotated to a canonical form, its messages' and
    /// the platform's copies with them; every step is checked to commute with the
    /// rotations (refused otherwise). The same verdicts; no unreduced count.
    #[arg(long, requires = "symmetry")]
    pub value_symmetry: bool,
    /// An explicit instance mix (RON `(instances: [(module, automaton, peers), ..])`)
    /// instead of one instance per role and `--movers` movers.
    #[arg(long, conflicts_with = "movers")]
    pub instances: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Also write the counterexamples as a message sequence chart (HTML) to this file.
    #[arg(long, value_name = "FILE")]
    pub html: Option<PathBuf>,
    /// A folder of manoeuvre specs the automata may command, besides the default spec of
    /// each kind (a scenario's `manoeuvres: Dir(..)`).
    #[arg(long, value_name = "DIR")]
    pub manoeuvre_dir: Option<PathBuf>,
    /// Dense-time check (zones): clocks for the timers, the messages in flight (delivered
    /// within [--latency, --latency + --jitter]) and the running manoeuvres (their
    /// duration contracts, from --manoeuvre-dir or `manoeuvres/` beside the automata);
    /// adds Within and NoSpuriousTimeout properties and timed counterexamples.
    #[arg(long)]
    pub timed: bool,
    /// With --timed: earliest delivery of a message (s).
    #[arg(long, default_value_t = 0.1, requires = "timed")]
    pub latency: f64,
    /// With --timed: a message not lost is delivered by latency + jitter (s).
    #[arg(long, default_value_t = 0.02, requires = "timed")]
    pub jitter: f64,
    /// With --timed: the time unit of the zones (s); every duration must be a multiple.
    #[arg(long, default_value_t = 0.01, requires = "timed")]
    pub resolution: f64,
    /// With --timed: explore only nominal runs (no message lost, duplicated or dropped,
    /// no manoeuvre ending early): the same Within and NoSpuriousTimeout verdicts, far
    /// fewer states; invariants and deadlocks then cover the nominal runs only.
    #[arg(long, requires = "timed")]
    pub nominal_only: bool,
    /// The manoeuvre every module's supervisor runs at the start, for the
    /// transition-table check `commands_accepted` (default `dp`, as `startup: DpAtStart`).
    #[arg(long, value_name = "NAME")]
    pub initial_manoeuvre: Option<String>,
}

/// `flotilla check`: the arguments bounded, then the untimed or the timed check.
pub fn check_command(a: CheckArgs) -> AnyResult<ExitCode> {
    if let Some(code) = refuse_out_of_bounds(&a) {
        return Ok(code);
    }
    let (json, html, timed) = (a.json, a.html.clone(), a.timed);
    let t = flotilla::verify::timed::TimedOptions {
        latency_s: a.latency,
        jitter_s: a.jitter,
        resolution_s: a.resolution,
        manoeuvre_dir: None,
        nominal_only: a.nominal_only,
    };
    let opts = check_options(a);
    if timed {
        return match check_timed(&opts, &t, json, html.as_deref()) {
            Ok(c) => Ok(c),
            Err(e) => {
                eprintln!("error: {e}");
                Ok(ExitCode::FAILURE)
            }
        };
    }
    check(&opts, json, html.as_deref())
}

/// Bounded before anything is built: the model holds at most MAX_INST instances (issue 12:
/// `--movers 2^64-1` used to allocate first). `Some(2)`: refused (said on stderr).
fn refuse_out_of_bounds(a: &CheckArgs) -> Option<ExitCode> {
    let (movers, threads, replicate) = (a.movers, a.threads, &a.replicate);
    if movers > flotilla::verify::model::MAX_INST {
        eprintln!(
            "error: --movers {movers}: at most {} instances in a checked system",
            flotilla::verify::model::MAX_INST
        );
        return Some(ExitCode::from(2));
    }
    if let Some(t) = threads
        && (t == 0 || t > flotilla::verify::max_threads())
    {
        eprintln!(
            "error: --threads {t}: give 1..={} (4 × this machine's cores)",
            flotilla::verify::max_threads()
        );
        return Some(ExitCode::from(2));
    }
    if let Some((r, k)) = replicate
        .iter()
        .find(|(_, k)| *k > flotilla::verify::model::MAX_INST)
    {
        eprintln!(
            "error: --replicate {r}={k}: at most {} instances in a checked system",
            flotilla::verify::model::MAX_INST
        );
        return Some(ExitCode::from(2));
    }
    if let Some((_, (r, _))) = replicate
        .iter()
        .enumerate()
        .find(|(n, (r, _))| replicate[..*n].iter().any(|(q, _)| q == r))
    {
        eprintln!("error: --replicate names role `{r}` twice: give one count per role");
        return Some(ExitCode::from(2));
    }
    if a.duplicating && a.capacity < 2 && !a.json {
        eprintln!(
            "warning: --duplicating at --capacity 1 changes nothing: a duplicated \
             message's second copy never fits a channel of one message (use --capacity 2)"
        );
    }
    None
}

/// The checker's options from the arguments.
fn check_options(a: CheckArgs) -> flotilla::verify::CheckOptions {
    flotilla::verify::CheckOptions {
        paths: a.paths,
        movers: a.movers,
        capacity: a.capacity,
        lossy: a.lossy,
        duplicating: a.duplicating,
        duplicate_filter: a.duplicate_filter,
        symmetry: a.symmetry,
        max_states: a.max_states,
        max_seconds: a.max_seconds,
        threads: a
            .threads
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
        recoverability: !a.no_recoverability,
        instances: a.instances,
        bitstate: a.bitstate,
        por: a.por,
        value_symmetry: a.value_symmetry,
        replicate: a.replicate,
        manoeuvre_dir: a.manoeuvre_dir,
        initial_manoeuvre: a.initial_manoeuvre,
    }
}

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
