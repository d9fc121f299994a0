//! What a campaign runs ([`Plan`]): the runs of the grid × the seeds, each reproducible alone,
//! and the shards that split them.

use super::vary::set_field;
use super::{CampaignError, MAX_RUNS, Vary, protocol_states};
use crate::sim::LoadedScenario;
use serde::{Deserialize, Serialize};
use std::path::Path;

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
    pub(super) base: LoadedScenario,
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
