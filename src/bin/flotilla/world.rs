//! `flotilla world SCENARIO`: the plant, environment and sensors of every module, over zenoh.

use super::AnyResult;
use super::net::{NetArgs, stop_on_signal};
use super::run::{print_summary, write_outputs};
use flotilla::distributed::world::{Checkpoint, WorldOptions, WorldReport, run_with_checkpoints};
use flotilla::sim::LoadedScenario;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

/// Arguments of `flotilla world`.
#[derive(clap::Args, Debug)]
pub struct WorldArgs {
    /// Scenario RON file.
    pub scenario: PathBuf,
    /// Output folder (default: out/<scenario name>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Wall-clock pacing at the scenario's dt; late commands are counted.
    #[arg(long, conflicts_with = "lockstep")]
    pub realtime: bool,
    /// Integrate tick k once every node's command for k is in (the default).
    #[arg(long)]
    pub lockstep: bool,
    /// Stop after this many simulated seconds.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Seconds to wait for every node at start-up.
    #[arg(long, default_value_t = 60.0)]
    pub startup_timeout: f64,
    /// Seconds a node may take to answer a measurement before it is declared dead.
    #[arg(long, default_value_t = 10.0)]
    pub node_timeout: f64,
    /// Print the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Connection.
    #[command(flatten)]
    pub net: NetArgs,
}

/// Run the world.
pub fn world(a: WorldArgs) -> AnyResult<ExitCode> {
    let loaded = LoadedScenario::load(&a.scenario)?;
    let name = loaded.scenario.name.clone();
    let loaded_force_limit = loaded.scenario.controller.force_limit;
    // the viewer's extras (hull size, berths), as `flotilla run` writes them
    let extras = flotilla::viewer::RunExtras::of_scenario(&loaded);
    let out = a.out.unwrap_or_else(|| PathBuf::from("out").join(&name));
    std::fs::create_dir_all(&out)?;
    let mut opts = WorldOptions::new(&a.net.fleet(&name), a.net.connect()?);
    opts.realtime = a.realtime;
    opts.duration_s = a.duration;
    opts.startup_timeout = Duration::from_secs_f64(a.startup_timeout);
    opts.node_timeout = Duration::from_secs_f64(a.node_timeout);
    let stop = stop_on_signal();
    // a world that dies leaves what it had: log.csv and a summary marked interrupted
    let mut on_checkpoint = |c: &Checkpoint<'_>| {
        if let Err(e) = write_checkpoint(c, &out, &name) {
            eprintln!("world: checkpoint in {}: {e}", out.display());
        }
    };
    let report = run_with_checkpoints(loaded, &opts, &stop, &mut on_checkpoint)?;
    let force_limit = loaded_force_limit;
    write_all(&report, &out, &name, force_limit)?;
    super::view::write_replay_json(&report.output, &extras, &out)?;
    if a.json {
        println!("{}", summary_json(&report)?);
    } else {
        print_summary(&report.output, &out);
        let d = &report.stats;
        println!(
            "distributed ({}{}): {} ticks in {:.2} s wall ({:.1} sim-s per wall-s), {} missed deadline(s), {} refused payload(s), {} dead node(s)",
            d.mode,
            if d.interrupted { ", interrupted" } else { "" },
            d.ticks,
            d.wall_s,
            d.sim_s_per_wall_s,
            d.missed_deadlines,
            d.wire_errors_total,
            d.dead_nodes.len()
        );
        for x in &d.dead_nodes {
            println!("  dead: {} at t = {:.2} s ({})", x.module, x.t_s, x.reason);
        }
        if !d.refused_total.is_empty() {
            let per: Vec<String> = d
                .refused_total
                .iter()
                .map(|(r, c)| {
                    format!(
                        "{} {c}",
                        serde_json::to_string(r)
                            .unwrap_or_default()
                            .trim_matches('"')
                    )
                })
                .collect();
            println!("  refused: {}", per.join(", "));
        }
        println!(
            "  command latency p50 {:.0} µs p99 {:.0} µs; measurement→command p50 {:.0} µs p99 {:.0} µs",
            d.cmd_latency.p50_us, d.cmd_latency.p99_us, d.round_trip.p50_us, d.round_trip.p99_us
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// The simulator's summary with the distributed figures under `distributed`.
fn summary_json(r: &WorldReport) -> AnyResult<String> {
    let mut v = serde_json::to_value(&r.output.summary)?;
    if let serde_json::Value::Object(m) = &mut v {
        m.insert("distributed".into(), serde_json::to_value(&r.stats)?);
    }
    Ok(serde_json::to_string_pretty(&v)?)
}

fn write_all(r: &WorldReport, out: &Path, name: &str, force_limit: [f64; 3]) -> AnyResult<()> {
    write_outputs(&r.output, out, name, force_limit)?;
    std::fs::write(out.join("summary.json"), summary_json(r)?)?;
    Ok(())
}

/// log.csv so far and a summary.json marked interrupted (replaced by the real ones at the end).
fn write_checkpoint(c: &Checkpoint<'_>, out: &Path, name: &str) -> AnyResult<()> {
    let tmp = out.join("log.csv.partial");
    let f = std::fs::File::create(&tmp)?;
    c.log.write_csv(std::io::BufWriter::new(f))?;
    std::fs::rename(&tmp, out.join("log.csv"))?;
    let v = serde_json::json!({
        "scenario": name,
        "interrupted": true,
        "partial": "checkpoint of a run that did not finish: log.csv up to t_s, no trace",
        "duration_s": c.t_s,
        "steps": c.ticks,
        "distributed": {
            "mode": c.mode,
            "ticks": c.ticks,
            "interrupted": true,
            "dead_nodes": c.dead_nodes,
        },
    });
    let tmp = out.join("summary.json.partial");
    std::fs::write(&tmp, serde_json::to_string_pretty(&v)?)?;
    std::fs::rename(&tmp, out.join("summary.json"))?;
    Ok(())
}
