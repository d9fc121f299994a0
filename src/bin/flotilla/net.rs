//! Options shared by the distributed subcommands: fleet name and zenoh endpoints.

use flotilla::distributed::Connect;
use std::path::PathBuf;

/// How to reach the other processes of a fleet.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct NetArgs {
    /// Fleet name, the second segment of every key (default: the scenario's name).
    #[arg(long)]
    pub fleet: Option<String>,
    /// zenoh endpoint to listen on (repeatable), e.g. tcp/127.0.0.1:7447.
    #[arg(long)]
    pub listen: Vec<String>,
    /// zenoh endpoint to connect to (repeatable), e.g. tcp/10.0.0.2:7447.
    #[arg(long)]
    pub connect: Vec<String>,
    /// A zenoh configuration file (JSON5); --listen/--connect apply on top.
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
    /// Keep zenoh's multicast scouting on (off by default: explicit endpoints only).
    #[arg(long)]
    pub multicast: bool,
}

impl NetArgs {
    /// The connection settings.
    pub fn connect(&self) -> Connect {
        Connect {
            listen: self.listen.clone(),
            connect: self.connect.clone(),
            config_file: self.zenoh_config.clone(),
            multicast: self.multicast,
        }
    }

    /// The fleet name, defaulting to the scenario's.
    pub fn fleet(&self, scenario_name: &str) -> String {
        self.fleet
            .clone()
            .unwrap_or_else(|| scenario_name.to_string())
    }
}

/// Install a Ctrl-C / SIGTERM handler that sets the returned flag.
pub fn stop_on_signal() -> flotilla::distributed::StopFlag {
    let stop = flotilla::distributed::StopFlag::new();
    let s = stop.clone();
    // a second handler cannot be installed in one process; ignore that case
    let _ = ctrlc::set_handler(move || s.set());
    stop
}
