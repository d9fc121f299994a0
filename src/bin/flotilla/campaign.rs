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
    /// Parallel runs (default: every core; the report is identical for any count).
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
    /// The protocol state that counts as docked.
    #[arg(long, default_value = "Coord")]
    docked_state: String,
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
        &a.docked_state,
    )?)
}

/// Run the subcommand.
pub fn campaign(args: CampaignArgs) -> AnyResult<ExitCode> {
    if let Some(CampaignCommand::Merge { shards, out }) = args.merge {
        return merge(&shards, out);
    }
    let scenario = args.scenario.ok_or("give a scenario file")?;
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
        std::fs::write(&f, serde_json::to_string(&file)?)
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
        let text = std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display()))?;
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
        docked_state: spec.docked_state.clone(),
    };
    let plan = plan_of(Path::new(&spec.scenario_file), &args)?;
    let records = campaign::merge_shards(&plan, files)?;
    let out = out.unwrap_or_else(|| {
        shards[0]
            .parent()
            .map_or_else(|| PathBuf::from("."), Path::to_path_buf)
    });
    write_report(&plan, records, &out)
}

fn write_report(plan: &Plan, records: Vec<RunRecord>, out: &Path) -> AnyResult<ExitCode> {
    let w = |name: &str, text: String| -> AnyResult<()> {
        let f = out.join(name);
        std::fs::write(&f, text).map_err(|e| format!("{}: {e}", f.display()).into())
    };
    w("runs.csv", campaign::runs_csv(plan, &records))?;
    let docking: Vec<f64> = records.iter().filter_map(|r| r.docking_time_s).collect();
    campaign::plot::histogram(
        &docking,
        30,
        &out.join("docking_time.svg"),
        &format!(
            "{}: docking time ({} docked runs)",
            plan.spec.scenario,
            docking.len()
        ),
        "docking time (s)",
    )?;
    campaign::plot::boxes(
        plan,
        &records,
        |r| r.peak_pos_error_m,
        &out.join("peak_pos_error.svg"),
        &format!("{}: peak position error", plan.spec.scenario),
        "peak position error (m)",
    )?;
    campaign::plot::boxes(
        plan,
        &records,
        |r| r.peak_yaw_error_deg,
        &out.join("peak_yaw_error.svg"),
        &format!("{}: peak yaw error", plan.spec.scenario),
        "peak yaw error (deg)",
    )?;
    // docking figures only mean something when the scenario runs a protocol
    let protocol = records.iter().any(|r| !r.protocol_states.is_empty());
    let report = Report::from_records(plan, records)?;
    w(
        "campaign.json",
        serde_json::to_string_pretty(&report)? + "\n",
    )?;
    let a = &report.all;
    let f = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.4}"));
    let docking_line = if protocol {
        format!(
            "docked {:.1} %, docking time p50 {} p95 {} max {} s",
            100.0 * a.docked_fraction,
            f(a.docking_time_s.p50),
            f(a.docking_time_s.p95),
            f(a.docking_time_s.max),
        )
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
        "wrote {}/{{campaign.json, runs.csv, docking_time.svg, peak_pos_error.svg, peak_yaw_error.svg}}",
        out.display()
    );
    Ok(if report.failure_count == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}
