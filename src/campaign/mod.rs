//! Monte-Carlo campaigns: one scenario run over seeds × a grid of parameter values, in
//! parallel, deterministically (`flotilla campaign`, `docs/reliability.md`).
//!
//! A [`Plan`] lists the runs: for every point of the grid (the cartesian product of the
//! `--vary FIELD=v1,v2,..` lists, in the order given) every seed `first_seed + s`,
//! `s = 0..seeds`; run `k` is the k-th of that list. Each run is the scenario with the grid
//! point's values set and its `seed` replaced, so it is reproducible alone from the file, the
//! seed and the values ([`Plan::reproduce`]). [`run_plan`] runs any subset of the runs
//! (a shard: `k % n == i`) on a rayon pool; [`Report::from_records`] sorts records by run index
//! and aggregates, so the report is identical for any job count and any sharding.

pub mod contracts;
#[cfg(feature = "plots")]
pub mod plot;

use crate::sim::{LoadedScenario, Scenario, Simulation};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Most runs in one campaign (seeds × grid points).
pub const MAX_RUNS: u64 = 10_000_000;

/// A campaign failed before or while running.
#[derive(Debug, thiserror::Error)]
pub enum CampaignError {
    /// The base scenario failed to load.
    #[error(transparent)]
    Scenario(#[from] crate::sim::ScenarioError),
    /// A `--vary` is malformed or names an unsupported field.
    #[error("--vary {spec}: {why}")]
    Vary {
        /// The argument.
        spec: String,
        /// What is wrong.
        why: String,
    },
    /// A bad shard, seed count or job count.
    #[error("{0}")]
    Bad(String),
    /// Shard files do not belong together or do not cover the campaign.
    #[error("merge: {0}")]
    Merge(String),
}

/// One varied field and its values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Vary {
    /// Field path (see [`VARY_FIELDS`]).
    pub field: String,
    /// Values, in the order given.
    pub values: Vec<f64>,
}

/// The fields `--vary` can set (dotted paths into the scenario).
pub const VARY_FIELDS: &[&str] = &[
    "duration_s",
    "blend_s",
    "protocol.network.loss",
    "protocol.network.latency_s",
    "protocol.network.jitter_s",
    "protocol.network.duplication",
    "protocol.state_period_s",
    "environment.current.speed_m_per_s",
    "environment.current.direction_rad",
    "environment.wind.speed_m_per_s",
    "environment.wind.from_rad",
    "sensors.pos_sigma_m",
    "sensors.yaw_sigma_rad",
    "controller.model_error.mass_scale",
    "controller.model_error.damping_scale",
    "waves.hs_m",
    "waves.tp_s",
];

/// Parse `FIELD=v1,v2,..`.
pub fn parse_vary(spec: &str) -> Result<Vary, CampaignError> {
    let bad = |why: String| CampaignError::Vary {
        spec: spec.to_string(),
        why,
    };
    let (field, vals) = spec
        .split_once('=')
        .ok_or_else(|| bad("expected FIELD=v1,v2,..".into()))?;
    if !VARY_FIELDS.contains(&field) {
        return Err(bad(format!(
            "unsupported field '{field}'; supported: {}",
            VARY_FIELDS.join(", ")
        )));
    }
    let mut values = Vec::new();
    for v in vals.split(',') {
        let x: f64 = v
            .trim()
            .parse()
            .map_err(|_| bad(format!("'{v}' is not a number")))?;
        if !x.is_finite() {
            return Err(bad(format!("'{v}' is not finite")));
        }
        values.push(x);
    }
    if values.is_empty() || values.len() > 10_000 {
        return Err(bad("give 1..=10000 values".into()));
    }
    Ok(Vary {
        field: field.to_string(),
        values,
    })
}

fn set_field(s: &mut Scenario, field: &str, v: f64) -> Result<(), String> {
    let no = |what: &str| Err(format!("{field}: the scenario has no {what} section"));
    // a duration is refused here, as the parser refuses it in a file
    let positive = || {
        crate::units::PositiveSeconds::new(v).map_err(|e| {
            e.to_string()
                .replacen(crate::units::MESSAGE_PREFIX, &format!("{field} = "), 1)
        })
    };
    match field {
        "duration_s" => s.duration_s = positive()?,
        "blend_s" => s.blend_s = Some(v),
        "protocol.network.loss"
        | "protocol.network.latency_s"
        | "protocol.network.jitter_s"
        | "protocol.network.duplication"
        | "protocol.state_period_s" => {
            let Some(p) = &mut s.protocol else {
                return no("protocol");
            };
            let l = &mut p.network.default;
            match field {
                "protocol.network.loss" => l.loss = v,
                "protocol.network.latency_s" => l.latency_s = v,
                "protocol.network.jitter_s" => l.jitter_s = v,
                "protocol.network.duplication" => l.duplication = v,
                _ => p.state_period_s = positive()?,
            }
        }
        "environment.current.speed_m_per_s" => s.environment.current.speed_m_per_s = v,
        "environment.current.direction_rad" => s.environment.current.direction_rad = v,
        "environment.wind.speed_m_per_s" => s.environment.wind.speed_m_per_s = v,
        "environment.wind.from_rad" => s.environment.wind.from_rad = v,
        "sensors.pos_sigma_m" => s.sensors.pos_sigma_m = v,
        "sensors.yaw_sigma_rad" => s.sensors.yaw_sigma_rad = v,
        "controller.model_error.mass_scale" => s.controller.model_error.mass_scale = v,
        "controller.model_error.damping_scale" => s.controller.model_error.damping_scale = v,
        "waves.hs_m" | "waves.tp_s" => {
            let Some(w) = &mut s.waves else {
                return no("waves");
            };
            if field == "waves.hs_m" {
                w.hs_m = v
            } else {
                w.tp_s = positive()?
            }
        }
        _ => return Err(format!("unsupported field '{field}'")),
    }
    Ok(())
}

/// What a campaign runs (everything that determines its report).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanSpec {
    /// Scenario file as given.
    pub scenario_file: String,
    /// Scenario name.
    pub scenario: String,
    /// Seeds per grid point.
    pub seeds: u64,
    /// First seed (the scenario's own by default).
    pub first_seed: u64,
    /// The grid.
    pub vary: Vec<Vary>,
    /// Peak errors are taken over the log rows from this time on (s).
    pub errors_from_s: f64,
    /// The protocol states that count as success (`--success-state`; `--docked-state` is the
    /// old name): a run succeeds when every protocol module with power ends in one of them.
    /// Empty: no success figure.
    pub success_states: Vec<String>,
    /// A content fingerprint of the scenario file (FNV-1a 64, hex): `campaign merge` refuses
    /// shards whose scenario has changed since (it detects a changed file, it is no
    /// signature).
    #[serde(default)]
    pub scenario_fingerprint: String,
}

/// The FNV-1a 64 fingerprint of `bytes`, as hex.
pub fn fingerprint(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// A campaign ready to run.
#[derive(Clone, Debug)]
pub struct Plan {
    /// The spec.
    pub spec: PlanSpec,
    base: LoadedScenario,
    points: u64,
}

/// One run's identity.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunId {
    /// Run index in the plan.
    pub run: u64,
    /// Seed.
    pub seed: u64,
    /// Grid values, one per `vary` entry.
    pub values: Vec<f64>,
}

impl Plan {
    /// A plan over `base` (loaded from `file`).
    pub fn new(
        base: LoadedScenario,
        file: &Path,
        seeds: u64,
        first_seed: Option<u64>,
        vary: Vec<Vary>,
        errors_from_s: f64,
        success_states: &[String],
    ) -> Result<Self, CampaignError> {
        if seeds == 0 {
            return Err(CampaignError::Bad("--seeds must be ≥ 1".into()));
        }
        let first = first_seed.unwrap_or(base.scenario.seed);
        // seeds are first, first + 1, ..: refuse a range that would wrap past u64::MAX
        if first.checked_add(seeds - 1).is_none() {
            return Err(CampaignError::Bad(format!(
                "--first-seed {first} with --seeds {seeds} runs past the largest seed {}",
                u64::MAX
            )));
        }
        // every success state must be a state of one of the scenario's automata (a typo
        // would count every run as unsuccessful)
        if !success_states.is_empty() {
            let known = protocol_states(&base)?;
            for st in success_states {
                if !known.contains(st) {
                    return Err(CampaignError::Bad(format!(
                        "--success-state {st}: no automaton of the scenario has this state ({})",
                        if known.is_empty() {
                            "the scenario runs no protocol".to_string()
                        } else {
                            format!("states: {}", known.join(", "))
                        }
                    )));
                }
            }
        }
        if !(errors_from_s.is_finite() && errors_from_s >= 0.0) {
            return Err(CampaignError::Bad(format!(
                "--errors-from {errors_from_s} must be ≥ 0"
            )));
        }
        let mut points: u64 = 1;
        for v in &vary {
            points = points.saturating_mul(v.values.len() as u64);
        }
        if points.saturating_mul(seeds) > MAX_RUNS {
            return Err(CampaignError::Bad(format!(
                "{points} grid points × {seeds} seeds is more than {MAX_RUNS} runs"
            )));
        }
        let plan = Self {
            spec: PlanSpec {
                scenario_file: file.display().to_string(),
                scenario: base.scenario.name.clone(),
                seeds,
                first_seed: first,
                vary,
                errors_from_s,
                success_states: success_states.to_vec(),
                scenario_fingerprint: std::fs::read(file)
                    .map(|b| fingerprint(&b))
                    .unwrap_or_default(),
            },
            base,
            points,
        };
        // every grid point must give a valid scenario: fail before running anything
        for p in 0..points {
            plan.scenario_for(p * seeds)?;
        }
        Ok(plan)
    }

    /// Number of runs.
    pub fn runs(&self) -> u64 {
        self.points * self.spec.seeds
    }

    /// Seed and grid values of run `k`.
    pub fn id(&self, k: u64) -> RunId {
        let mut point = k / self.spec.seeds;
        let s = k % self.spec.seeds;
        // last vary entry varies fastest
        let mut values = vec![0.0; self.spec.vary.len()];
        for (i, v) in self.spec.vary.iter().enumerate().rev() {
            let n = v.values.len() as u64;
            values[i] = v.values[(point % n) as usize];
            point /= n;
        }
        RunId {
            run: k,
            seed: self.spec.first_seed.wrapping_add(s),
            values,
        }
    }

    /// The scenario of run `k`, checked.
    pub fn scenario_for(&self, k: u64) -> Result<LoadedScenario, CampaignError> {
        let id = self.id(k);
        let mut s = self.base.scenario.clone();
        s.seed = id.seed;
        for (v, x) in self.spec.vary.iter().zip(&id.values) {
            set_field(&mut s, &v.field, *x).map_err(|why| CampaignError::Vary {
                spec: format!("{}={x}", v.field),
                why,
            })?;
        }
        Ok(LoadedScenario::from_scenario(s, &self.base.origin)?)
    }

    /// A command that runs run `k` alone.
    pub fn reproduce(&self, id: &RunId) -> String {
        let mut c = format!(
            "flotilla campaign {} --seeds 1 --first-seed {}",
            self.spec.scenario_file, id.seed
        );
        for (v, x) in self.spec.vary.iter().zip(&id.values) {
            c.push_str(&format!(" --vary {}={x}", v.field));
        }
        if self.spec.errors_from_s != 0.0 {
            c.push_str(&format!(" --errors-from {}", self.spec.errors_from_s));
        }
        c
    }
}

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
    let id = plan.id(k);
    let mut rec = RunRecord {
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
    };
    let loaded = match plan.scenario_for(k) {
        Ok(l) => l,
        Err(e) => {
            rec.error = Some(e.to_string());
            return rec;
        }
    };
    let length = loaded.vessel.length_m;
    // modules whose PowerLoss fires within the run (`None`: an event for every module)
    let sc = &loaded.scenario;
    let lost: Vec<(Option<String>, f64)> = sc
        .events
        .iter()
        .filter(|e| {
            matches!(e.action, crate::sim::scenario::EventAction::PowerLoss)
                && e.at_s < sc.duration_s.get()
        })
        .map(|e| (e.module.clone(), e.at_s))
        .collect();
    // when `name` lost power, if it did
    let off_at = |name: &str| {
        lost.iter()
            .filter(|(m, _)| m.as_deref().is_none_or(|m| m == name))
            .map(|(_, t)| *t)
            .fold(None, |a: Option<f64>, t| Some(a.map_or(t, |a| a.min(t))))
    };
    let off = |name: &str| off_at(name).is_some();
    let contracted = contracts::contracted(&loaded);
    let sim = match Simulation::new(loaded).and_then(|s| s.with_threads(1)) {
        Ok(s) => s,
        Err(e) => {
            rec.error = Some(e.to_string());
            return rec;
        }
    };
    // per module: (home-state names, has protocol)
    let homes: Vec<Option<Vec<String>>> = (0..sim.module_count())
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
        .collect();
    let out = match sim.run(|_| {}) {
        Ok(o) => o,
        Err(e) => {
            rec.error = Some(e.to_string());
            return rec;
        }
    };
    let s = &out.summary;
    rec.steps = s.steps;
    rec.manoeuvres = contracts::manoeuvre_runs(&out.switches, s.duration_s, &contracted);
    let mut home = true;
    let mut docked = true;
    let mut any_protocol = false;
    let mut any_powered = false;
    for (m, h) in s.modules.iter().zip(&homes) {
        let powered = !off(&m.id);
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
    rec.min_clearance_m = s.min_separation_m.and_then(|d| finite(d - length));
    // a module's rows count until it lost power (a drifting dead hull is not a control error)
    let until: Vec<f64> = out
        .log
        .modules
        .iter()
        .map(|m| off_at(m).unwrap_or(f64::INFINITY))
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
    rec
}

/// Which runs a shard does: `k % count == index`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// This shard (0-based).
    pub index: u64,
    /// Number of shards.
    pub count: u64,
}

impl Shard {
    /// The whole campaign.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Parse `i/n` (0 ≤ i < n).
    pub fn parse(s: &str) -> Result<Self, CampaignError> {
        let bad = || CampaignError::Bad(format!("--shard {s}: expected i/n with 0 ≤ i < n"));
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count): (u64, u64) = (
            i.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Self { index, count })
    }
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

/// p50/p95/max (nearest-rank) of a sample; all null for an empty one.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stats {
    /// Sample size.
    pub n: usize,
    /// Median.
    pub p50: Option<f64>,
    /// 95th percentile.
    pub p95: Option<f64>,
    /// Largest.
    pub max: Option<f64>,
    /// Mean.
    pub mean: Option<f64>,
}

impl Stats {
    /// Of the finite values.
    pub fn of(vals: impl Iterator<Item = f64>) -> Self {
        let mut v: Vec<f64> = vals.filter(|x| x.is_finite()).collect();
        v.sort_by(f64::total_cmp);
        let rank = |p: f64| {
            if v.is_empty() {
                None
            } else {
                let k = ((p * v.len() as f64).ceil() as usize).clamp(1, v.len());
                Some(v[k - 1])
            }
        };
        let mean = (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
        Self {
            n: v.len(),
            p50: rank(0.5),
            p95: rank(0.95),
            max: v.last().copied(),
            mean: mean.filter(|m| m.is_finite()),
        }
    }
}

/// Aggregates of a set of runs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Aggregate {
    /// Runs.
    pub runs: usize,
    /// Runs that errored (diverged, refused).
    pub errors: usize,
    /// Fraction of runs that ended home (docked or at home) without collision or error.
    pub success_rate: f64,
    /// Fraction of runs that ended in the success states (`docked_fraction` in older files).
    #[serde(alias = "docked_fraction")]
    pub success_state_fraction: f64,
    /// Runs with hull clearance < 0.
    pub collisions: usize,
    /// Smallest hull clearance over all runs (m).
    pub min_clearance_m: Option<f64>,
    /// Time to success of the successful runs (s) (`docking_time_s` in older files).
    #[serde(alias = "docking_time_s")]
    pub time_to_success_s: Stats,
    /// Peak position error (m).
    pub peak_pos_error_m: Stats,
    /// Peak yaw error (deg).
    pub peak_yaw_error_deg: Stats,
    /// Peak force (N).
    pub peak_force_n: Stats,
    /// Thrust travel (N).
    pub thrust_travel_n: Stats,
}

impl Aggregate {
    fn of(recs: &[&RunRecord]) -> Self {
        let n = recs.len();
        let frac = |k: usize| if n == 0 { 0.0 } else { k as f64 / n as f64 };
        Self {
            runs: n,
            errors: recs.iter().filter(|r| r.error.is_some()).count(),
            success_rate: frac(recs.iter().filter(|r| !r.failed()).count()),
            success_state_fraction: frac(recs.iter().filter(|r| r.success).count()),
            collisions: recs.iter().filter(|r| r.collided()).count(),
            min_clearance_m: recs
                .iter()
                .filter_map(|r| r.min_clearance_m)
                .fold(None, |a: Option<f64>, c| Some(a.map_or(c, |a| a.min(c)))),
            time_to_success_s: Stats::of(recs.iter().filter_map(|r| r.time_to_success_s)),
            peak_pos_error_m: Stats::of(recs.iter().filter_map(|r| r.peak_pos_error_m)),
            peak_yaw_error_deg: Stats::of(recs.iter().filter_map(|r| r.peak_yaw_error_deg)),
            peak_force_n: Stats::of(recs.iter().filter_map(|r| r.peak_force_n)),
            thrust_travel_n: Stats::of(recs.iter().filter_map(|r| r.thrust_travel_n)),
        }
    }
}

/// Aggregates of one grid point.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointReport {
    /// Grid values, one per `vary` entry.
    pub values: Vec<f64>,
    /// Its aggregates.
    #[serde(flatten)]
    pub aggregate: Aggregate,
}

/// A failed run and how to reproduce it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Failure {
    /// Run, seed and grid values.
    pub id: RunId,
    /// Why it counts as failed.
    pub why: String,
    /// A command running it alone.
    pub reproduce: String,
}

/// Most failures listed in the report (all are in the CSV).
pub const MAX_LISTED_FAILURES: usize = 100;

/// `campaign.json`: identical for any job count and any sharding (no wall times).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Report {
    /// The plan.
    pub plan: PlanSpec,
    /// All runs.
    #[serde(flatten)]
    pub all: Aggregate,
    /// Per grid point (one entry without `--vary`).
    pub points: Vec<PointReport>,
    /// Failed runs (first [`MAX_LISTED_FAILURES`]).
    pub failures: Vec<Failure>,
    /// Number of failed runs.
    pub failure_count: usize,
    /// Each contracted manoeuvre's durations against its contract ([`contracts`]).
    #[serde(default)]
    pub contracts: Vec<contracts::ContractReport>,
}

impl Report {
    /// Aggregate the records of every run of `plan` (any order; each run exactly once).
    pub fn from_records(plan: &Plan, mut records: Vec<RunRecord>) -> Result<Self, CampaignError> {
        records.sort_by_key(|r| r.id.run);
        let n = plan.runs();
        if records.len() as u64 != n
            || records
                .iter()
                .enumerate()
                .any(|(i, r)| r.id.run != i as u64)
        {
            return Err(CampaignError::Merge(format!(
                "{} records for {n} runs (missing or duplicated shards)",
                records.len()
            )));
        }
        let all: Vec<&RunRecord> = records.iter().collect();
        let points = all
            .chunks(plan.spec.seeds as usize)
            .map(|c| PointReport {
                values: c[0].id.values.clone(),
                aggregate: Aggregate::of(c),
            })
            .collect();
        let failed: Vec<&&RunRecord> = all.iter().filter(|r| r.failed()).collect();
        let failures = failed
            .iter()
            .take(MAX_LISTED_FAILURES)
            .map(|r| Failure {
                id: r.id.clone(),
                why: r.error.clone().unwrap_or_else(|| {
                    if r.collided() {
                        format!("collision: clearance {:?} m", r.min_clearance_m)
                    } else {
                        format!(
                            "protocol did not end in a home state: {}",
                            r.protocol_states.join(" ")
                        )
                    }
                }),
                reproduce: plan.reproduce(&r.id),
            })
            .collect();
        let stints: Vec<contracts::ManoeuvreRun> = records
            .iter()
            .flat_map(|r| r.manoeuvres.iter().cloned())
            .collect();
        Ok(Self {
            plan: plan.spec.clone(),
            all: Aggregate::of(&all),
            points,
            failures,
            failure_count: failed.len(),
            contracts: contracts::reports_for(plan, &stints),
        })
    }
}

/// Check that shard files belong to `plan` and return their records. A shard's records are
/// checked too (issue 24: a tampered 10^308 was merged): each run is one of the shard's, with
/// the plan's seed and grid values, and every figure is finite and within what a run of the
/// scenario can give.
pub fn merge_shards(plan: &Plan, shards: Vec<ShardFile>) -> Result<Vec<RunRecord>, CampaignError> {
    let mut out = Vec::new();
    let steps = plan.base.steps();
    let duration = plan.base.scenario.duration_s.get();
    for s in shards {
        let which = format!("shard {}/{}", s.shard.index, s.shard.count);
        if s.plan != plan.spec || s.runs != plan.runs() {
            return Err(CampaignError::Merge(format!(
                "{which} is of another campaign"
            )));
        }
        if s.shard.count == 0 || s.shard.index >= s.shard.count {
            return Err(CampaignError::Merge(format!("{which} is not a shard")));
        }
        for r in &s.records {
            let bad =
                |what: String| CampaignError::Merge(format!("{which}, run {}: {what}", r.id.run));
            if r.id.run >= plan.runs() || r.id.run % s.shard.count != s.shard.index {
                return Err(bad("not a run of this shard".into()));
            }
            let id = plan.id(r.id.run);
            if id.seed != r.id.seed || id.values != r.id.values {
                return Err(bad("seed or grid values differ from the plan's".into()));
            }
            if r.steps > steps {
                return Err(bad(format!("{} steps, the scenario has {steps}", r.steps)));
            }
            let ranged = [
                ("time_to_success_s", r.time_to_success_s, 0.0, duration),
                ("min_clearance_m", r.min_clearance_m, -1e7, 1e7),
                ("peak_pos_error_m", r.peak_pos_error_m, 0.0, 1e7),
                ("peak_yaw_error_deg", r.peak_yaw_error_deg, 0.0, 360.0),
                ("peak_force_n", r.peak_force_n, 0.0, 1e9),
                ("thrust_travel_n", r.thrust_travel_n, 0.0, 1e15),
            ];
            for (what, v, lo, hi) in ranged {
                if let Some(v) = v
                    && !(v.is_finite() && (lo..=hi).contains(&v))
                {
                    return Err(bad(format!("{what} = {v} outside [{lo}, {hi}]")));
                }
            }
        }
        out.extend(s.records);
    }
    Ok(out)
}

/// The state names of the automata a scenario runs (sorted, deduplicated; empty without a
/// protocol).
pub fn protocol_states(base: &LoadedScenario) -> Result<Vec<String>, CampaignError> {
    let Some(p) = &base.scenario.protocol else {
        return Ok(vec![]);
    };
    let dir = base.origin.parent().unwrap_or(std::path::Path::new("."));
    let lib = crate::sim::library::manoeuvres(&base.scenario.manoeuvres, dir)
        .map_err(|e| CampaignError::Bad(e.to_string()))?;
    let names = crate::protocol::loader::ManoeuvreNames::with_library(&lib);
    let automata = crate::sim::library::automata(&p.automata, dir, &names)
        .map_err(|e| CampaignError::Bad(e.to_string()))?;
    let mut states: Vec<String> = automata.iter().flat_map(|a| a.states.clone()).collect();
    states.sort();
    states.dedup();
    Ok(states)
}

/// The CSV of one row per run (sorted by run index).
pub fn runs_csv(plan: &Plan, records: &[RunRecord]) -> String {
    let mut s = String::from("run,seed");
    for v in &plan.spec.vary {
        s.push(',');
        s.push_str(&v.field);
    }
    s.push_str(",failed,error,ended_home,success,time_to_success_s,min_clearance_m,peak_pos_error_m,peak_yaw_error_deg,peak_force_n,thrust_travel_n,protocol_states,powered_off,steps\n");
    let o = |x: Option<f64>| x.map(|v| format!("{v:.6}")).unwrap_or_default();
    let mut sorted: Vec<&RunRecord> = records.iter().collect();
    sorted.sort_by_key(|r| r.id.run);
    for r in sorted {
        s.push_str(&format!("{},{}", r.id.run, r.id.seed));
        for v in &r.id.values {
            s.push_str(&format!(",{v}"));
        }
        let err = r
            .error
            .as_deref()
            .unwrap_or("")
            .replace([',', '\n', '"'], " ");
        s.push_str(&format!(
            ",{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            r.failed(),
            err,
            r.ended_home,
            r.success,
            o(r.time_to_success_s),
            o(r.min_clearance_m),
            o(r.peak_pos_error_m),
            o(r.peak_yaw_error_deg),
            o(r.peak_force_n),
            o(r.thrust_travel_n),
            r.protocol_states.join(" "),
            r.powered_off.join(" "),
            r.steps
        ));
    }
    s
}

/// Where a campaign's outputs go by default: `out/campaign_<scenario name>`.
pub fn default_out(plan: &Plan) -> PathBuf {
    PathBuf::from("out").join(format!("campaign_{}", plan.spec.scenario))
}
