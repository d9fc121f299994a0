//! Supervisor integration tests: every transition of the declared table, refusals, invariant
//! fallback, termination → next, the switch trace (insta snapshot), and the reference side of the
//! blending requirement.

use flotilla::manoeuvre::{
    FormationSlot, ManoeuvreContext, ManoeuvreLibrary, ManoeuvreSpec, PeerView,
};
use flotilla::math::{Vec3, rotation};
use flotilla::supervisor::{
    CauseKind, Setpoint, StartIn, Supervisor, SupervisorConfig, SupervisorError, TRANSITIONS,
    transition_table_dot,
};
use flotilla::types::{
    ManoeuvreCommand, ManoeuvreKind, PeerState, ResolvedCommand, SupervisorEvent,
};
use flotilla::units::TimeStep;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::Arc;

fn shipped_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("automata/manoeuvres")
}

fn shipped() -> Arc<ManoeuvreLibrary> {
    Arc::new(ManoeuvreLibrary::load_dir(&shipped_dir()).unwrap())
}

/// The shipped specs plus test-only ones, with an optional edit.
fn library_with(extra: &[&str], edit: impl Fn(&mut ManoeuvreSpec)) -> Arc<ManoeuvreLibrary> {
    let lib = ManoeuvreLibrary::load_dir(&shipped_dir()).unwrap();
    let mut specs: Vec<(ManoeuvreSpec, PathBuf)> = lib
        .specs()
        .iter()
        .map(|c| (c.spec.clone(), c.origin.clone()))
        .collect();
    for text in extra {
        let s: ManoeuvreSpec = flotilla::ronfile::from_str(text, Path::new("extra.ron")).unwrap();
        specs.push((s, PathBuf::from("extra.ron")));
    }
    for (s, _) in &mut specs {
        edit(s);
    }
    Arc::new(ManoeuvreLibrary::from_specs(specs).unwrap())
}

/// Assemble variant that completes into DP (exercises assemble → dp on completion).
const ASSEMBLE_DP: &str = r#"(
    name: "assemble_then_dp",
    kind: Assemble,
    parameters: Assemble((
        berth_offset: Some((-2.1, 0.0, 0.0)),
        standoff_m: 1.0,
        approach: (max_speed_m_per_s: 0.5, max_accel_m_per_s2: 0.1, max_yaw_rate_rad_per_s: 0.05, min_duration_s: 2.0),
        close_speed_m_per_s: 0.1,
        align_pos_m: 0.05, align_yaw_rad: 0.02, align_hold_s: 1.0,
    )),
    termination: HeldFor(condition: RelativePoseErrorBelow(peer: Target, pos_m: 0.02, yaw_rad: 0.02), duration_s: 1.0),
    next: "dp",
)"#;

/// A test world: the vessel tracks the reference perfectly (plus an optional constant offset),
/// one peer "c" at the origin, a formation slot, wind from the east.
struct World {
    k: u64,
    dt: f64,
    eta: Vec3,
    nu: Vec3,
    /// Constant tracking offset added to the reference pose.
    track_err: Vec3,
    peer: Option<PeerState>,
    peer_fresh: bool,
    slot: Option<FormationSlot>,
    wind_from: f64,
    /// Formation frame heading at θ = 0 (the host adds θ).
    frame0: f64,
    events: Vec<SupervisorEvent>,
    last: Option<Setpoint>,
}

impl World {
    fn new(eta: Vec3) -> Self {
        Self {
            k: 0,
            dt: 0.1,
            eta,
            nu: Vec3::zeros(),
            track_err: Vec3::zeros(),
            peer: Some(PeerState {
                eta: Vec3::zeros(),
                nu: Vec3::zeros(),
                stamp_s: 0.0,
            }),
            peer_fresh: true,
            slot: Some(FormationSlot {
                offset: Vec3::new(-1.05, 0.0, 0.0),
                centroid: Vec3::new(-1.05, 0.0, 0.0),
                heading_rad: 0.0,
            }),
            wind_from: std::f64::consts::FRAC_PI_2,
            frame0: 0.0,
            events: Vec::new(),
            last: None,
        }
    }
    fn t(&self) -> f64 {
        self.k as f64 * self.dt
    }
    fn step(
        &mut self,
        sup: &mut Supervisor,
        cmds: &[ManoeuvreCommand],
    ) -> Result<Setpoint, SupervisorError> {
        let t = self.t();
        if self.peer_fresh
            && let Some(p) = &mut self.peer
        {
            p.stamp_s = t;
        }
        if let Some(s) = &mut self.slot {
            s.heading_rad = self.frame0 + self.last.map_or(0.0, |l| l.formation_rotation_rad);
        }
        let peers = [PeerView {
            module: flotilla::types::ModuleId::new(1),
            name: "c",
            state: self.peer,
            lost: false,
        }];
        let ctx = ManoeuvreContext {
            t_s: t,
            dt_s: TimeStep::new(self.dt).unwrap(),
            eta: self.eta,
            nu: self.nu,
            peers: &peers,
            wind_from_rad: self.wind_from,
            wind_speed_m_per_s: 8.0,
            slot: self.slot,
        };
        // the config stage: names resolved once ("c" is module 1; any other name a module
        // that is not a neighbour)
        let cmds: Vec<ResolvedCommand> = cmds
            .iter()
            .map(|c| {
                sup.library()
                    .resolve(c, |n| {
                        Some(flotilla::types::ModuleId::new(if n == "c" {
                            1
                        } else {
                            99
                        }))
                    })
                    .map_err(SupervisorError::InvalidCommand)
            })
            .collect::<Result<_, _>>()?;
        let sp = sup.step(&ctx, &cmds, &mut self.events)?;
        if sp.thrust_enabled {
            self.eta = sp.reference.eta + self.track_err;
            self.nu = rotation(self.eta.z).transpose() * sp.reference.eta_dot;
        }
        self.last = Some(sp);
        self.k += 1;
        Ok(sp)
    }
    fn run(&mut self, sup: &mut Supervisor, seconds: f64) {
        let n = (seconds / self.dt).round() as u64;
        for _ in 0..n {
            self.step(sup, &[]).unwrap();
        }
    }
    fn run_until(&mut self, sup: &mut Supervisor, name: &str, max_s: f64) {
        let n = (max_s / self.dt).round() as u64;
        for _ in 0..n {
            self.step(sup, &[]).unwrap();
            if sup.active() == name {
                return;
            }
        }
        panic!("still in {} after {max_s} s, wanted {name}", sup.active());
    }
}

fn cmd(name: &str) -> ManoeuvreCommand {
    ManoeuvreCommand {
        manoeuvre: name.into(),
        target: None,
        offset: None,
    }
}
fn cmd_to(name: &str, target: &str) -> ManoeuvreCommand {
    ManoeuvreCommand {
        manoeuvre: name.into(),
        target: Some(target.into()),
        offset: None,
    }
}

fn sup(lib: Arc<ManoeuvreLibrary>, start: StartIn) -> Supervisor {
    Supervisor::new(
        lib,
        SupervisorConfig {
            default_blend_s: 2.0,
            blend_override_s: None,
            start,
        },
    )
    .unwrap()
}

/// Commands, completions and invariant violations through the whole table; returns the
/// supervisors' logs.
fn tour() -> Vec<(String, Vec<flotilla::supervisor::SwitchRecord>)> {
    let lib = library_with(&[ASSEMBLE_DP], |_| {});
    let mut logs = Vec::new();

    // 1. Command tour from Off, near the slot (1 m off it).
    let mut w = World::new(Vec3::new(-2.1, 1.0, 0.0));
    w.peer = Some(PeerState {
        eta: Vec3::new(5.0, 0.0, 0.0),
        nu: Vec3::zeros(),
        stamp_s: 0.0,
    });
    let mut s = sup(lib.clone(), StartIn::Off);
    let script: &[(&str, Option<&str>)] = &[
        ("dp", None),
        ("off", None),
        ("dp", None),
        ("coordinated_dp", None),
        ("rotate_into_wind", None),
        ("coordinated_dp", None),
        ("rotate_into_wind", None),
        ("dp", None),
        ("coordinated_dp", None),
        ("rotate_into_wind", None),
        ("off", None),
        ("dp", None),
        ("coordinated_dp", None),
        ("separate", Some("c")),
        ("dp", None),
        ("separate", Some("c")),
        ("off", None),
        ("dp", None),
        ("assemble", Some("c")),
        ("dp", None),
        ("assemble", Some("c")),
        ("separate", Some("c")),
        ("off", None),
        ("dp", None),
        ("assemble", Some("c")),
        ("off", None),
        ("dp", None),
        ("coordinated_dp", None),
        ("off", None),
        ("dp", None),
        ("coordinated_dp", None),
        ("dp", None),
        // joined before the approach completed: coordinated DP by command
        ("assemble", Some("c")),
        ("coordinated_dp", None),
    ];
    for (name, target) in script {
        let c = match target {
            Some(t) => cmd_to(name, t),
            None => cmd(name),
        };
        w.events.clear();
        w.step(&mut s, &[c]).unwrap();
        assert_eq!(s.active(), *name, "command {name}: {:?}", w.events);
        // Shorter than separate's 3 s completion hold, so the next command finds it active.
        w.run(&mut s, 1.5);
    }
    // DP set-point jump: dp → dp.
    let jump = ManoeuvreCommand {
        manoeuvre: "dp".into(),
        target: None,
        offset: Some([-2.0, 1.5, 0.0]),
    };
    w.step(&mut s, &[jump]).unwrap();
    w.run(&mut s, 5.0);
    assert!((w.eta - Vec3::new(-2.0, 1.5, 0.0)).norm() < 1e-9);
    logs.push(("commands".to_string(), s.switch_log().to_vec()));

    // 2. Completions: assemble → coordinated_dp → rotate_into_wind → coordinated_dp; then
    //    separate → dp; then assemble_then_dp → dp.
    let mut w = World::new(Vec3::new(-8.0, 1.0, 0.0));
    let mut s = sup(lib.clone(), StartIn::Dp);
    w.run(&mut s, 1.0);
    w.step(&mut s, &[cmd_to("assemble", "c")]).unwrap();
    assert_eq!(s.active(), "assemble", "{:?}", w.events);
    w.run_until(&mut s, "coordinated_dp", 600.0);
    assert!(w.events.contains(&SupervisorEvent::Complete {
        spec: s.library().id_of("assemble").unwrap()
    }));
    w.run(&mut s, 6.0);
    w.step(&mut s, &[cmd("rotate_into_wind")]).unwrap();
    assert_eq!(s.active(), "rotate_into_wind", "{:?}", w.events);
    w.run_until(&mut s, "coordinated_dp", 600.0);
    let theta = w.last.unwrap().formation_rotation_rad;
    // The termination holds the heading within 0.0175 rad of the goal (≥ 5σ of the default
    // heading noise, so it completes on the raw measurement, tests/terminations.rs): it may fire
    // in the last degree of the turn, and the formation keeps θ at completion.
    assert!(
        (theta - std::f64::consts::FRAC_PI_2).abs() < 0.0175,
        "θ = {theta}"
    );
    w.run(&mut s, 6.0);
    // The partner turned with the formation: it sits at the other slot, c + R(θ)·(1.05, 0).
    w.peer.as_mut().unwrap().eta = Vec3::new(-1.05, 1.05, std::f64::consts::FRAC_PI_2);
    w.step(&mut s, &[cmd_to("separate", "c")]).unwrap();
    assert_eq!(s.active(), "separate", "{:?}", w.events);
    w.run_until(&mut s, "dp", 600.0);
    w.run(&mut s, 5.0);
    w.step(&mut s, &[cmd_to("assemble_then_dp", "c")]).unwrap();
    assert_eq!(s.active(), "assemble_then_dp", "{:?}", w.events);
    w.run(&mut s, 1.0);
    w.run_until(&mut s, "dp", 600.0);
    logs.push(("completions".to_string(), s.switch_log().to_vec()));

    // 3. Invariant violations, each falling back to DP at the current pose.
    let mut w = World::new(Vec3::new(-2.1, 0.5, 0.0));
    let mut s = sup(lib.clone(), StartIn::Dp);
    w.run(&mut s, 1.0);
    // coordinated_dp: dragged 6 m off the slot.
    w.step(&mut s, &[cmd("coordinated_dp")]).unwrap();
    w.run(&mut s, 2.0);
    w.eta.y += 6.0;
    let hold = w.eta;
    w.run(&mut s, 0.2);
    assert_eq!(s.active(), "dp");
    assert!(w.events.iter().any(|e| matches!(e, SupervisorEvent::InvariantViolated { spec, condition } if s.library().name(*spec) == "coordinated_dp" && condition.starts_with("PoseErrorBelow"))));
    // Falls back to DP at the pose where the violation was seen (after the blend).
    w.run(&mut s, 5.0);
    assert!((w.eta - hold).norm() < 1e-9);
    // rotate_into_wind: kicked to 2 m/s.
    w.eta = Vec3::new(-2.1, 0.0, 0.0);
    w.step(&mut s, &[cmd("dp")]).unwrap();
    w.run(&mut s, 5.0);
    w.step(&mut s, &[cmd("coordinated_dp")]).unwrap();
    w.run(&mut s, 1.0);
    w.step(&mut s, &[cmd("rotate_into_wind")]).unwrap();
    assert_eq!(s.active(), "rotate_into_wind", "{:?}", w.events);
    w.run(&mut s, 1.0);
    w.nu = Vec3::new(2.0, 0.0, 0.0);
    w.track_err = Vec3::zeros();
    let k0 = s.switch_log().len();
    w.step(&mut s, &[]).unwrap();
    assert_eq!(s.active(), "dp");
    assert_eq!(s.switch_log().len(), k0 + 1);
    // assemble: the target drifts within 1.9 m.
    w.run(&mut s, 3.0);
    w.eta = Vec3::new(-8.0, 0.0, 0.0);
    w.step(&mut s, &[cmd("dp")]).unwrap();
    w.run(&mut s, 3.0);
    w.step(&mut s, &[cmd_to("assemble", "c")]).unwrap();
    assert_eq!(s.active(), "assemble", "{:?}", w.events);
    w.run(&mut s, 2.0);
    w.peer.as_mut().unwrap().eta = w.eta + Vec3::new(1.0, 0.0, 0.0);
    w.step(&mut s, &[]).unwrap();
    assert_eq!(s.active(), "dp");
    // separate: the peer comes within 1.5 m.
    w.peer.as_mut().unwrap().eta = Vec3::zeros();
    w.eta = Vec3::new(-2.1, 0.0, 0.0);
    w.step(&mut s, &[cmd("dp")]).unwrap();
    w.run(&mut s, 5.0);
    w.step(&mut s, &[cmd_to("separate", "c")]).unwrap();
    assert_eq!(s.active(), "separate", "{:?}", w.events);
    w.run(&mut s, 2.0);
    w.peer.as_mut().unwrap().eta = w.eta + Vec3::new(0.0, 1.0, 0.0);
    w.step(&mut s, &[]).unwrap();
    assert_eq!(s.active(), "dp");
    logs.push(("invariants".to_string(), s.switch_log().to_vec()));
    logs
}

fn kind_of(lib: &ManoeuvreLibrary, name: &str) -> ManoeuvreKind {
    lib.specs()
        .iter()
        .find(|s| s.spec.name == name)
        .unwrap()
        .spec
        .kind
}

#[test]
fn every_allowed_transition_is_exercised_and_nothing_else_happens() {
    let lib = library_with(&[ASSEMBLE_DP], |_| {});
    let logs = tour();
    let mut seen = BTreeSet::new();
    for (_, log) in &logs {
        for r in log {
            seen.insert((
                kind_of(&lib, &r.from),
                kind_of(&lib, &r.to),
                CauseKind::of(&r.cause),
            ));
        }
    }
    let table: BTreeSet<_> = TRANSITIONS.iter().copied().collect();
    let missing: Vec<_> = table.difference(&seen).collect();
    assert!(missing.is_empty(), "not exercised: {missing:?}");
    assert!(seen.is_subset(&table));
}

/// (time, from, to, cause) of one switch.
type TraceRow = (String, String, String, String);

#[test]
fn switch_trace_snapshot() {
    let logs = tour();
    let trace: Vec<(String, Vec<TraceRow>)> = logs
        .into_iter()
        .map(|(n, log)| {
            (
                n,
                log.into_iter()
                    .map(|r| {
                        (
                            format!("{:.1}", r.t_s),
                            r.from,
                            r.to,
                            format!("{:?}", r.cause),
                        )
                    })
                    .collect(),
            )
        })
        .collect();
    insta::assert_ron_snapshot!(trace);
}

#[test]
fn refused_commands_leave_the_state_unchanged() {
    let lib = shipped();
    let mut w = World::new(Vec3::new(-8.0, 0.0, 0.0));
    let mut s = sup(lib, StartIn::Off);
    // Not in the table: off → assemble.
    w.step(&mut s, &[cmd_to("assemble", "c")]).unwrap();
    assert_eq!(s.active(), "off");
    assert!(
        matches!(&w.events[..], [SupervisorEvent::Refused { spec, condition }]
        if s.library().name(*spec) == "assemble" && condition.contains("off -> assemble"))
    );
    assert!(!w.last.unwrap().thrust_enabled);
    w.step(&mut s, &[cmd("dp")]).unwrap();
    assert_eq!(s.active(), "dp");
    // Stale comms: the pre-condition is named.
    w.peer_fresh = false;
    w.run(&mut s, 2.0);
    w.events.clear();
    w.step(&mut s, &[cmd_to("assemble", "c")]).unwrap();
    assert_eq!(s.active(), "dp");
    match &w.events[..] {
        [SupervisorEvent::Refused { spec, condition }] => {
            assert_eq!(s.library().name(*spec), "assemble");
            assert!(
                condition.starts_with("CommsFresherThan(peer: Target(c), s: 1)"),
                "{condition}"
            );
        }
        e => panic!("{e:?}"),
    }
    // Too close to the target.
    w.peer_fresh = true;
    w.peer.as_mut().unwrap().eta = w.eta + Vec3::new(2.0, 0.0, 0.0);
    w.events.clear();
    w.step(&mut s, &[cmd_to("assemble", "c")]).unwrap();
    assert_eq!(s.active(), "dp");
    assert!(
        matches!(&w.events[..], [SupervisorEvent::Refused { condition, .. }] if condition.starts_with("SeparationFromPeerAbove"))
    );
    // Unknown target peer, missing slot.
    w.events.clear();
    w.step(&mut s, &[cmd_to("assemble", "nobody")]).unwrap();
    assert!(
        matches!(&w.events[..], [SupervisorEvent::Refused { condition, .. }] if condition.contains("module #99 is not a neighbour"))
    );
    w.slot = None;
    w.events.clear();
    w.step(&mut s, &[cmd("coordinated_dp")]).unwrap();
    assert!(
        matches!(&w.events[..], [SupervisorEvent::Refused { condition, .. }] if condition.contains("no formation slot"))
    );
    assert_eq!(s.active(), "dp");
    // A spec name that does not exist is refused when the command is resolved (the config
    // stage), before the supervisor sees it: the supervisor only takes ids of its library.
    let e = s
        .library()
        .resolve(&cmd("warp_drive"), |_| None)
        .unwrap_err();
    assert!(e.contains("unknown manoeuvre 'warp_drive'"), "{e}");
    let e = s
        .library()
        .resolve(&cmd_to("assemble", "x"), |_| None)
        .unwrap_err();
    assert!(e.contains("unknown target module 'x'"), "{e}");
}

#[test]
fn setpoint_flags_follow_the_hierarchy() {
    let lib = shipped();
    let mut w = World::new(Vec3::new(-2.1, 0.0, 0.0));
    let mut s = sup(lib, StartIn::Off);
    let sp = w.step(&mut s, &[]).unwrap();
    assert!(!sp.thrust_enabled && !sp.coupling && sp.kind == ManoeuvreKind::Off);
    let sp = w.step(&mut s, &[cmd("dp")]).unwrap();
    assert!(sp.thrust_enabled && !sp.coupling && sp.kind == ManoeuvreKind::Dp);
    let sp = w.step(&mut s, &[cmd("coordinated_dp")]).unwrap();
    assert!(sp.thrust_enabled && sp.coupling && sp.kind == ManoeuvreKind::CoordinatedDp);
    assert!(sp.blending);
    assert_eq!(s.library().name(sp.spec), "coordinated_dp");
}

#[test]
fn nan_context_is_an_error() {
    let mut s = sup(shipped(), StartIn::Off);
    let mut w = World::new(Vec3::new(f64::NAN, 0.0, 0.0));
    let e = w.step(&mut s, &[]).unwrap_err();
    assert!(e.to_string().contains("eta"), "{e}");
}

#[test]
fn dot_export_has_every_row() {
    let d = transition_table_dot();
    assert!(d.starts_with("digraph manoeuvres {"));
    assert_eq!(d.matches(" -> ").count(), TRANSITIONS.len());
}

/// Effective acceleration the DSC sees: second difference of the emitted η_d (planar norm), and
/// the analytic |η̈_d| field.
fn peaks(refs: &[Setpoint], dt: f64) -> (f64, f64) {
    let mut fd: f64 = 0.0;
    let mut an: f64 = 0.0;
    for w in refs.windows(3) {
        let a = (w[2].reference.eta - 2.0 * w[1].reference.eta + w[0].reference.eta) / (dt * dt);
        fd = fd.max(a.x.hypot(a.y));
    }
    for r in refs {
        an = an.max(r.reference.eta_ddot.x.hypot(r.reference.eta_ddot.y));
    }
    (fd, an)
}

fn dp_jump(blend: Option<f64>) -> Vec<Setpoint> {
    let lib = library_with(&[], |s| {
        if s.name == "dp" {
            s.blend_s = blend;
        }
    });
    let mut w = World::new(Vec3::new(0.0, 0.0, 0.0));
    let mut s = sup(lib, StartIn::Dp);
    w.run(&mut s, 1.0);
    let mut out = vec![w.last.unwrap()];
    let jump = ManoeuvreCommand {
        manoeuvre: "dp".into(),
        target: None,
        offset: Some([1.0, 0.5, 0.0]),
    };
    out.push(w.step(&mut s, &[jump]).unwrap());
    for _ in 0..100 {
        out.push(w.step(&mut s, &[]).unwrap());
    }
    out
}

fn dp_to_assemble(blend: Option<f64>) -> Vec<Setpoint> {
    let lib = library_with(&[], |s| {
        if s.name == "assemble" {
            s.blend_s = blend;
        }
    });
    let mut w = World::new(Vec3::new(-8.0, 1.0, 0.0));
    // A steady 0.3 m tracking offset (an unbalanced disturbance): the assemble path starts where
    // the vessel is, not where the DP reference is.
    w.track_err = Vec3::new(0.2, -0.2, 0.0);
    let mut s = sup(lib, StartIn::Dp);
    w.run(&mut s, 10.0);
    let mut out = vec![w.last.unwrap()];
    out.push(w.step(&mut s, &[cmd_to("assemble", "c")]).unwrap());
    assert_eq!(s.active(), "assemble");
    for _ in 0..400 {
        out.push(w.step(&mut s, &[]).unwrap());
    }
    out
}

#[test]
fn blending_cuts_peak_reference_acceleration() {
    let dt = 0.1;
    let (hard_fd, hard_an) = peaks(&dp_jump(Some(0.0)), dt);
    let soft = dp_jump(Some(4.0));
    let (soft_fd, soft_an) = peaks(&soft, dt);
    // No overshoot of the new set point (1, 0.5): monotone in x, never past it.
    for w in soft.windows(2) {
        assert!(w[1].reference.eta.x >= w[0].reference.eta.x - 1e-12);
        assert!(w[1].reference.eta.x <= 1.0 + 1e-12 && w[1].reference.eta.y <= 0.5 + 1e-12);
    }
    assert!((soft.last().unwrap().reference.eta - Vec3::new(1.0, 0.5, 0.0)).norm() < 1e-12);
    eprintln!(
        "dp jump: hard fd {hard_fd:.4} (analytic {hard_an:.4}), blended fd {soft_fd:.4} (analytic {soft_an:.4}) m/s²"
    );
    // Hard: a 1.118 m step in one step = 111.8 m/s² effective.
    assert!((hard_fd - 1.118_033_988_749_895 / (dt * dt)).abs() < 1e-6);
    assert!(soft_fd <= 0.2 * hard_fd);
    // Blended analytic peak: 10/√3 · 1.118 / 16 = 0.4034 m/s²; the discrete one agrees.
    assert!((soft_an - 5.773_502_691_896_258 * 1.118_033_988_749_895 / 16.0).abs() < 1e-3);
    assert!((soft_fd - soft_an).abs() < 0.02 * soft_an);

    let (hard_fd, hard_an) = peaks(&dp_to_assemble(Some(0.0)), dt);
    let (soft_fd, soft_an) = peaks(&dp_to_assemble(Some(5.0)), dt);
    eprintln!(
        "dp→assemble: hard fd {hard_fd:.4} (analytic {hard_an:.4}), blended fd {soft_fd:.4} (analytic {soft_an:.4}) m/s²"
    );
    assert!(soft_fd <= 0.2 * hard_fd, "{soft_fd} vs {hard_fd}");
}

#[test]
fn blended_assemble_does_not_overshoot_the_berth() {
    let refs = dp_to_assemble(Some(5.0));
    // Berth (−2.1, 0); stand-off (−5.1, 0): the first phase must not pass x = −5.1.
    for r in &refs {
        assert!(r.reference.eta.x <= -5.1 + 1e-9, "{}", r.reference.eta.x);
    }
    // Continuity of the emitted reference across the switch (no step larger than v·dt + margin).
    for w in refs.windows(2) {
        let d = (w[1].reference.eta - w[0].reference.eta).norm();
        assert!(d < 0.05, "jump {d}");
    }
}

#[test]
fn blend_override_makes_every_switch_hard() {
    let mut s = Supervisor::new(
        shipped(),
        SupervisorConfig {
            default_blend_s: 2.0,
            blend_override_s: Some(0.0),
            start: StartIn::Dp,
        },
    )
    .unwrap();
    let mut w = World::new(Vec3::zeros());
    w.run(&mut s, 1.0);
    let jump = ManoeuvreCommand {
        manoeuvre: "dp".into(),
        target: None,
        offset: Some([1.0, 0.0, 0.0]),
    };
    let sp = w.step(&mut s, &[jump]).unwrap();
    assert!(!sp.blending);
    assert_eq!(sp.reference.eta, Vec3::new(1.0, 0.0, 0.0));
    let bad = SupervisorConfig {
        default_blend_s: 2.0,
        blend_override_s: Some(f64::NAN),
        start: StartIn::Off,
    };
    assert!(Supervisor::new(shipped(), bad).is_err());
}

#[test]
fn dot_snapshot() {
    insta::assert_snapshot!(transition_table_dot());
}

#[path = "common/counting.rs"]
mod counting;

#[global_allocator]
static ALLOC: counting::Counting = counting::Counting;

#[test]
fn steady_state_steps_do_not_allocate() {
    let mut w = World::new(Vec3::new(-8.0, 1.0, 0.0));
    w.events.reserve(16);
    let mut s = sup(shipped(), StartIn::Off);
    let measure = |w: &mut World, s: &mut Supervisor, what: &str| {
        let before = counting::count();
        for _ in 0..200 {
            w.step(s, &[]).unwrap();
        }
        assert_eq!(
            counting::count() - before,
            0,
            "allocations in steady {what}"
        );
    };
    measure(&mut w, &mut s, "off");
    // A switch does allocate (event and log strings): the counter is live.
    let before = counting::count();
    w.step(&mut s, &[cmd("dp")]).unwrap();
    assert!(counting::count() > before);
    measure(&mut w, &mut s, "dp (blending, then holding)");
    w.step(&mut s, &[cmd_to("assemble", "c")]).unwrap();
    assert_eq!(s.active(), "assemble");
    measure(&mut w, &mut s, "assemble");
}

/// Not a test of speed (no timed assertion): prints ns per steady-state step. Run with
/// `cargo test --release --test supervisor step_cost -- --ignored --nocapture`.
#[test]
#[ignore]
fn step_cost() {
    let mut w = World::new(Vec3::new(-8.0, 1.0, 0.0));
    let mut s = sup(shipped(), StartIn::Dp);
    w.run(&mut s, 1.0);
    w.step(&mut s, &[cmd_to("assemble", "c")]).unwrap();
    let n = 200_000;
    let t0 = std::time::Instant::now();
    for _ in 0..n {
        w.step(&mut s, &[]).unwrap();
    }
    let dt = t0.elapsed();
    eprintln!(
        "{:.1} ns per step (assemble, incl. test world)",
        dt.as_nanos() as f64 / n as f64
    );
}
