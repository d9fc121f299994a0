//! The one automata loader (issue 10): an automaton that commands a custom manoeuvre spec is
//! accepted by `run`'s loader, `check`, `validate` and `dot` once they know the spec's folder,
//! and refused by all of them, with the same file:line:column, when they do not.

use flotilla::protocol::loader::{self, LoadError, ManoeuvreNames};
use flotilla::sim::library::automata;
use flotilla::sim::scenario::AutomataSource;
use std::path::{Path, PathBuf};
use std::process::Command;

/// A folder with the shipped specs plus `assemble_slow`, and a mover that commands it.
struct Fixture {
    dir: PathBuf,
}

impl Fixture {
    fn new(tag: &str) -> Self {
        let dir =
            std::env::temp_dir().join(format!("flotilla_loader_{tag}_{}", std::process::id()));
        let specs = dir.join("manoeuvres");
        let protocol = dir.join("protocol");
        std::fs::create_dir_all(&specs).unwrap();
        std::fs::create_dir_all(&protocol).unwrap();
        for e in std::fs::read_dir("automata/manoeuvres").unwrap() {
            let p = e.unwrap().path();
            std::fs::copy(&p, specs.join(p.file_name().unwrap())).unwrap();
        }
        let slow = std::fs::read_to_string("automata/manoeuvres/assemble.ron")
            .unwrap()
            .replace("name: \"assemble\"", "name: \"assemble_slow\"")
            .replace("close_speed_m_per_s: 0.05", "close_speed_m_per_s: 0.03");
        std::fs::write(specs.join("assemble_slow.ron"), slow).unwrap();
        std::fs::copy(
            "automata/docking/stationary.ron",
            protocol.join("stationary.ron"),
        )
        .unwrap();
        let mover = std::fs::read_to_string("automata/docking/moving.ron")
            .unwrap()
            .replace("\"assemble\"", "\"assemble_slow\"");
        std::fs::write(protocol.join("moving.ron"), mover).unwrap();
        Self { dir }
    }
    fn specs(&self) -> PathBuf {
        self.dir.join("manoeuvres")
    }
    fn protocol(&self) -> PathBuf {
        self.dir.join("protocol")
    }
}

impl Drop for Fixture {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn flotilla(args: &[&str]) -> (i32, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_flotilla"))
        .args(args)
        .env("NO_COLOR", "1")
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    (o.status.code().unwrap_or(-1), text)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn the_simulators_loader_and_the_checkers_agree() {
    let f = Fixture::new("lib");
    let source = AutomataSource::Dir(s(&f.protocol()).to_string());
    // the defaults do not know the spec: refused, with the line of the command
    let err = automata(&source, Path::new("."), &ManoeuvreNames::builtin()).unwrap_err();
    let text = err.to_string();
    assert!(text.contains("moving.ron"), "{text}");
    assert!(text.contains("assemble_slow"), "{text}");
    let flotilla::sim::library::LibraryError::Automaton(LoadError::Invalid { findings, .. }) = &err
    else {
        panic!("{err:?}")
    };
    assert!(findings.iter().all(|x| x.line > 0 && x.col > 0));
    // with the scenario's library it loads, and the checker's loader gives the same automata
    let names = ManoeuvreNames::from_dir(Some(&f.specs())).unwrap();
    let sim = automata(&source, Path::new("."), &names).unwrap();
    let files = loader::collect(&[f.protocol()]).unwrap();
    let check = flotilla::verify::load_automata(&files.automata, &names).unwrap();
    assert_eq!(sim.len(), 2);
    assert_eq!(
        sim.iter().map(|a| &a.name).collect::<Vec<_>>(),
        check.iter().map(|a| &a.name).collect::<Vec<_>>()
    );
    assert!(
        check
            .iter()
            .any(|a| a.manoeuvres.iter().any(|m| m == "assemble_slow"))
    );
}

#[test]
fn check_validate_and_dot_know_a_custom_spec_folder() {
    let f = Fixture::new("cli");
    let (protocol, specs) = (f.protocol(), f.specs());
    for cmd in [
        vec!["check", s(&protocol), "--movers", "1"],
        vec!["validate", s(&protocol)],
        vec!["dot", s(&protocol)],
    ] {
        let (code, out) = flotilla(&cmd);
        assert_ne!(code, 0, "{cmd:?} accepted an unknown spec:\n{out}");
        assert!(out.contains("assemble_slow"), "{cmd:?}:\n{out}");
        assert!(
            out.contains("moving.ron:"),
            "{cmd:?} names no file:line:\n{out}"
        );
        let mut with = cmd.clone();
        with.extend(["--manoeuvre-dir", s(&specs)]);
        let (code, out) = flotilla(&with);
        assert_eq!(code, 0, "{with:?}:\n{out}");
    }
    // a folder that is not a spec library is an error, not the defaults
    let (code, out) = flotilla(&["validate", s(&protocol), "--manoeuvre-dir", "no/such/dir"]);
    assert_ne!(code, 0, "{out}");
    assert!(out.contains("no/such/dir"), "{out}");
}
