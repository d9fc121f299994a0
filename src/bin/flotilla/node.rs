//! `flotilla node SCENARIO --module NAME`: one module's onboard stack, over zenoh.

use super::AnyResult;
use super::net::{NetArgs, stop_on_signal};
use flotilla::distributed::node::{NodeOptions, run};
use flotilla::sim::LoadedScenario;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// Arguments of `flotilla node`.
#[derive(clap::Args, Debug)]
pub struct NodeArgs {
    /// Scenario RON file (the same file as the world's).
    pub scenario: PathBuf,
    /// The module this node runs.
    #[arg(long)]
    pub module: String,
    /// Step on whatever has arrived (use with `flotilla world --realtime`).
    #[arg(long)]
    pub realtime: bool,
    /// Seconds to wait for the world and the peers at start-up.
    #[arg(long, default_value_t = 60.0)]
    pub startup_timeout: f64,
    /// Stop (exit 0) after this many seconds without a measurement once running.
    #[arg(long, default_value_t = 15.0)]
    pub world_timeout: f64,
    /// Connection.
    #[command(flatten)]
    pub net: NetArgs,
}

/// Run the node.
pub fn node(a: NodeArgs) -> AnyResult<ExitCode> {
    let loaded = LoadedScenario::load(&a.scenario)?;
    let fleet = a.net.fleet(&loaded.scenario.name);
    let mut opts = NodeOptions::new(&fleet, &a.module, a.net.connect()?);
    opts.realtime = a.realtime;
    opts.startup_timeout = Duration::from_secs_f64(a.startup_timeout);
    opts.world_timeout = Duration::from_secs_f64(a.world_timeout);
    let stop = stop_on_signal();
    match run(loaded, &opts, &stop) {
        Ok(r) => {
            eprintln!(
                "node {}: {} ticks, {} refused payload(s), final {} / {}",
                a.module,
                r.ticks,
                r.report.wire_errors,
                r.report.final_manoeuvre,
                r.report.protocol_state.as_deref().unwrap_or("-")
            );
            Ok(ExitCode::SUCCESS)
        }
        Err(flotilla::distributed::DistError::Interrupted) => {
            eprintln!("node {}: interrupted", a.module);
            Ok(ExitCode::from(130))
        }
        Err(e @ flotilla::distributed::DistError::WorldLost { .. }) => {
            // nothing applies commands any more: the last one stands, publish nothing, end
            eprintln!("node {}: {e}: holding the last command, stopping", a.module);
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => Err(e.into()),
    }
}
