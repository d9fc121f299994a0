//! docs/tutorial-protocol.md, followed: its RON files are the ones in examples/tutorial/, and
//! every `$ flotilla ...` command in it runs with the exit status it states and prints every
//! output line it shows. The closed-loop claims of its last section are checked too.

use flotilla::sim::scenario::AutomataSource;
use flotilla::sim::{LoadedScenario, Simulation};
use std::path::Path;
use std::process::Command;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn doc() -> String {
    std::fs::read_to_string(root().join("docs/tutorial-protocol.md")).unwrap()
}

#[test]
fn the_tutorial_shows_its_files_verbatim() {
    let d = doc();
    for f in ["v1/leader.ron", "v1/follower.ron", "v1/properties.ron"] {
        let text = std::fs::read_to_string(root().join("examples/tutorial").join(f)).unwrap();
        assert!(
            d.contains(&text),
            "docs/tutorial-protocol.md does not show {f} as it is"
        );
    }
    // The fixes it shows are in the files.
    let v2 = std::fs::read_to_string(root().join("examples/tutorial/v2/leader.ron")).unwrap();
    assert!(v2.contains(r#"(from: "Asking", on: Timeout("retry_t"),"#));
    let v3 = std::fs::read_to_string(root().join("examples/tutorial/v3/follower.ron")).unwrap();
    assert!(
        v3.contains(r#"(from: "Coupled", on: Receive(message: "Couple", from: Role("leader")),"#)
    );
}

#[test]
fn every_command_of_the_tutorial_does_what_it_says() {
    let d = doc();
    let mut n = 0;
    let mut lines = d.lines();
    while let Some(l) = lines.next() {
        let Some(cmd) = l.strip_prefix("$ flotilla ") else {
            continue;
        };
        let mut expected = vec![];
        let mut status = None;
        for o in lines.by_ref() {
            if let Some(s) = o.strip_prefix("[exit status ") {
                status = Some(s.trim_end_matches(']').parse::<i32>().unwrap());
                break;
            }
            // `…` marks lines the tutorial leaves out (times, layout): said, not silent
            if o.trim() != "…" {
                expected.push(o.to_string());
            }
        }
        let out = Command::new(env!("CARGO_BIN_EXE_flotilla"))
            .args(cmd.split_whitespace())
            .current_dir(root())
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert_eq!(
            out.status.code(),
            status,
            "`flotilla {cmd}`: exit status\n{stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let got: Vec<&str> = stdout.lines().map(str::trim_end).collect();
        for e in &expected {
            assert!(
                got.contains(&e.trim_end()),
                "`flotilla {cmd}` no longer prints\n{e}\nit printed:\n{stdout}"
            );
        }
        n += 1;
    }
    assert_eq!(n, 5, "commands found in the tutorial");
}

#[test]
fn the_tutorial_scenario_couples_and_version_2_gets_stuck() {
    let run = |dir: &str| {
        let mut l = LoadedScenario::load(&root().join("examples/tutorial/couple.ron")).unwrap();
        if let Some(p) = l.scenario.protocol.as_mut() {
            p.automata = AutomataSource::Dir(dir.into());
        }
        Simulation::new(l).unwrap().run(|_| {}).unwrap()
    };
    let state = |o: &flotilla::sim::RunOutput, id: &str| {
        let m = o.summary.modules.iter().find(|m| m.id == id).unwrap();
        (m.final_manoeuvre.clone(), m.protocol_state.clone().unwrap())
    };
    let v3 = run("v3");
    assert_eq!(
        state(&v3, "lead"),
        ("coordinated_dp".into(), "Coupled".into())
    );
    assert_eq!(
        state(&v3, "wing"),
        ("coordinated_dp".into(), "Coupled".into())
    );
    // The follower's first confirmation was lost and retries were needed (the run shows the
    // bug version 2 has).
    let dropped: Vec<String> = v3
        .protocol_trace
        .iter()
        .filter_map(|e| match &e.event {
            flotilla::protocol::engine::TraceEvent::Dropped { message, .. } => {
                Some(message.clone())
            }
            _ => None,
        })
        .collect();
    assert_eq!(dropped, ["Coupled", "Couple", "Couple"]);
    let v2 = run("v2");
    assert_eq!(state(&v2, "lead"), ("dp".into(), "Asking".into()));
    assert_eq!(
        state(&v2, "wing"),
        ("coordinated_dp".into(), "Coupled".into())
    );
}
