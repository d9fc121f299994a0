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
//!
//! One file each: the grid (`vary.rs`: [`Vary`], [`parse_vary`]), the plan (`plan.rs`: [`Plan`],
//! [`RunId`], [`Shard`]), the runs (`run.rs`: [`run_one`], [`run_plan`], [`RunRecord`]), the
//! report (`report.rs`: [`Report`], [`merge_shards`], [`runs_csv`]), the duration contracts
//! ([`contracts`]) and the plots.

pub mod contracts;
mod plan;
#[cfg(feature = "plots")]
pub mod plot;
mod report;
mod run;
mod vary;

pub use plan::{Plan, PlanSpec, RunId, Shard, fingerprint};
pub use report::{
    Aggregate, Failure, MAX_LISTED_FAILURES, PointReport, Report, Stats, merge_shards, runs_csv,
};
pub use run::{RunRecord, ShardFile, run_one, run_plan};
pub use vary::{VARY_FIELDS, Vary, parse_vary};

use crate::sim::LoadedScenario;
use std::path::PathBuf;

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

/// Where a campaign's outputs go by default: `out/campaign_<scenario name>`.
pub fn default_out(plan: &Plan) -> PathBuf {
    PathBuf::from("out").join(format!("campaign_{}", plan.spec.scenario))
}
