//! `flotilla keys init DIR SCENARIO`: a fleet CA and one certificate per module, for the world
//! and for the operator console (mTLS and access control, docs/distributed.md "Security").

use super::AnyResult;
use flotilla::sim::LoadedScenario;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `flotilla keys`.
#[derive(clap::Args, Debug)]
pub struct KeysArgs {
    /// What to do.
    #[command(subcommand)]
    pub action: KeysAction,
}

/// `flotilla keys` actions.
#[derive(clap::Subcommand, Debug)]
pub enum KeysAction {
    /// Make a new key folder (it must not exist or be empty; keys are never overwritten).
    Init {
        /// The key folder to make (owner-only).
        dir: PathBuf,
        /// The scenario whose modules get a certificate each.
        scenario: PathBuf,
        /// Fleet name (default: the scenario's name), in the CA's name.
        #[arg(long)]
        fleet: Option<String>,
    },
}

/// Run `flotilla keys`.
pub fn keys(a: KeysArgs) -> AnyResult<ExitCode> {
    match a.action {
        KeysAction::Init {
            dir,
            scenario,
            fleet,
        } => {
            let loaded = LoadedScenario::load(&scenario)?;
            let modules = flotilla::formation::Formation::build(&loaded.scenario.fleet)?.names;
            let fleet = fleet.unwrap_or_else(|| loaded.scenario.name.clone());
            let ids = flotilla::distributed::keys::init(&dir, &fleet, &modules)?;
            println!(
                "wrote {}/{{ca.pem, ca.key}} and a certificate and key for each of: {}",
                dir.display(),
                ids.join(", ")
            );
            println!(
                "copy ca.pem and <identity>.{{pem,key}} to each host; keep ca.key off the vessels"
            );
            Ok(ExitCode::SUCCESS)
        }
    }
}
