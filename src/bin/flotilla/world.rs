//! `flotilla world SCENARIO`: the plant, environment and sensors of every module, over zenoh.

use super::net::{NetArgs, stop_on_signal};
use super::{AnyResult, print_summary, write_outputs};
use flotilla::distributed::world::{WorldOptions, WorldReport, run};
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
    /// Seconds of silence after which a node is declared dead.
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
    let out = a.out.unwrap_or_else(|| PathBuf::from("out").join(&name));
    std::fs::create_dir_all(&out)?;
    let mut opts = WorldOptions::new(&a.net.fleet(&name), a.net.connect());
    opts.realtime = a.realtime;
    opts.duration_s = a.duration;
    opts.startup_timeout = Duration::from_secs_f64(a.startup_timeout);
    opts.node_timeout = Duration::from_secs_f64(a.node_timeout);
    let stop = stop_on_signal();
    let report = run(loaded, &opts, &stop)?;
    let force_limit = loaded_force_limit;
    write_all(&report, &out, &name, force_limit)?;
    if a.json {
        println!("{}", summary_json(&report)?);
    } else {
        print_summary(&report.output, &out);
        let d = &report.stats;
        println!(
            "distributed ({}): {} ticks in {:.2} s wall ({:.1} sim-s per wall-s), {} missed deadline(s), {} refused payload(s), {} dead node(s)",
            d.mode,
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
