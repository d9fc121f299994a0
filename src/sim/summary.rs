//! Run summary: the figures `flotilla run --json` prints. Field names are stable.
//!
//! No serialised summary holds NaN or ±inf, whatever the serialiser: every float field goes
//! through [`finite_or_null`] (an `f64` that is not finite is written as `null`, an
//! `Option<f64>` likewise), so `summary.json` and a RON dump only ever hold finite numbers or
//! `null`. A statistic with no samples (a run that never settles) is NaN in Rust and `null`
//! in the file; `real_time_factor` is +inf in Rust when no wall time was measured
//! ([`crate::sim::Simulation::finish_now`]) and `null` in the file.

use crate::math::Vec3;
use serde::Serialize;

/// Per-module figures.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModuleSummary {
    /// Module name.
    pub id: String,
    /// Time after which surge, sway (body frame) and yaw errors stay inside the settle band to
    /// the end of the run (s); `null` if they never do.
    #[serde(serialize_with = "opt_finite_or_null")]
    pub settle_time_s: Option<f64>,
    /// RMS horizontal position error after settling (m); NaN in Rust and `null` in JSON/RON
    /// if the run never settles (there is no "after settling").
    #[serde(serialize_with = "finite_or_null")]
    pub rms_pos_error_m: f64,
    /// Max horizontal position error after settling (m); NaN / `null` if never settled.
    #[serde(serialize_with = "finite_or_null")]
    pub max_pos_error_m: f64,
    /// RMS yaw error after settling (deg); NaN / `null` if never settled.
    #[serde(serialize_with = "finite_or_null")]
    pub rms_yaw_error_deg: f64,
    /// Max yaw error after settling (deg); NaN / `null` if never settled.
    #[serde(serialize_with = "finite_or_null")]
    pub max_yaw_error_deg: f64,
    /// Peak |τ| of the horizontal force actually applied over the run (N).
    #[serde(serialize_with = "finite_or_null")]
    pub peak_force_n: f64,
    /// Peak |M_z| applied (N·m).
    #[serde(serialize_with = "finite_or_null")]
    pub peak_moment_nm: f64,
    /// Peak rate of change of the applied force, max over surge and sway (N/s).
    #[serde(serialize_with = "finite_or_null")]
    pub peak_thrust_rate_n_per_s: f64,
    /// Peak thrust of any one thruster (N); 0 without thrusters.
    #[serde(serialize_with = "finite_or_null")]
    pub peak_thrust_n: f64,
    /// Σ|Δα| over every thruster and step (rad); 0 without thrusters.
    #[serde(serialize_with = "finite_or_null")]
    pub thruster_travel_rad: f64,
    /// Σ|ΔF| over every thruster and step (N); 0 without thrusters.
    #[serde(serialize_with = "finite_or_null")]
    pub thrust_travel_n: f64,
    /// Number of manoeuvre switches.
    pub manoeuvre_switches: usize,
    /// Manoeuvre active at the end.
    pub final_manoeuvre: String,
    /// Protocol automaton state at the end, if the module runs one.
    pub protocol_state: Option<String>,
    /// Commands the supervisor refused, each with the pre-condition that failed.
    pub refusals: Vec<crate::supervisor::Refusal>,
    /// Manoeuvres that ran past their duration contract (`ContractExceeded` events).
    pub contracts_exceeded: Vec<crate::supervisor::ContractRecord>,
    /// The instant the after-settling statistics (RMS/max position and yaw error) start (s):
    /// max(settle time + `metrics.stats_hold_s`, `metrics.stats_from_s`); `null` if the run
    /// never settles.
    #[serde(serialize_with = "opt_finite_or_null")]
    pub stats_from_s: Option<f64>,
    /// Which rule gave `stats_from_s`: `"settle"` (the settle instant itself, no hold),
    /// `"settle+hold"` (settle time + `metrics.stats_hold_s`) or `"metrics.stats_from_s"` (the
    /// scenario's fixed instant, later than settle + hold).
    pub stats_window: &'static str,
}

/// Where the after-settling statistics start: no earlier than `from_s`, and no earlier than
/// `hold_s` after the settle instant (the band's edge is where the error was when it last
/// entered the band, so a window from the settle instant itself starts at the band's value).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StatsWindow {
    /// Fixed earliest instant (s), ≥ 0.
    pub from_s: f64,
    /// Hold after the settle instant (s), ≥ 0.
    pub hold_s: f64,
}

/// Record one step of a formation edge (a, b) into its running figures `[peak position
/// error (m), peak yaw error (rad), last position error's x and y (m)]` (the last error's
/// length is taken once, by [`edge_figures`]): the error of the relative pose
/// η_a − η_b against δ_ab of eqs (17)–(19) rotated to the formation heading (`delta_earth`:
/// `Formation::delta_earth(δ_ab, heading)`, which the caller keeps while the heading holds).
/// Shared by the simulator and the distributed world, so both report the same figures.
#[inline]
pub(crate) fn record_edge(stats: &mut [f64; 4], eta_a: &Vec3, eta_b: &Vec3, delta_earth: &Vec3) {
    let rel = crate::math::pose_error(&crate::math::pose_error(eta_a, eta_b), delta_earth);
    stats[0] = crate::math::hypot_max(stats[0], rel.x, rel.y);
    stats[1] = stats[1].max(rel.z.abs());
    stats[2] = rel.x;
    stats[3] = rel.y;
}

/// An edge's figures from its [`record_edge`] record: peak position error (m), peak yaw error
/// (rad), last position error (m).
pub(crate) fn edge_figures(stats: &[f64; 4]) -> [f64; 3] {
    [stats[0], stats[1], stats[2].hypot(stats[3])]
}

/// Serialise a float that is not finite (a NaN statistic with no samples, an unmeasured +inf
/// rate) as `null`, anything else as itself.
pub fn finite_or_null<S: serde::Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    if v.is_finite() {
        s.serialize_some(v)
    } else {
        s.serialize_none()
    }
}

/// [`finite_or_null`] for an optional float: `None` and non-finite values are `null`.
pub fn opt_finite_or_null<S: serde::Serializer>(v: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
    match v {
        Some(x) if x.is_finite() => s.serialize_some(x),
        _ => s.serialize_none(),
    }
}

/// Whole-run figures.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// Scenario name.
    pub scenario: String,
    /// Simulated duration (s).
    #[serde(serialize_with = "finite_or_null")]
    pub duration_s: f64,
    /// Steps taken.
    pub steps: u64,
    /// Wall-clock time of the simulation loop (s).
    #[serde(serialize_with = "finite_or_null")]
    pub wall_s: f64,
    /// Simulated time / wall time; +inf in Rust and `null` in the file when no wall time was
    /// measured (`finish_now`).
    #[serde(serialize_with = "finite_or_null")]
    pub real_time_factor: f64,
    /// Modules in the fleet.
    pub module_count: usize,
    /// Per module.
    pub modules: Vec<ModuleSummary>,
    /// Per formation edge (neighbour pair), relative-pose errors |η_i − η_j − δ_ij|.
    pub edges: Vec<EdgeSummary>,
    /// Largest edge peak relative position error (m).
    #[serde(serialize_with = "finite_or_null")]
    pub peak_relative_pos_error_m: f64,
    /// Smallest centre-to-centre distance between any two modules over the run (m); only
    /// computed for protocol scenarios (small fleets).
    #[serde(serialize_with = "opt_finite_or_null")]
    pub min_separation_m: Option<f64>,
    /// Largest relative position error over the formation edges at the end of the run (m).
    #[serde(serialize_with = "finite_or_null")]
    pub final_spacing_error_m: f64,
    /// Network counters (protocol scenarios).
    pub network: Option<crate::network::NetworkStats>,
}

/// Relative-pose figures of one formation edge, from `metrics.relative_from_s` on.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EdgeSummary {
    /// First module.
    pub a: String,
    /// Second module.
    pub b: String,
    /// Peak horizontal relative position error (m).
    #[serde(serialize_with = "finite_or_null")]
    pub peak_rel_pos_error_m: f64,
    /// Peak relative yaw error (deg).
    #[serde(serialize_with = "finite_or_null")]
    pub peak_rel_yaw_error_deg: f64,
    /// Relative position error at the end of the run (m).
    #[serde(serialize_with = "finite_or_null")]
    pub final_rel_pos_error_m: f64,
}

/// Online error statistics: accumulators reset at every band violation, so at the end they hold
/// exactly the statistics after settling (O(1) memory, exact).
#[derive(Clone, Copy, Debug, Default)]
pub struct ErrorStats {
    last_violation: Option<f64>,
    violating_at_end: bool,
    n: u64,
    sum_pos2: f64,
    max_pos: f64,
    sum_yaw2: f64,
    max_yaw: f64,
    peak_force: f64,
    peak_moment: f64,
    peak_rate: f64,
    last_tau: Option<Vec3>,
    window: StatsWindow,
}

impl ErrorStats {
    /// Statistics over `window` (see `StatsWindow`); `default()` is the window from the
    /// settle instant.
    pub fn with_window(window: StatsWindow) -> Self {
        Self {
            window,
            ..Self::default()
        }
    }

    /// Record one sample: body-frame error e = [surge (m), sway (m), yaw (rad)] at time t, the
    /// applied τ, and the band.
    #[inline]
    pub fn record(&mut self, t: f64, dt: f64, e: &Vec3, tau: &Vec3, band_pos: f64, band_yaw: f64) {
        self.peak_force = crate::math::hypot_max(self.peak_force, tau.x, tau.y);
        if let Some(prev) = self.last_tau {
            let rate = (tau.x - prev.x).abs().max((tau.y - prev.y).abs()) / dt;
            self.peak_rate = self.peak_rate.max(rate);
        }
        self.last_tau = Some(*tau);
        self.peak_moment = self.peak_moment.max(tau.z.abs());
        let inside = e.x.abs() <= band_pos && e.y.abs() <= band_pos && e.z.abs() <= band_yaw;
        if !inside {
            self.last_violation = Some(t);
            self.violating_at_end = true;
            self.n = 0;
            self.sum_pos2 = 0.0;
            self.max_pos = 0.0;
            self.sum_yaw2 = 0.0;
            self.max_yaw = 0.0;
            return;
        }
        self.violating_at_end = false;
        // settle instant if no violation follows: the first in-band sample after the last one
        let settle = self.last_violation.map(|v| v + dt).unwrap_or(0.0);
        if t + 1e-9 < self.window.from_s.max(settle + self.window.hold_s) {
            return;
        }
        let p = e.x.hypot(e.y);
        self.n += 1;
        self.sum_pos2 += p * p;
        self.max_pos = self.max_pos.max(p);
        self.sum_yaw2 += e.z * e.z;
        self.max_yaw = self.max_yaw.max(e.z.abs());
    }

    /// Summarise; `dt` is the sample interval (settle time = first in-band sample).
    pub fn summary(&self, id: &str, dt: f64) -> ModuleSummary {
        let settle = if self.violating_at_end || self.n == 0 {
            None
        } else {
            Some(self.last_violation.map(|t| t + dt).unwrap_or(0.0))
        };
        let w = self.window;
        let (stats_from_s, stats_window) = match settle {
            None => (None, "settle"),
            Some(t) if w.from_s > t + w.hold_s => (Some(w.from_s), "metrics.stats_from_s"),
            Some(t) if w.hold_s > 0.0 => (Some(t + w.hold_s), "settle+hold"),
            Some(t) => (Some(t), "settle"),
        };
        // never settled: there are no samples "after settling", so no statistic (NaN, not 0)
        let (rms_pos, max_pos, rms_yaw, max_yaw) = if settle.is_none() {
            (f64::NAN, f64::NAN, f64::NAN, f64::NAN)
        } else {
            let n = self.n as f64;
            (
                (self.sum_pos2 / n).sqrt(),
                self.max_pos,
                (self.sum_yaw2 / n).sqrt().to_degrees(),
                self.max_yaw.to_degrees(),
            )
        };
        ModuleSummary {
            id: id.to_string(),
            settle_time_s: settle,
            rms_pos_error_m: rms_pos,
            max_pos_error_m: max_pos,
            rms_yaw_error_deg: rms_yaw,
            max_yaw_error_deg: max_yaw,
            peak_force_n: self.peak_force,
            peak_moment_nm: self.peak_moment,
            peak_thrust_rate_n_per_s: self.peak_rate,
            peak_thrust_n: 0.0,
            thruster_travel_rad: 0.0,
            thrust_travel_n: 0.0,
            manoeuvre_switches: 0,
            final_manoeuvre: String::new(),
            protocol_state: None,
            refusals: Vec::new(),
            contracts_exceeded: Vec::new(),
            stats_from_s,
            stats_window,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statistics_cover_only_the_time_after_the_last_violation() {
        let mut s = ErrorStats::default();
        let z = Vec3::zeros();
        s.record(0.0, 1.0, &Vec3::new(0.5, 0.0, 0.0), &z, 0.02, 0.01);
        s.record(1.0, 1.0, &Vec3::new(0.01, 0.0, 0.0), &z, 0.02, 0.01);
        s.record(2.0, 1.0, &Vec3::new(0.03, 0.0, 0.0), &z, 0.02, 0.01);
        s.record(3.0, 1.0, &Vec3::new(0.0, 0.01, 0.0), &z, 0.02, 0.01);
        s.record(4.0, 1.0, &Vec3::new(0.0, -0.01, 0.0), &z, 0.02, 0.01);
        let m = s.summary("a", 1.0);
        assert_eq!(m.settle_time_s, Some(3.0));
        assert!((m.rms_pos_error_m - 0.01).abs() < 1e-15);
        assert!((m.max_pos_error_m - 0.01).abs() < 1e-15);
        s.record(5.0, 1.0, &Vec3::new(0.0, 0.0, 0.5), &z, 0.02, 0.01);
        let m = s.summary("a", 1.0);
        assert_eq!(m.settle_time_s, None);
        // never settled: no statistic, and `null` (not 0) in JSON
        assert!(m.rms_pos_error_m.is_nan() && m.max_pos_error_m.is_nan());
        assert!(m.rms_yaw_error_deg.is_nan() && m.max_yaw_error_deg.is_nan());
        let j = serde_json::to_value(&m).unwrap();
        for k in [
            "rms_pos_error_m",
            "max_pos_error_m",
            "rms_yaw_error_deg",
            "max_yaw_error_deg",
        ] {
            assert!(j[k].is_null(), "{k}: {}", j[k]);
        }
        assert!(j["peak_force_n"].is_number());
    }

    #[test]
    fn the_window_starts_at_settle_plus_hold_or_the_fixed_instant_and_says_which() {
        let rec = |w: StatsWindow| {
            let mut s = ErrorStats::with_window(w);
            let z = Vec3::zeros();
            // out of the band until t = 2, at the band's edge at t = 3, then small
            s.record(0.0, 1.0, &Vec3::new(0.5, 0.0, 0.0), &z, 0.02, 0.01);
            s.record(1.0, 1.0, &Vec3::new(0.5, 0.0, 0.0), &z, 0.02, 0.01);
            s.record(2.0, 1.0, &Vec3::new(0.019, 0.0, 0.0), &z, 0.02, 0.01);
            for k in 3..10 {
                s.record(k as f64, 1.0, &Vec3::new(0.001, 0.0, 0.0), &z, 0.02, 0.01);
            }
            s.summary("a", 1.0)
        };
        let m = rec(StatsWindow::default());
        assert_eq!((m.settle_time_s, m.stats_from_s), (Some(2.0), Some(2.0)));
        assert_eq!(m.stats_window, "settle");
        assert!((m.max_pos_error_m - 0.019).abs() < 1e-15);
        let m = rec(StatsWindow {
            from_s: 0.0,
            hold_s: 3.0,
        });
        assert_eq!((m.settle_time_s, m.stats_from_s), (Some(2.0), Some(5.0)));
        assert_eq!(m.stats_window, "settle+hold");
        assert!((m.max_pos_error_m - 0.001).abs() < 1e-15);
        let m = rec(StatsWindow {
            from_s: 7.0,
            hold_s: 3.0,
        });
        assert_eq!(m.stats_from_s, Some(7.0));
        assert_eq!(m.stats_window, "metrics.stats_from_s");
        assert!((m.rms_pos_error_m - 0.001).abs() < 1e-15);
        let j = serde_json::to_value(&m).unwrap();
        assert_eq!(j["stats_from_s"].as_f64(), Some(7.0));
        assert_eq!(j["stats_window"].as_str(), Some("metrics.stats_from_s"));
    }

    #[test]
    fn a_settled_run_serialises_its_statistics_as_numbers() {
        let mut s = ErrorStats::default();
        s.record(
            0.0,
            1.0,
            &Vec3::new(0.01, 0.0, 0.0),
            &Vec3::zeros(),
            0.02,
            0.01,
        );
        let j = serde_json::to_value(s.summary("a", 1.0)).unwrap();
        assert_eq!(j["rms_pos_error_m"].as_f64(), Some(0.01));
        assert_eq!(j["settle_time_s"].as_f64(), Some(0.0));
    }

    #[test]
    fn no_serialised_summary_holds_nan_or_inf() {
        let bad = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY];
        for &x in &bad {
            let mut m = ErrorStats::default().summary("a", 1.0);
            m.settle_time_s = Some(x);
            m.peak_force_n = x;
            m.peak_moment_nm = x;
            m.peak_thrust_rate_n_per_s = x;
            m.peak_thrust_n = x;
            m.thruster_travel_rad = x;
            m.thrust_travel_n = x;
            let s = Summary {
                scenario: "s".into(),
                duration_s: x,
                steps: 0,
                wall_s: x,
                real_time_factor: x,
                module_count: 1,
                modules: vec![m],
                edges: vec![EdgeSummary {
                    a: "a".into(),
                    b: "b".into(),
                    peak_rel_pos_error_m: x,
                    peak_rel_yaw_error_deg: x,
                    final_rel_pos_error_m: x,
                }],
                peak_relative_pos_error_m: x,
                min_separation_m: Some(x),
                final_spacing_error_m: x,
                network: None,
            };
            let j = serde_json::to_value(&s).unwrap();
            let floats = [
                &j["duration_s"],
                &j["wall_s"],
                &j["real_time_factor"],
                &j["peak_relative_pos_error_m"],
                &j["min_separation_m"],
                &j["final_spacing_error_m"],
                &j["edges"][0]["peak_rel_pos_error_m"],
                &j["edges"][0]["peak_rel_yaw_error_deg"],
                &j["edges"][0]["final_rel_pos_error_m"],
                &j["modules"][0]["settle_time_s"],
                &j["modules"][0]["rms_pos_error_m"],
                &j["modules"][0]["peak_force_n"],
                &j["modules"][0]["peak_moment_nm"],
                &j["modules"][0]["peak_thrust_rate_n_per_s"],
                &j["modules"][0]["peak_thrust_n"],
                &j["modules"][0]["thruster_travel_rad"],
                &j["modules"][0]["thrust_travel_n"],
            ];
            for v in floats {
                assert!(v.is_null(), "{x}: {v}");
            }
            // not only serde_json (which writes non-finite floats as null anyway): RON too
            let r = crate::ronfile::to_string(&s).unwrap();
            for word in ["NaN", "inf"] {
                assert!(!r.contains(word), "{x}: {word} in\n{r}");
            }
        }
    }
}
