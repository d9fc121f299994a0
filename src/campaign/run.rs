//! The runs: one run's figures ([`run_one`], [`RunRecord`]) and a shard's on a thread pool
//! ([`run_plan`]).

use super::{CampaignError, Plan, PlanSpec, RunId, Shard, contracts};

use crate::sim::{RunOutput, Scenario, Simulation};
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicUsize, Ordering};

/// The figures of one run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunRecord {
    /// Which run.
    pub id: RunId,
    /// The run's error, if it failed to run (diverged, refused).
    pub error: Option<String>,
    /// Every protocol module that still has power ended in a home state of its automaton
    /// (docked or at home); true without a protocol. A module that lost power (`PowerLoss`)
    /// keeps the state it stopped in and is left out.
    pub ended_home: bool,
    /// Every protocol module that still has power ended in a success state
    /// ([`PlanSpec::success_states`]; `docked` in older files).
    #[serde(alias = "docked")]
    pub success: bool,
    /// Time the last module entered a success state for the last time (s), if `success`
    /// (`docking_time_s` in older files).
    #[serde(alias = "docking_time_s")]
    pub time_to_success_s: Option<f64>,
    /// Smallest hull clearance (centre distance − vessel length) over the run (m); protocol
    /// scenarios only.
    pub min_clearance_m: Option<f64>,
    /// Peak horizontal error |(e_surge, e_sway)| over the log rows from `errors_from_s`, worst
    /// module (m); a module that lost power counts until then.
    pub peak_pos_error_m: Option<f64>,
    /// Peak |yaw error| over the same rows, worst module (deg).
    pub peak_yaw_error_deg: Option<f64>,
    /// Peak horizontal force applied, worst module (N).
    pub peak_force_n: Option<f64>,
    /// Σ|ΔF| over every thruster and step, summed over modules (N); 0 without thrusters.
    pub thrust_travel_n: Option<f64>,
    /// Final protocol state of every module that runs one (`module:state`).
    pub protocol_states: Vec<String>,
    /// Modules that lost power during the run (`PowerLoss` events), in fleet order.
    #[serde(default)]
    pub powered_off: Vec<String>,
    /// Steps simulated.
    pub steps: u64,
    /// Every stint of a manoeuvre that declares a duration contract ([`contracts`]).
    #[serde(default)]
    pub manoeuvres: Vec<contracts::ManoeuvreRun>,
}

impl RunRecord {
    /// A run counts as failed if it errored, did not end home, or collided.
    pub fn failed(&self) -> bool {
        self.error.is_some() || !self.ended_home || self.collided()
    }

    /// Hull clearance went below zero.
    pub fn collided(&self) -> bool {
        self.min_clearance_m.is_some_and(|c| c < 0.0)
    }
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// Run run `k` of the plan.
pub fn run_one(plan: &Plan, k: u64) -> RunRecord {
    let mut rec = RunRecord::empty(plan.id(k));
    let loaded = match plan.scenario_for(k) {
        Ok(l) => l,
        Err(e) => {
            rec.error = Some(e.to_string());
            return rec;
        }
    };
    let length = loaded.vessel.length_m;
    let lost = PowerLosses::of(&loaded.scenario);
    let contracted = contracts::contracted(&loaded);
    let sim = match Simulation::new(loaded).and_then(|s| s.with_threads(1)) {
        Ok(s) => s,
        Err(e) => {
            rec.error = Some(e.to_string());
            return rec;
        }
    };
    let homes = home_states(&sim);
    let out = match sim.run(|_| {}) {
        Ok(o) => o,
        Err(e) => {
            rec.error = Some(e.to_string());
            return rec;
        }
    };
    rec.steps = out.summary.steps;
    rec.manoeuvres = contracts::manoeuvre_runs(&out.switches, out.summary.duration_s, &contracted);
    record_protocol_outcome(&mut rec, plan, &out, &homes, &lost);
    record_figures(&mut rec, plan, &out, &lost, length);
    rec
}

impl RunRecord {
    /// Run `id`'s record before it ran: no error, no figure.
    fn empty(id: RunId) -> Self {
        Self {
            id,
            error: None,
            ended_home: false,
            success: false,
            time_to_success_s: None,
            min_clearance_m: None,
            peak_pos_error_m: None,
            peak_yaw_error_deg: None,
            peak_force_n: None,
            thrust_travel_n: None,
            protocol_states: Vec::new(),
            powered_off: Vec::new(),
            steps: 0,
            manoeuvres: Vec::new(),
        }
    }
}

/// The scenario's power losses that fire within the run: (module, `None` for every module;
/// when).
struct PowerLosses(Vec<(Option<String>, f64)>);

impl PowerLosses {
    fn of(sc: &Scenario) -> Self {
        Self(
            sc.events
                .iter()
                .filter(|e| {
                    matches!(e.action, crate::sim::scenario::EventAction::PowerLoss)
                        && e.at_s < sc.duration_s.get()
                })
                .map(|e| (e.module.clone(), e.at_s))
                .collect(),
        )
    }

    /// When `name` lost power, if it did.
    fn off_at(&self, name: &str) -> Option<f64> {
        self.0
            .iter()
            .filter(|(m, _)| m.as_deref().is_none_or(|m| m == name))
            .map(|(_, t)| *t)
            .fold(None, |a: Option<f64>, t| Some(a.map_or(t, |a| a.min(t))))
    }
}

/// Per module: the home-state names of its automaton, if it runs a protocol.
fn home_states(sim: &Simulation) -> Vec<Option<Vec<String>>> {
    (0..sim.module_count())
        .map(|i| {
            let p = sim.stack(i)?.protocol()?;
            let a = p
                .system()
                .automata
                .iter()
                .find(|a| a.name == p.automaton_name())?;
            Some(
                a.states
                    .iter()
                    .zip(&a.home_states)
                    .filter(|(_, h)| **h)
                    .map(|(s, _)| s.clone())
                    .collect(),
            )
        })
        .collect()
}

/// The protocol's outcome: modules powered off, final states, ended home, success and the
/// time to it.
fn record_protocol_outcome(
    rec: &mut RunRecord,
    plan: &Plan,
    out: &RunOutput,
    homes: &[Option<Vec<String>>],
    lost: &PowerLosses,
) {
    let s = &out.summary;
    let mut home = true;
    let mut docked = true;
    let mut any_protocol = false;
    let mut any_powered = false;
    for (m, h) in s.modules.iter().zip(homes) {
        let powered = lost.off_at(&m.id).is_none();
        if !powered {
            rec.powered_off.push(m.id.clone());
        }
        if let (Some(h), Some(state)) = (h, &m.protocol_state) {
            any_protocol = true;
            rec.protocol_states.push(format!("{}:{state}", m.id));
            if powered {
                any_powered = true;
                home &= h.contains(state);
                docked &= plan.spec.success_states.contains(state);
            }
        }
    }
    rec.ended_home = home;
    rec.success = !plan.spec.success_states.is_empty() && any_protocol && any_powered && docked;
    if rec.success {
        rec.time_to_success_s = out
            .protocol_trace
            .iter()
            .filter(|e| {
                matches!(&e.event, crate::protocol::trace::TraceEvent::Transition { to, from, .. }
                    if plan.spec.success_states.contains(to) && from != to)
            })
            .map(|e| e.t_s)
            .fold(None, |a: Option<f64>, t| Some(a.map_or(t, |a| a.max(t))));
    }
}

/// The run's figures: clearance (hulls of `length`), peak errors, peak force, thrust travel.
fn record_figures(
    rec: &mut RunRecord,
    plan: &Plan,
    out: &RunOutput,
    lost: &PowerLosses,
    length: f64,
) {
    let s = &out.summary;
    rec.min_clearance_m = s.min_separation_m.and_then(|d| finite(d - length));
    // a module's rows count until it lost power (a drifting dead hull is not a control error)
    let until: Vec<f64> = out
        .log
        .modules
        .iter()
        .map(|m| lost.off_at(m).unwrap_or(f64::INFINITY))
        .collect();
    let (mut pos, mut yaw) = (None::<f64>, None::<f64>);
    for r in out.log.rows.iter().filter(|r| {
        r.t >= plan.spec.errors_from_s && until.get(r.module as usize).is_none_or(|&t| r.t < t)
    }) {
        let p = r.err.x.hypot(r.err.y);
        let y = r.err.z.abs().to_degrees();
        pos = Some(pos.map_or(p, |a| a.max(p)));
        yaw = Some(yaw.map_or(y, |a| a.max(y)));
    }
    rec.peak_pos_error_m = pos.and_then(finite);
    rec.peak_yaw_error_deg = yaw.and_then(finite);
    rec.peak_force_n = finite(s.modules.iter().map(|m| m.peak_force_n).fold(0.0, f64::max));
    rec.thrust_travel_n = finite(s.modules.iter().map(|m| m.thrust_travel_n).sum());
}

/// Run the shard's runs on `jobs` threads; `progress` is called with the number done.
pub fn run_plan(
    plan: &Plan,
    shard: Shard,
    jobs: usize,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<Vec<RunRecord>, CampaignError> {
    use rayon::prelude::*;
    if jobs == 0 {
        return Err(CampaignError::Bad("--jobs must be ≥ 1".into()));
    }
    let runs: Vec<u64> = (shard.index..plan.runs())
        .step_by(shard.count as usize)
        .collect();
    let done = AtomicUsize::new(0);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .build()
        .map_err(|e| CampaignError::Bad(format!("thread pool: {e}")))?;
    let records = pool.install(|| {
        runs.par_iter()
            .with_max_len(1)
            .map(|&k| {
                let r = run_one(plan, k);
                let n = done.fetch_add(1, Ordering::Relaxed) + 1;
                progress(n as u64);
                r
            })
            .collect()
    });
    Ok(records)
}

/// The records of one shard, as written to `shard-i-of-n.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShardFile {
    /// The plan.
    pub plan: PlanSpec,
    /// Total runs of the plan.
    pub runs: u64,
    /// Which shard.
    pub shard: Shard,
    /// Its records.
    pub records: Vec<RunRecord>,
}
