//! The code behind Flotilla's libFuzzer targets (`fuzz_targets/*.rs`): each takes arbitrary
//! bytes as one kind of RON input and sends them through the library the way the program does
//! (load, resolve, validate, assemble, a short closed-loop run). A refused input is fine; a
//! finding is a panic (libFuzzer reports it and saves the input), which is also how the checks
//! below report a non-finite state, thrust or summary figure. Hangs and memory are libFuzzer's
//! `-timeout` and `-rss_limit_mb`.

use flotilla::sim::floats::first_bad_float;
use flotilla::sim::{LoadedScenario, Simulation};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// How far an input got (the targets ignore it; the stable test checks that the shipped
/// files get all the way).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Reached {
    /// Not UTF-8, or refused at parse or validation.
    Refused,
    /// Accepted (and, for a scenario, assembled if it is small enough).
    Loaded,
    /// Accepted and run in closed loop.
    Ran,
}

/// Scenario inputs with more modules than this are loaded and validated but not built.
pub const MAX_BUILT_MODULES: u64 = 100;
/// Most steps of the closed-loop run of a scenario input (fewer for larger fleets).
pub const SCENARIO_STEPS: usize = 200;
/// Steps of the run with a fuzzed automaton: 7 s of Fig. 9, past the operator's
/// `make_available` (2 s) and `dock` (5 s).
pub const AUTOMATON_STEPS: usize = 700;

/// The repository root.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map_or_else(|| PathBuf::from(".."), Path::to_path_buf)
}

/// A scratch folder of this thread (libFuzzer runs one; `cargo test` runs several at once)
/// with pristine copies of the shipped vessel and docking files.
fn scratch() -> &'static Path {
    use std::sync::atomic::{AtomicUsize, Ordering};
    static NEXT: AtomicUsize = AtomicUsize::new(0);
    thread_local! {
        static DIR: OnceLock<&'static Path> = const { OnceLock::new() };
    }
    DIR.with(|d| {
        *d.get_or_init(|| {
            let n = NEXT.fetch_add(1, Ordering::Relaxed);
            let d =
                std::env::temp_dir().join(format!("flotilla_libfuzzer_{}_{n}", std::process::id()));
            let _ = std::fs::remove_dir_all(&d);
            std::fs::create_dir_all(d.join("docking")).expect("scratch folder");
            copy_ron(&repo().join("examples/vessels"), &d);
            copy_ron(&repo().join("automata/docking"), &d.join("docking"));
            // one folder per thread for the process's life
            Box::leak(d.into_boxed_path())
        })
    })
}

fn copy_ron(from: &Path, to: &Path) {
    for e in std::fs::read_dir(from).expect("shipped folder").flatten() {
        let p = e.path();
        if p.extension().is_some_and(|x| x == "ron") {
            std::fs::copy(&p, to.join(e.file_name())).expect("copy");
        }
    }
}

/// Step `sim` up to `steps` times; panic on a non-finite hull state or thrust, and on a
/// non-finite or huge figure in the summary.
fn drive(mut sim: Simulation, steps: usize) -> Reached {
    for _ in 0..steps {
        if sim.step().is_err() {
            return Reached::Loaded; // diverged or refused at run time: an error, not a finding
        }
        for i in 0..sim.module_count() {
            let Some(h) = sim.hull(i) else { continue };
            let st = h.state();
            let tau = h.tau();
            assert!(
                st.eta
                    .iter()
                    .chain(st.nu.iter())
                    .chain(tau.iter())
                    .all(|x| x.is_finite()),
                "module {i}: non-finite state {st:?} or tau {tau:?} at t = {}",
                sim.t
            );
        }
    }
    let summary = sim.finish_now().summary;
    if let Some(b) = first_bad_float(&summary, f64::MAX) {
        panic!("summary {} = {}", b.path, b.value);
    }
    Reached::Ran
}

/// Scenario text `text` loaded as if it were `origin`; assembled and run for a few steps.
pub fn scenario_text(text: &str, origin: &Path, steps: usize) -> Reached {
    let Ok(loaded) = LoadedScenario::from_str(text, origin) else {
        return Reached::Refused;
    };
    if loaded.scenario.fleet.module_count().unwrap_or(u64::MAX) > MAX_BUILT_MODULES {
        return Reached::Loaded;
    }
    let Ok(sim) = Simulation::new(loaded).and_then(|s| s.with_threads(1)) else {
        return Reached::Loaded;
    };
    let n = sim.module_count().max(1);
    drive(sim, (2_000 / n).clamp(1, steps))
}

/// Bytes as a scenario file in `examples/scenarios/` (so its relative vessel and automata
/// paths resolve to the shipped files).
pub fn scenario(data: &[u8]) -> Reached {
    let Ok(text) = std::str::from_utf8(data) else {
        return Reached::Refused;
    };
    let origin = repo().join("examples/scenarios/fuzz_input.ron");
    scenario_text(text, &origin, SCENARIO_STEPS)
}

/// Bytes as a vessel file named `module_6ft.ron` beside copies of the shipped vessels (so a
/// `FroudeScaled` base naming itself or a sibling resolves as on disk).
pub fn vessel(data: &[u8]) -> Reached {
    let Ok(text) = std::str::from_utf8(data) else {
        return Reached::Refused;
    };
    let p = scratch().join("module_6ft.ron");
    std::fs::write(&p, text).expect("scratch write");
    let loaded = flotilla::sim::scenario::load_vessel_file(&p);
    std::fs::copy(repo().join("examples/vessels/module_6ft.ron"), &p).expect("restore");
    match loaded {
        Ok(v) => {
            if let Some(b) = first_bad_float(&v, f64::MAX) {
                panic!("vessel {} = {}", b.path, b.value);
            }
            Reached::Loaded
        }
        Err(_) => Reached::Refused,
    }
}

/// Bytes as a docking automaton (in place of `stationary.ron` if its first `role:` is
/// `"stationary"`, else of `moving.ron`): validated; if it validates, Fig. 9 runs with it for
/// [`AUTOMATON_STEPS`] steps, and the model checker's loading path reads it.
pub fn automaton(data: &[u8]) -> Reached {
    let Ok(text) = std::str::from_utf8(data) else {
        return Reached::Refused;
    };
    // the automaton's own role is its first `role:` (a mover's peers name "stationary" too)
    let own_role = text.split("role:").nth(1).unwrap_or("");
    let which = if own_role.trim_start().starts_with("\"stationary\"") {
        "stationary.ron"
    } else {
        "moving.ron"
    };
    let names = flotilla::protocol::validate::default_manoeuvres();
    let (c, report) = flotilla::protocol::validate::validate_str(text, Path::new(which), &names);
    if c.is_none() || !report.is_ok() {
        return Reached::Refused;
    }
    let dir = scratch().join("docking");
    let p = dir.join(which);
    std::fs::write(&p, text).expect("scratch write");
    let fig9 = std::fs::read_to_string(repo().join("examples/scenarios/fig9_docking.ron"))
        .expect("fig9_docking.ron")
        .replace(
            "automata: BuiltinDocking",
            "automata: Files([\"docking/stationary.ron\", \"docking/moving.ron\"])",
        );
    let ran = scenario_text(&fig9, &scratch().join("fig9_fuzz.ron"), AUTOMATON_STEPS);
    let opts = flotilla::verify::CheckOptions {
        paths: vec![dir.clone()],
        movers: 1,
        max_states: 2_000,
        ..Default::default()
    };
    let _ = flotilla::verify::prepare(&opts);
    std::fs::copy(repo().join("automata/docking").join(which), &p).expect("restore");
    ran.max(Reached::Loaded)
}

/// Bytes as a manoeuvre spec, in place of the shipped one of the same name if any (else added
/// to them): the manoeuvre library is built from the set.
pub fn manoeuvre(data: &[u8]) -> Reached {
    let Ok(text) = std::str::from_utf8(data) else {
        return Reached::Refused;
    };
    let Ok(spec) = flotilla::ronfile::from_str::<flotilla::manoeuvre::ManoeuvreSpec>(
        text,
        Path::new("fuzz_input.ron"),
    ) else {
        return Reached::Refused;
    };
    let mut specs = vec![(spec.clone(), PathBuf::from("fuzz_input.ron"))];
    for (path, t) in flotilla::sim::library::BUILTIN_MANOEUVRES {
        let Ok(s) =
            flotilla::ronfile::from_str::<flotilla::manoeuvre::ManoeuvreSpec>(t, Path::new(path))
        else {
            continue;
        };
        if s.name != spec.name {
            specs.push((s, PathBuf::from(path)));
        }
    }
    match flotilla::manoeuvre::ManoeuvreLibrary::from_specs(specs) {
        Ok(_) => Reached::Loaded,
        Err(_) => Reached::Refused,
    }
}
