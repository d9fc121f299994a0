//! `flotilla fleet SCENARIO`: the world and one node process per module on this machine, over
//! zenoh on loopback (mTLS with the fleet's keys, or an ephemeral set made for this run, unless
//! `--insecure`); waits for them, stops them on Ctrl-C, reports a child that dies; when the
//! world dies, leaves what it wrote (its last checkpoint) marked interrupted.

use super::AnyResult;
use super::net::stop_on_signal;
use flotilla::distributed::StopFlag;
use flotilla::sim::LoadedScenario;
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, ExitStatus};
use std::time::{Duration, Instant};

/// Arguments of `flotilla fleet`.
#[derive(clap::Args, Debug)]
pub struct FleetArgs {
    /// Scenario RON file.
    pub scenario: PathBuf,
    /// Output folder (default: out/<scenario name>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Wall-clock pacing (world and nodes).
    #[arg(long)]
    pub realtime: bool,
    /// Stop after this many simulated seconds.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Fleet name (default: the scenario's name).
    #[arg(long)]
    pub fleet: Option<String>,
    /// The world's port on 127.0.0.1 (the nodes connect to it); default: a free port.
    #[arg(long)]
    pub base_port: Option<u16>,
    /// Print the world's summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// The fleet's key folder (`flotilla keys init`); default: an ephemeral set made for this
    /// run (owner-only, removed at the end).
    #[arg(long, value_name = "DIR", conflicts_with = "insecure")]
    pub keys: Option<PathBuf>,
    /// Plain TCP without authentication (prints a warning).
    #[arg(long)]
    pub insecure: bool,
    /// A zenoh configuration file (JSON5) passed to every child.
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
}

/// An ephemeral key folder, removed when dropped.
struct TempKeys(PathBuf);

impl Drop for TempKeys {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn free_ports(n: usize) -> std::io::Result<Vec<u16>> {
    // bind them all at once so that they are distinct, then release them
    let ls: Vec<std::net::TcpListener> = (0..n)
        .map(|_| std::net::TcpListener::bind("127.0.0.1:0"))
        .collect::<Result<_, _>>()?;
    ls.iter().map(|l| Ok(l.local_addr()?.port())).collect()
}

fn describe(st: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (st.code(), st.signal()) {
        (Some(c), _) => format!("exit status {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => "unknown status".into(),
    }
}

fn signal(c: &Child, sig: i32) {
    if let Ok(pid) = i32::try_from(c.id()) {
        // SAFETY: kill(2) on our own child's pid with a valid signal number; no memory involved.
        unsafe {
            libc::kill(pid, sig);
        }
    }
}

/// Children that are killed when the guard goes (an error return, a panic).
struct Children(Vec<(String, Child, Option<ExitStatus>)>);

impl Drop for Children {
    fn drop(&mut self) {
        for (_, c, st) in &mut self.0 {
            if st.is_none() {
                let _ = c.kill();
                let _ = c.wait();
            }
        }
    }
}

/// Start the fleet and wait for it.
pub fn fleet(a: FleetArgs) -> AnyResult<ExitCode> {
    let loaded = LoadedScenario::load(&a.scenario)?;
    let name = loaded.scenario.name.clone();
    let modules = flotilla::formation::Formation::build(&loaded.scenario.fleet)?.names;
    let fleet = a.fleet.clone().unwrap_or_else(|| name.clone());
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(&name));
    let ports: Vec<u16> = match a.base_port {
        Some(b) => vec![b],
        None => free_ports(1)?,
    };
    let scheme = if a.insecure { "tcp" } else { "quic" };
    let (security, _temp_keys) = security_args(&a, &fleet, &modules)?;
    let launch = Launch {
        exe: std::env::current_exe()?,
        a: &a,
        fleet: &fleet,
        endpoint: format!("{scheme}/127.0.0.1:{}", ports[0]),
        security,
    };
    let stop = stop_on_signal();
    let mut kids = Children(Vec::new());
    let w = launch.world(&out).spawn()?;
    eprintln!("fleet: world pid {} on {}", w.id(), launch.endpoint);
    kids.0.push(("world".into(), w, None));
    for m in &modules {
        let child = launch.node(m).spawn()?;
        eprintln!("fleet: node {m} pid {} (client of the world)", child.id());
        kids.0.push((m.clone(), child, None));
    }
    let world_status = supervise(&mut kids, &stop)?;
    Ok(match world_status {
        Some(s) if s.success() => ExitCode::SUCCESS,
        other => {
            let why = other.map_or_else(|| "did not finish".to_string(), describe);
            mark_interrupted(&out, &why, &kids);
            ExitCode::FAILURE
        }
    })
}

/// The children's security arguments: `--insecure` (said), or `--keys DIR` with the fleet's
/// keys or an ephemeral set made now (removed when the returned guard goes).
fn security_args(
    a: &FleetArgs,
    fleet: &str,
    modules: &[String],
) -> AnyResult<(Vec<OsString>, Option<TempKeys>)> {
    if a.insecure {
        eprintln!("{}", super::net::INSECURE_WARNING);
        return Ok((vec!["--insecure".into()], None));
    }
    let mut temp_keys = None;
    let dir = match &a.keys {
        Some(k) => k.clone(),
        None => {
            let nanos = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.subsec_nanos());
            let d =
                std::env::temp_dir().join(format!("flotilla-keys-{}-{nanos}", std::process::id()));
            flotilla::distributed::keys::init(&d, fleet, modules)?;
            temp_keys = Some(TempKeys(d.clone()));
            d
        }
    };
    Ok((vec!["--keys".into(), dir.into_os_string()], temp_keys))
}

/// How the children are started: this executable, the fleet's arguments, the world's
/// endpoint, the security arguments.
struct Launch<'a> {
    exe: PathBuf,
    a: &'a FleetArgs,
    fleet: &'a str,
    endpoint: String,
    security: Vec<OsString>,
}

impl Launch<'_> {
    /// `flotilla world`, listening on the endpoint, writing to `out`.
    fn world(&self, out: &Path) -> Command {
        let a = self.a;
        let mut world = Command::new(&self.exe);
        world
            .arg("world")
            .arg(&a.scenario)
            .args(["--fleet", self.fleet, "--listen", &self.endpoint])
            .arg("--out")
            .arg(out)
            .args(&self.security)
            .env(super::net::WARNED_ENV, "1");
        if let Some(z) = &a.zenoh_config {
            world.arg("--zenoh-config").arg(z);
        }
        if a.realtime {
            world.arg("--realtime");
        }
        if let Some(d) = a.duration {
            world.args(["--duration", &d.to_string()]);
        }
        if a.json {
            world.arg("--json");
        }
        world
    }

    /// `flotilla node` of module `m`, a client of the world.
    fn node(&self, m: &str) -> Command {
        let a = self.a;
        let mut c = Command::new(&self.exe);
        c.arg("node")
            .arg(&a.scenario)
            .args(["--module", m, "--fleet", self.fleet])
            .args(["--connect", &self.endpoint])
            .args(&self.security)
            .env(super::net::WARNED_ENV, "1");
        if let Some(z) = &a.zenoh_config {
            c.arg("--zenoh-config").arg(z);
        }
        if a.realtime {
            c.arg("--realtime");
        }
        c
    }
}

/// Wait for every child, saying how each ended; on `stop`, SIGINT to every child; children
/// that outlive the world (or the stop) by 10 s are killed. The world's exit status, if it
/// ended.
fn supervise(kids: &mut Children, stop: &StopFlag) -> AnyResult<Option<ExitStatus>> {
    let mut stopping: Option<Instant> = None;
    let mut world_done: Option<Instant> = None;
    let mut world_status: Option<ExitStatus> = None;
    loop {
        for (who, c, st) in &mut kids.0 {
            if st.is_none()
                && let Some(s) = c.try_wait()?
            {
                *st = Some(s);
                if who == "world" {
                    world_status = Some(s);
                    world_done = Some(Instant::now());
                    if !s.success() {
                        eprintln!("fleet: world ended with {}", describe(s));
                    }
                } else if world_done.is_none() && stopping.is_none() && !s.success() {
                    eprintln!(
                        "fleet: node {who} (pid {}) died with {}; the others carry on",
                        c.id(),
                        describe(s)
                    );
                } else if let Some(w) = world_done
                    && world_status.is_some_and(|w| !w.success())
                {
                    eprintln!(
                        "fleet: node {who} ended with {}, {:.2} s after the world",
                        describe(s),
                        w.elapsed().as_secs_f64()
                    );
                } else if !s.success() {
                    eprintln!("fleet: node {who} ended with {}", describe(s));
                }
            }
        }
        if kids.0.iter().all(|(_, _, st)| st.is_some()) {
            break;
        }
        if stop.is_set() && stopping.is_none() {
            eprintln!("fleet: stopping every child");
            for (_, c, st) in &kids.0 {
                if st.is_none() {
                    signal(c, libc::SIGINT);
                }
            }
            stopping = Some(Instant::now());
        }
        // children that outlive the world (or a stop) by 10 s are killed
        let since = stopping.or(world_done);
        if since.is_some_and(|t| t.elapsed() > Duration::from_secs(10)) {
            for (who, c, st) in &mut kids.0 {
                if st.is_none() {
                    eprintln!("fleet: {who} did not stop: killing it");
                    let _ = c.kill();
                    *st = Some(c.wait()?);
                }
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(world_status)
}

/// The world ended without writing its outputs: keep what its last checkpoint wrote (log.csv,
/// summary.json), mark the summary interrupted with the world's end and every child's.
fn mark_interrupted(out: &std::path::Path, why: &str, kids: &Children) {
    let path = out.join("summary.json");
    let mut v: serde_json::Value = std::fs::read(&path)
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok())
        .unwrap_or_else(|| serde_json::json!({ "partial": "the world wrote no checkpoint" }));
    if v.get("distributed")
        .is_some_and(|d| d["interrupted"] == false)
    {
        // the world finished its outputs before it ended: leave them
        return;
    }
    let children: Vec<serde_json::Value> = kids
        .0
        .iter()
        .map(|(who, _, st)| {
            serde_json::json!({
                "process": who,
                "ended": st.map_or_else(|| "still running".to_string(), describe),
            })
        })
        .collect();
    if let serde_json::Value::Object(m) = &mut v {
        m.insert("interrupted".into(), true.into());
        m.insert("world_ended".into(), why.into());
        m.insert("processes".into(), children.into());
    }
    let _ = std::fs::create_dir_all(out);
    match serde_json::to_string_pretty(&v) {
        Ok(text) if std::fs::write(&path, &text).is_ok() => {
            eprintln!(
                "fleet: the world {why}: partial output in {} (marked interrupted)",
                out.display()
            );
        }
        _ => eprintln!("fleet: the world {why}: could not write {}", path.display()),
    }
}
