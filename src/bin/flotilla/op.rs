//! `flotilla op SCENARIO MODULE COMMAND`: an operator command to a live node's protocol
//! automaton (e.g. `dock`).

use super::AnyResult;
use super::net::NetArgs;
use flotilla::distributed::wire::{self, Body, Channel, Sender};
use flotilla::sim::LoadedScenario;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};
use zenoh::Wait;

/// Arguments of `flotilla op`.
#[derive(clap::Args, Debug)]
pub struct OpArgs {
    /// Scenario RON file (for the fleet name and the module names).
    pub scenario: PathBuf,
    /// Module to command.
    pub module: String,
    /// The operator command (`dock`, `make_available`, ...).
    pub command: String,
    /// Connection.
    #[command(flatten)]
    pub net: NetArgs,
}

/// Send the command.
pub fn op(a: OpArgs) -> AnyResult<ExitCode> {
    let loaded = LoadedScenario::load(&a.scenario)?;
    let fleet = a.net.fleet(&loaded.scenario.name);
    let session = a.net.connect().open()?;
    let p = session
        .declare_publisher(wire::key(&fleet, &a.module, Channel::Op))
        .wait()?;
    let start = Instant::now();
    while !p.matching_status().wait()?.matching() {
        if start.elapsed() > Duration::from_secs(10) {
            return Err(format!("no node '{}' of fleet '{fleet}' listening", a.module).into());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    p.put(wire::seal(&fleet, Sender::Operator, Body::Op(a.command.clone()))?)
        .wait()?;
    std::thread::sleep(Duration::from_millis(100));
    let _ = session.close().wait();
    println!("sent '{}' to {} of fleet {fleet}", a.command, a.module);
    Ok(ExitCode::SUCCESS)
}
