//! Options shared by the distributed subcommands: fleet name, zenoh endpoints, security.

use flotilla::distributed::{Connect, Security};
use std::path::PathBuf;

/// How to reach the other processes of a fleet.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct NetArgs {
    /// Fleet name, the second segment of every key (default: the scenario's name).
    #[arg(long)]
    pub fleet: Option<String>,
    /// zenoh endpoint to listen on (repeatable), e.g. quic/0.0.0.0:7447 (tcp/... with --insecure).
    #[arg(long)]
    pub listen: Vec<String>,
    /// zenoh endpoint to connect to (repeatable), e.g. quic/10.0.0.2:7447.
    #[arg(long)]
    pub connect: Vec<String>,
    /// A zenoh configuration file (JSON5); --listen/--connect and the security apply on top.
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
    /// Keep zenoh's multicast scouting on (off by default: explicit endpoints only).
    #[arg(long)]
    pub multicast: bool,
    /// The fleet's key folder (`flotilla keys init`): mTLS on every link and access control
    /// by certificate common name.
    #[arg(long, value_name = "DIR", conflicts_with = "insecure")]
    pub keys: Option<PathBuf>,
    /// Plain TCP, no authentication: anyone who reaches an endpoint can publish.
    #[arg(long)]
    pub insecure: bool,
}

/// Set by `flotilla fleet` for its children: it printed the `--insecure` warning once.
pub const WARNED_ENV: &str = "FLOTILLA_INSECURE_WARNED";

/// The warning `--insecure` prints.
pub const INSECURE_WARNING: &str = "warning: --insecure: plain TCP without authentication; anyone who reaches these endpoints can publish commands and protocol messages (only the plausibility checks stand)";

impl NetArgs {
    /// The security asked for: `--keys DIR` or `--insecure` (with its warning); neither is an
    /// error.
    pub fn security(&self) -> Result<Security, String> {
        match (&self.keys, self.insecure) {
            (Some(k), false) => Ok(Security::Mtls { keys: k.clone() }),
            (None, true) => {
                if std::env::var_os(WARNED_ENV).is_none() {
                    eprintln!("{INSECURE_WARNING}");
                }
                Ok(Security::Insecure)
            }
            _ => Err("no keys: pass --keys DIR (made by `flotilla keys init DIR SCENARIO`), or --insecure for plain TCP without authentication".into()),
        }
    }

    /// The connection settings.
    pub fn connect(&self) -> Result<Connect, String> {
        Ok(Connect {
            listen: self.listen.clone(),
            connect: self.connect.clone(),
            config_file: self.zenoh_config.clone(),
            multicast: self.multicast,
            security: self.security()?,
        })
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
