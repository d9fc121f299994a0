//! Process helpers of the distributed tests: a `flotilla` child killed on drop with its stderr
//! lines through a channel, `flotilla run` for the reference, byte comparison of outputs.
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// Hull length 1.83 m plus 5 cm (as tests/fig9_docking.rs).
pub const SAFETY_M: f64 = 1.83 + 0.05;

pub fn exe() -> &'static str {
    env!("CARGO_BIN_EXE_flotilla")
}

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

pub fn tmp(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("distributed")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A child process killed on drop; its stderr lines come through a channel (and are echoed).
pub struct Proc {
    pub child: Child,
    pub lines: mpsc::Receiver<String>,
}

impl Proc {
    pub fn spawn(args: &[&str]) -> Proc {
        let mut child = Command::new(exe())
            .args(args)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn flotilla");
        let err = child.stderr.take().unwrap();
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for l in BufReader::new(err).lines().map_while(Result::ok) {
                eprintln!("  | {l}");
                if tx.send(l).is_err() {
                    break;
                }
            }
        });
        Proc { child, lines }
    }

    /// Wait for a stderr line containing `pat`, at most `limit`; returns the line.
    pub fn wait_line(&self, pat: &str, limit: Duration, seen: &mut Vec<String>) -> Option<String> {
        let end = Instant::now() + limit;
        while let Some(left) = end.checked_duration_since(Instant::now()) {
            match self.lines.recv_timeout(left) {
                Ok(l) => {
                    seen.push(l.clone());
                    if l.contains(pat) {
                        return Some(l);
                    }
                }
                Err(mpsc::RecvTimeoutError::Timeout) => return None,
                Err(mpsc::RecvTimeoutError::Disconnected) => return None,
            }
        }
        None
    }

    /// Wait for exit at most `limit`; kill on time-out (and fail).
    pub fn finish(mut self, limit: Duration, seen: &mut Vec<String>) -> std::process::ExitStatus {
        let end = Instant::now() + limit;
        loop {
            while let Ok(l) = self.lines.try_recv() {
                seen.push(l);
            }
            if let Some(st) = self.child.try_wait().unwrap() {
                // the reader thread drains what is left
                std::thread::sleep(Duration::from_millis(50));
                while let Ok(l) = self.lines.try_recv() {
                    seen.push(l);
                }
                return st;
            }
            assert!(
                Instant::now() < end,
                "process did not finish within {limit:?}"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        // SIGINT first: the fleet forwards it to its children (quietly: it may be gone)
        if let Ok(None) = self.child.try_wait() {
            let _ = Command::new("kill")
                .args(["-INT", &self.child.id().to_string()])
                .stderr(Stdio::null())
                .status();
        }
        let end = Instant::now() + Duration::from_secs(5);
        while Instant::now() < end {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

pub fn run_sim(scenario: &Path, out: &Path) {
    let st = Command::new(exe())
        .arg("run")
        .arg(scenario)
        .arg("--out")
        .arg(out)
        .arg("--json")
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success());
}

/// `flotilla fleet SCENARIO --out OUT` (secured, lock-step) to its end, which must be a
/// success within 300 s; the fleet's output lines.
pub fn fleet_to_end(scenario: &Path, out: &Path) -> Vec<String> {
    let fleet = Proc::spawn(&[
        "fleet",
        scenario.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let mut seen = Vec::new();
    let st = fleet.finish(std::time::Duration::from_secs(300), &mut seen);
    assert!(st.success(), "fleet failed: {st:?} {seen:?}");
    seen
}

pub fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

pub fn summary(out: &Path) -> serde_json::Value {
    serde_json::from_slice(&read(&out.join("summary.json"))).unwrap()
}

pub fn assert_same(a: &Path, b: &Path, file: &str) {
    let (x, y) = (read(&a.join(file)), read(&b.join(file)));
    if x != y {
        let first = x
            .split(|&c| c == b'\n')
            .zip(y.split(|&c| c == b'\n'))
            .position(|(p, q)| p != q);
        panic!(
            "{file} differs ({} vs {} bytes), first differing line {first:?}",
            x.len(),
            y.len()
        );
    }
}

/// The world's endpoint from the fleet's "world pid N on tcp/..." line.
pub fn world_endpoint(line: &str) -> String {
    line.rsplit(' ').next().unwrap().to_string()
}
