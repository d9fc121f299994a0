//! `flotilla campaign`: Monte-Carlo runs of one scenario over seeds × a parameter grid
//! (the engine is `flotilla::campaign`; this file parses arguments and writes files).

use clap::{Args, Subcommand};
use flotilla::campaign::{self, Plan, Report, RunRecord, Shard, ShardFile};
use flotilla::sim::LoadedScenario;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Arguments of `flotilla campaign`.
#[derive(Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct CampaignArgs {
    #[command(subcommand)]
    merge: Option<CampaignCommand>,
    /// Scenario RON file.
    #[arg(required = true)]
    scenario: Option<PathBuf>,
    #[command(flatten)]
    plan: PlanArgs,
    /// Parallel runs, 1..=4 × the cores (default: every core; the report is identical for
    /// any count).
    #[arg(long)]
    jobs: Option<usize>,
    /// Run only shard i of n (runs k with k % n == i) and write shard-i-of-n.json.
    #[arg(long)]
    shard: Option<String>,
    /// Output folder (default: out/campaign_<scenario name>).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// What determines the runs (shared by a campaign and its merge).
#[derive(Args, Clone)]
struct PlanArgs {
    /// Seeds per grid point.
    #[arg(long, default_value_t = 100)]
    seeds: u64,
    /// First seed (default: the scenario's).
    #[arg(long)]
    first_seed: Option<u64>,
    /// A grid axis: FIELD=v1,v2,.. (repeatable).
    #[arg(long)]
    vary: Vec<String>,
    /// Peak errors are taken from this time on (s).
    #[arg(long, default_value_t = 0.0)]
    errors_from: f64,
    /// The protocol states that count as success (comma-separated or repeated; e.g. `Coord`
    /// for the docking automata, `Clear,Committed` for automata/spread): a run succeeds when
    /// every protocol module ends in one of them; the report gives the fraction and the time
    /// to success. An unknown state is refused. `--docked-state` is the old name.
    #[arg(
        long,
        alias = "docked-state",
        value_name = "STATE",
        value_delimiter = ','
    )]
    success_state: Vec<String>,
}

#[derive(Subcommand)]
enum CampaignCommand {
    /// Join shard files (shard-*.json) into one report.
    Merge {
        /// Shard files.
        #[arg(required = true)]
        shards: Vec<PathBuf>,
        /// Output folder (default: the first shard's folder).
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

type AnyResult<T> = Result<T, Box<dyn std::error::Error>>;

/// Print a line without panicking on a closed pipe (`flotilla campaign ... | head`).
macro_rules! say {
    ($($a:tt)*) => {{
        use std::io::Write;
        let _ = writeln!(std::io::stdout().lock(), $($a)*);
    }};
}

fn plan_of(scenario: &Path, a: &PlanArgs) -> AnyResult<Plan> {
    let loaded = LoadedScenario::load(scenario)?;
    let vary = a
        .vary
        .iter()
        .map(|v| campaign::parse_vary(v))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Plan::new(
        loaded,
        scenario,
        a.seeds,
        a.first_seed,
        vary,
        a.errors_from,
        &a.success_state,
    )?)
}

/// Run the subcommand.
pub fn campaign(args: CampaignArgs) -> AnyResult<ExitCode> {
    if let Some(CampaignCommand::Merge { shards, out }) = args.merge {
        return merge(&shards, out);
    }
    let scenario = args.scenario.ok_or("give a scenario file")?;
    // every argument is checked before anything is written (issue 24: `--jobs 0` left an
    // empty folder behind)
    let max_jobs = 4 * std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get);
    if let Some(j) = args.jobs
        && !(1..=max_jobs).contains(&j)
    {
        return Err(format!("--jobs {j}: give 1..={max_jobs} (4 × this machine's cores)").into());
    }
    let plan = plan_of(&scenario, &args.plan)?;
    let shard = match &args.shard {
        Some(s) => Shard::parse(s)?,
        None => Shard::ALL,
    };
    let jobs = args.jobs.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
    });
    let out = args.out.unwrap_or_else(|| campaign::default_out(&plan));
    std::fs::create_dir_all(&out).map_err(|e| format!("output folder {}: {e}", out.display()))?;
    let mine = (plan.runs() + shard.count - 1 - shard.index) / shard.count;
    let bar = indicatif::ProgressBar::new(mine);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} runs ({per_sec}, eta {eta})")
            .expect("static template"),
    );
    let start = std::time::Instant::now();
    let cpu0 = process_cpu_s();
    let records = campaign::run_plan(&plan, shard, jobs, &|n| bar.set_position(n))?;
    bar.finish_and_clear();
    let wall = start.elapsed().as_secs_f64();
    let runs = records.len() as f64;
    // the CPU the runs got: on a shared machine runs/s alone does not tell a slow run from a
    // starved one (wall-clock figures stay out of campaign.json)
    let cpu = match (cpu0, process_cpu_s()) {
        (Some(a), Some(b)) if b > a => format!(
            " (CPU {:.1} s: {:.2} cores busy, {:.2} runs per CPU-second)",
            b - a,
            (b - a) / wall,
            runs / (b - a)
        ),
        _ => String::new(),
    };
    say!(
        "{} runs in {wall:.2} s on {jobs} job(s): {:.2} runs/s{cpu}",
        records.len(),
        runs / wall
    );
    if shard != Shard::ALL {
        let f = out.join(format!("shard-{}-of-{}.json", shard.index, shard.count));
        let file = ShardFile {
            plan: plan.spec.clone(),
            runs: plan.runs(),
            shard,
            records,
        };
        flotilla::sim::output::write(
            &out,
            &format!("shard-{}-of-{}.json", shard.index, shard.count),
            serde_json::to_string(&file)?.as_bytes(),
        )
        .map_err(|e| format!("{}: {e}", f.display()))?;
        say!(
            "wrote {} (join the shards with `flotilla campaign merge`)",
            f.display()
        );
        return Ok(ExitCode::SUCCESS);
    }
    write_report(&plan, records, &out)
}

/// User + system CPU time of this process so far (s), from `/proc/self/stat` (Linux; `None`
/// elsewhere). The kernel reports it in USER_HZ ticks, 100 per second on Linux.
fn process_cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // fields after the command name (which may hold spaces): state is field 3, utime 14, stime 15
    let rest = &stat[stat.rfind(')')? + 1..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f.get(i)?.parse::<u64>().ok();
    Some((ticks(11)? + ticks(12)?) as f64 / 100.0)
}

fn merge(shards: &[PathBuf], out: Option<PathBuf>) -> AnyResult<ExitCode> {
    let mut files = Vec::new();
    for p in shards {
        let text = flotilla::sim::output::read_bounded(p, 256 << 20)
            .map_err(|e| format!("{}: {e}", p.display()))?;
        let f: ShardFile =
            serde_json::from_str(&text).map_err(|e| format!("{}: {e}", p.display()))?;
        files.push(f);
    }
    let first = files.first().ok_or("no shard files")?;
    // the plan is rebuilt from the scenario file the shards name, and must match theirs
    let spec = first.plan.clone();
    let args = PlanArgs {
        seeds: spec.seeds,
        first_seed: Some(spec.first_seed),
        vary: spec
            .vary
            .iter()
            .map(|v| {
                format!(
                    "{}={}",
                    v.field,
                    v.values
                        .iter()
                        .map(|x| format!("{x:?}"))
                        .collect::<Vec<_>>()
                        .join(",")
                )
            })
            .collect(),
        errors_from: spec.errors_from_s,
        success_state: spec.success_states.clone(),
    };
    // the scenario the shards name: as given (from here), else relative to the shard file's
    // folder or one above it, and only with the content the shards were run with
    let scenario = find_scenario(&spec, &shards[0])?;
    let mut plan = plan_of(&scenario, &args)?;
    plan.spec.scenario_file = spec.scenario_file.clone();
    let records = campaign::merge_shards(&plan, files)?;
    let out = out.unwrap_or_else(|| {
        shards[0]
            .parent()
            .map_or_else(|| PathBuf::from("."), Path::to_path_buf)
    });
    std::fs::create_dir_all(&out).map_err(|e| format!("output folder {}: {e}", out.display()))?;
    write_report(&plan, records, &out)
}

/// The scenario file a shard's plan names, checked against its fingerprint.
fn find_scenario(spec: &campaign::PlanSpec, shard: &Path) -> AnyResult<PathBuf> {
    let named = Path::new(&spec.scenario_file);
    let mut candidates = vec![named.to_path_buf()];
    if named.is_relative() {
        let mut dir = shard.parent();
        while let Some(d) = dir {
            candidates.push(d.join(named));
            dir = d.parent();
        }
    }
    let mut changed = None;
    for c in candidates {
        let Ok(bytes) = flotilla::sim::output::read_bounded(&c, 16 << 20) else {
            continue;
        };
        if spec.scenario_fingerprint.is_empty()
            || campaign::fingerprint(bytes.as_bytes()) == spec.scenario_fingerprint
        {
            return Ok(c);
        }
        changed.get_or_insert(c);
    }
    Err(match changed {
        Some(c) => format!(
            "{}: the scenario has changed since the shards were run (fingerprint {} expected)",
            c.display(),
            spec.scenario_fingerprint
        ),
        None => format!(
            "the shards' scenario {} is found neither from here nor beside the shard files",
            spec.scenario_file
        ),
    }
    .into())
}

/// The campaign's outputs in `out` (runs.csv, the plots, campaign.json) and its report said;
/// failure if a run failed.
fn write_report(plan: &Plan, records: Vec<RunRecord>, out: &Path) -> AnyResult<ExitCode> {
    write_text(out, "runs.csv", campaign::runs_csv(plan, &records))?;
    write_plots(plan, &records, out)?;
    // docking figures only mean something when the scenario runs a protocol
    let protocol = records.iter().any(|r| !r.protocol_states.is_empty());
    let report = Report::from_records(plan, records)?;
    write_text(
        out,
        "campaign.json",
        serde_json::to_string_pretty(&report)? + "\n",
    )?;
    say_report(plan, &report, protocol, out);
    Ok(if report.failure_count == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// `text` written to `out/name` (the error names the file).
fn write_text(out: &Path, name: &str, text: String) -> AnyResult<()> {
    let f = out.join(name);
    flotilla::sim::output::write(out, name, text.as_bytes())
        .map_err(|e| format!("{}: {e}", f.display()).into())
}

/// The campaign's plots: time to success, peak position and yaw errors per grid point.
fn write_plots(plan: &Plan, records: &[RunRecord], out: &Path) -> AnyResult<()> {
    let svg = |name: &str, draw: &dyn Fn(&Path) -> AnyResult<()>| -> AnyResult<()> {
        flotilla::sim::output::write_with(out, name, |p| draw(p))
    };
    let times: Vec<f64> = records.iter().filter_map(|r| r.time_to_success_s).collect();
    let states = plan.spec.success_states.join(", ");
    svg("time_to_success.svg", &|p| {
        campaign::plot::histogram(
            &times,
            30,
            p,
            &format!(
                "{}: time to success ({} runs ending in {states})",
                plan.spec.scenario,
                times.len()
            ),
            "time to success (s)",
        )?;
        Ok(())
    })?;
    svg("peak_pos_error.svg", &|p| {
        campaign::plot::boxes(
            plan,
            records,
            |r| r.peak_pos_error_m,
            p,
            &format!("{}: peak position error", plan.spec.scenario),
            "peak position error (m)",
        )?;
        Ok(())
    })?;
    svg("peak_yaw_error.svg", &|p| {
        campaign::plot::boxes(
            plan,
            records,
            |r| r.peak_yaw_error_deg,
            p,
            &format!("{}: peak yaw error", plan.spec.scenario),
            "peak yaw error (deg)",
        )?;
        Ok(())
    })?;
    Ok(())
}

/// The report said: the aggregates, each contract, the first failures, what was written.
fn say_report(plan: &Plan, report: &Report, protocol: bool, out: &Path) {
    let states = plan.spec.success_states.join(", ");
    let a = &report.all;
    let f = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.4}"));
    let docking_line = if protocol && !plan.spec.success_states.is_empty() {
        format!(
            "ended in {states} {:.1} %, time to success p50 {} p95 {} max {} s",
            100.0 * a.success_state_fraction,
            f(a.time_to_success_s.p50),
            f(a.time_to_success_s.p95),
            f(a.time_to_success_s.max),
        )
    } else if protocol {
        "no --success-state given".to_string()
    } else {
        "no protocol".to_string()
    };
    say!(
        "{} runs: success {:.1} %, {} collision(s), {} error(s); {docking_line}; peak error max {} m / {} deg",
        a.runs,
        100.0 * a.success_rate,
        a.collisions,
        a.errors,
        f(a.peak_pos_error_m.max),
        f(a.peak_yaw_error_deg.max),
    );
    for c in &report.contracts {
        let d = &c.completed;
        say!(
            "contract {} [{}, {}] s: {} completed, min {} p50 {} p95 {} p99.9 {} max {} s; {} left the contract, {} ended early; margins {} s below, {} s above: {}",
            c.manoeuvre,
            c.min_s,
            c.max_s,
            d.n,
            f(d.min),
            f(d.p50),
            f(d.p95),
            f(d.p999),
            f(d.max),
            c.left_contract,
            c.ended_early,
            f(c.margin_below_s),
            f(c.margin_above_s),
            if c.supported {
                "supported"
            } else {
                "NOT supported"
            }
        );
    }
    for fl in report.failures.iter().take(5) {
        say!(
            "failed run {} (seed {}): {}\n  {}",
            fl.id.run,
            fl.id.seed,
            fl.why,
            fl.reproduce
        );
    }
    say!(
        "wrote {}/{{campaign.json, runs.csv, time_to_success.svg, peak_pos_error.svg, peak_yaw_error.svg}}",
        out.display()
    );
}
