//! The report: aggregates per grid point and overall ([`Report`]), the shards merged
//! ([`merge_shards`]) and the CSV of every run ([`runs_csv`]).

use super::{CampaignError, Plan, PlanSpec, RunId, RunRecord, ShardFile, contracts};
use serde::{Deserialize, Serialize};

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
