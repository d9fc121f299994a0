//! Manoeuvre durations against their contracts (`flotilla campaign`, `campaign.json`'s
//! `contracts`; docs/model-checking.md, "Timed check").
//!
//! Every stint of a manoeuvre in a run — from the switch into it to the switch out of it —
//! is a [`ManoeuvreRun`]: completed (the switch out was its termination), ended otherwise
//! (a command, an invariant violation) or still running at the end. [`contract_reports`]
//! gives, per manoeuvre with a declared contract, the distribution of the completed
//! durations (min, p50, p95, p99.9, max), how many stints left the contract (completed
//! before `min_s` or after `max_s`, or were still running past `max_s`: the onboard monitor
//! raised `ContractExceeded` for those), and the margins the runs leave on each side.

use serde::{Deserialize, Serialize};

use crate::manoeuvre::ManoeuvreLibrary;
use crate::sim::runner::ModuleSwitch;
use crate::types::SwitchCause;

/// One stint of a manoeuvre in a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManoeuvreRun {
    /// Module.
    pub module: String,
    /// Manoeuvre (spec name).
    pub manoeuvre: String,
    /// Start (s).
    pub start_s: f64,
    /// How long it ran (s): to its switch out, or to the end of the run.
    pub duration_s: f64,
    /// It ended by completing (its termination condition held).
    pub completed: bool,
    /// Still running at the end of the run.
    pub open: bool,
}

/// The stints of every manoeuvre named in `of` in a run's switch log (`end_s`: the run's
/// end, closing the stints still running).
pub fn manoeuvre_runs(switches: &[ModuleSwitch], end_s: f64, of: &[String]) -> Vec<ManoeuvreRun> {
    let mut out: Vec<ManoeuvreRun> = vec![];
    let mut open: Vec<(String, String, f64)> = vec![]; // (module, manoeuvre, start)
    for s in switches {
        let sw = &s.switch;
        if let Some(k) = open
            .iter()
            .position(|(m, x, _)| *m == s.module && *x == sw.from)
        {
            let (module, manoeuvre, start) = open.remove(k);
            out.push(ManoeuvreRun {
                module,
                manoeuvre,
                start_s: start,
                duration_s: sw.t_s - start,
                completed: matches!(sw.cause, SwitchCause::Completed),
                open: false,
            });
        }
        if of.contains(&sw.to) {
            open.push((s.module.clone(), sw.to.clone(), sw.t_s));
        }
    }
    for (module, manoeuvre, start) in open {
        out.push(ManoeuvreRun {
            module,
            manoeuvre,
            start_s: start,
            duration_s: end_s - start,
            completed: false,
            open: true,
        });
    }
    out
}

/// Distribution of durations (nearest rank; all null for an empty sample).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Durations {
    /// Sample size.
    pub n: usize,
    /// Smallest (s).
    pub min: Option<f64>,
    /// Median (s).
    pub p50: Option<f64>,
    /// 95th percentile (s).
    pub p95: Option<f64>,
    /// 99.9th percentile (s).
    pub p999: Option<f64>,
    /// Largest (s).
    pub max: Option<f64>,
}

impl Durations {
    /// Of the finite values.
    pub fn of(vals: impl Iterator<Item = f64>) -> Self {
        let mut v: Vec<f64> = vals.filter(|x| x.is_finite()).collect();
        v.sort_by(f64::total_cmp);
        let rank = |p: f64| {
            (!v.is_empty()).then(|| {
                let k = ((p * v.len() as f64).ceil() as usize).clamp(1, v.len());
                v[k - 1]
            })
        };
        Durations {
            n: v.len(),
            min: v.first().copied(),
            p50: rank(0.5),
            p95: rank(0.95),
            p999: rank(0.999),
            max: v.last().copied(),
        }
    }
}

/// One manoeuvre's durations against its declared contract.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContractReport {
    /// Manoeuvre.
    pub manoeuvre: String,
    /// Declared `min_s`.
    pub min_s: f64,
    /// Declared `max_s`.
    pub max_s: f64,
    /// Durations of the stints that completed.
    pub completed: Durations,
    /// Stints that ended otherwise (a command, an invariant violation) before `max_s`.
    pub ended_early: usize,
    /// Stints that left the contract: completed before `min_s` or after `max_s`, or still
    /// running past `max_s` (at the end of the run, or when something else ended them).
    pub left_contract: usize,
    /// `min` of the completed durations − `min_s` (s): negative when some run completed
    /// too early.
    pub margin_below_s: Option<f64>,
    /// `max_s` − `max` of the completed durations (s): negative when some run took longer.
    pub margin_above_s: Option<f64>,
    /// The runs support the contract: no stint left it (and some completed).
    pub supported: bool,
}

/// The manoeuvres of a scenario's library that declare a contract (none if it fails to
/// load: the run reports that error itself).
pub fn contracted(loaded: &crate::sim::LoadedScenario) -> Vec<String> {
    library_of(loaded)
        .map(|l| {
            l.specs()
                .iter()
                .filter(|c| c.spec.contract.is_some())
                .map(|c| c.spec.name.clone())
                .collect()
        })
        .unwrap_or_default()
}

fn library_of(loaded: &crate::sim::LoadedScenario) -> Option<ManoeuvreLibrary> {
    let base = loaded
        .origin
        .parent()
        .unwrap_or(std::path::Path::new("."))
        .to_path_buf();
    crate::sim::library::manoeuvres(&loaded.scenario.manoeuvres, &base).ok()
}

/// [`contract_reports`] for a campaign's plan (its base scenario's library).
pub fn reports_for(plan: &super::Plan, runs: &[ManoeuvreRun]) -> Vec<ContractReport> {
    match plan.scenario_for(0).ok().as_ref().and_then(library_of) {
        Some(l) => contract_reports(&l, runs),
        None => vec![],
    }
}

/// Per manoeuvre of `library` with a contract that ran at least once: its stints in `runs`
/// against it.
pub fn contract_reports(library: &ManoeuvreLibrary, runs: &[ManoeuvreRun]) -> Vec<ContractReport> {
    let mut out = vec![];
    for c in library.specs() {
        let Some(k) = &c.spec.contract else { continue };
        let mine: Vec<&ManoeuvreRun> = runs.iter().filter(|r| r.manoeuvre == c.spec.name).collect();
        // a manoeuvre the campaign never ran says nothing about its contract (e.g. assemble
        // in a campaign of automata/spread): not reported, rather than "NOT supported"
        if mine.is_empty() {
            continue;
        }
        let done: Vec<f64> = mine
            .iter()
            .filter(|r| r.completed)
            .map(|r| r.duration_s)
            .collect();
        let completed = Durations::of(done.iter().copied());
        let left = mine
            .iter()
            .filter(|r| {
                if r.completed {
                    r.duration_s < k.min_s || r.duration_s > k.max_s
                } else {
                    r.duration_s >= k.max_s
                }
            })
            .count();
        let ended_early = mine
            .iter()
            .filter(|r| !r.completed && !r.open && r.duration_s < k.max_s)
            .count();
        out.push(ContractReport {
            manoeuvre: c.spec.name.clone(),
            min_s: k.min_s,
            max_s: k.max_s,
            margin_below_s: completed.min.map(|m| m - k.min_s),
            margin_above_s: completed.max.map(|m| k.max_s - m),
            supported: left == 0 && completed.n > 0,
            completed,
            ended_early,
            left_contract: left,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::supervisor::SwitchRecord;

    fn sw(t: f64, from: &str, to: &str, cause: SwitchCause) -> ModuleSwitch {
        ModuleSwitch {
            module: "m1".into(),
            switch: SwitchRecord {
                t_s: t,
                from: from.into(),
                to: to.into(),
                cause,
            },
        }
    }

    #[test]
    fn stints_and_their_ends() {
        let of = vec!["assemble".to_string()];
        let log = [
            sw(0.0, "off", "dp", SwitchCause::Command),
            sw(10.0, "dp", "assemble", SwitchCause::Command),
            sw(140.0, "assemble", "coordinated_dp", SwitchCause::Completed),
            sw(150.0, "coordinated_dp", "assemble", SwitchCause::Command),
            sw(
                160.0,
                "assemble",
                "dp",
                SwitchCause::InvariantViolated("x".into()),
            ),
            sw(170.0, "dp", "assemble", SwitchCause::Command),
        ];
        let r = manoeuvre_runs(&log, 400.0, &of);
        assert_eq!(r.len(), 3);
        assert!(r[0].completed && (r[0].duration_s - 130.0).abs() < 1e-9);
        assert!(!r[1].completed && !r[1].open);
        assert!(r[2].open && (r[2].duration_s - 230.0).abs() < 1e-9);
        let d = Durations::of([3.0, 1.0, 2.0].into_iter());
        assert_eq!((d.min, d.p50, d.max), (Some(1.0), Some(2.0), Some(3.0)));
    }
}
