//! `flotilla op SCENARIO MODULE COMMAND`: an operator command to a live node's protocol
//! automaton (e.g. `dock`).

use super::AnyResult;
use super::net::NetArgs;
use flotilla::sim::LoadedScenario;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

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
    let modules = flotilla::formation::Formation::build(&loaded.scenario.fleet)?.names;
    flotilla::distributed::send_operator(
        &a.net.connect()?,
        &fleet,
        &modules,
        &a.module,
        &a.command,
        Duration::from_secs(10),
    )?;
    println!("sent '{}' to {} of fleet {fleet}", a.command, a.module);
    Ok(ExitCode::SUCCESS)
}
