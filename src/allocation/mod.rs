//! Azimuth thrusters and thrust allocation: from the DSC's τ to per-thruster thrust and angle.
//!
//! - `thruster`: [`ThrusterSpec`], [`ThrusterState`] and the actuator bank [`Thrusters`]
//!   (first-order thrust lag, rate and slew limits, failures, wear counters).
//! - `pseudo_inverse`: extended thrust configuration, weighted pseudo-inverse with saturation,
//!   redistribution and a documented axis priority (the fast default).
//! - `qp`: constrained QP with clarabel (thrust polygons, rate limits, slack on τ).
//!
//! [`Allocator`] picks one from an [`AllocatorConfig`] read from RON. See docs/allocation.md.

mod pseudo_inverse;
mod qp;
mod thruster;

pub use pseudo_inverse::PseudoInverseAllocator;
pub use qp::{PolygonFit, QpAllocator, QpParams};
pub use thruster::{
    MAX_THRUSTERS, ThrusterCommand, ThrusterDirection, ThrusterSpec, ThrusterState, ThrusterWear,
    Thrusters,
};

use crate::math::{Vec3, all_finite};
use crate::units::TimeStep;
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, PI};

/// Errors of the thruster and allocation layer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AllocError {
    /// A thruster parameter is out of range.
    #[error("thruster {index}: {field} = {value}: {reason}")]
    InvalidSpec {
        /// Thruster index (0-based).
        index: usize,
        /// Offending field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is required.
        reason: &'static str,
    },
    /// An allocator parameter is out of range.
    #[error("allocator {field} = {value}: {reason}")]
    InvalidConfig {
        /// Offending field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is required.
        reason: &'static str,
    },
    /// No thrusters given.
    #[error("no thrusters given")]
    NoThrusters,
    /// More than [`MAX_THRUSTERS`] thrusters.
    #[error("{count} thrusters given, at most {max} supported")]
    TooManyThrusters {
        /// How many were given.
        count: usize,
        /// The capacity.
        max: usize,
    },
    /// A thruster index past the end.
    #[error("thruster index {index} out of range (module has {count})")]
    IndexOutOfRange {
        /// The index asked for.
        index: usize,
        /// Number of thrusters.
        count: usize,
    },
    /// A slice has the wrong length.
    #[error("expected {expected} thruster entries, got {got}")]
    LengthMismatch {
        /// Number of thrusters.
        expected: usize,
        /// Length given.
        got: usize,
    },
    /// A non-finite input value.
    #[error("{what}[{index}] is not finite: {value}")]
    NonFinite {
        /// Which input.
        what: &'static str,
        /// Component or thruster index.
        index: usize,
        /// The value (NaN or ±inf).
        value: f64,
    },
    /// The QP solver did not return a solution.
    #[error("QP allocation failed: solver status {status}")]
    Solver {
        /// Clarabel's status.
        status: String,
    },
}

fn default_polygon_sides() -> usize {
    16
}
fn default_slack_weight() -> f64 {
    1e6
}
fn default_delta_weight() -> f64 {
    1.0
}

/// Which allocator to use, as written in RON, e.g. `PseudoInverse(weights: [])` or
/// `Qp(polygon_sides: 16, slack_weight: 1e6, delta_weight: 1.0)`. All fields have defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum AllocatorConfig {
    /// Weighted pseudo-inverse with saturation and redistribution (the default).
    PseudoInverse {
        /// Per-thruster weights w_i in Σ w_i F_i² (dimensionless, > 0); empty = all 1.
        #[serde(default)]
        weights: Vec<f64>,
        /// Thrust bias (N, ≥ 0, default 0 = none): a null-space pattern (thrusters pushing
        /// outwards against each other, zero net τ) added to every unsaturated allocation,
        /// so small sign-changing demands change thrust magnitudes, not angles.
        #[serde(default)]
        bias_n: f64,
        /// Time constant of a first-order low-pass on the demanded τ before allocation (s,
        /// ≥ 0, default 0 = none). It keeps step-to-step measurement noise in τ_cmd out of the
        /// thruster angles (which cannot follow it: slew-rate limit) at the price of that lag.
        #[serde(default)]
        demand_filter_s: f64,
    },
    /// Constrained QP solved with clarabel.
    Qp {
        /// Sides of the thrust-circle polygon (≥ 3, default 16).
        #[serde(default = "default_polygon_sides")]
        polygon_sides: usize,
        /// Inscribed (default) or circumscribed polygon.
        #[serde(default)]
        polygon: PolygonFit,
        /// Weight on the τ slack ‖s‖² relative to Σ F² (1/N², default 1e6).
        #[serde(default = "default_slack_weight")]
        slack_weight: f64,
        /// Weight on ‖f − f_prev‖² relative to Σ F² (default 1.0).
        #[serde(default = "default_delta_weight")]
        delta_weight: f64,
        /// Time constant of a first-order low-pass on the demanded τ before allocation (s,
        /// ≥ 0, default 0 = none). It keeps step-to-step measurement noise in τ_cmd out of the
        /// thruster angles (which cannot follow it: slew-rate limit) at the price of that lag.
        #[serde(default)]
        demand_filter_s: f64,
    },
}

impl Default for AllocatorConfig {
    fn default() -> Self {
        Self::PseudoInverse {
            weights: Vec::new(),
            bias_n: 0.0,
            demand_filter_s: 0.0,
        }
    }
}

/// The result of one allocation: commands per thruster, the τ they give, a saturation flag.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Allocation {
    count: usize,
    commands: [ThrusterCommand; MAX_THRUSTERS],
    /// τ the commanded thrusts and angles give (body frame, N, N, N·m) once the actuators reach
    /// them.
    pub achieved_tau: Vec3,
    /// True when a thruster limit bound or the demand could not be met exactly.
    pub saturated: bool,
}

impl Allocation {
    /// One command per thruster (failed thrusters get F = 0 at their present angle).
    pub fn commands(&self) -> &[ThrusterCommand] {
        &self.commands[..self.count]
    }
}

// The pseudo-inverse is inline (hot path, no indirection); the QP is boxed.
#[allow(clippy::large_enum_variant)]
enum Engine {
    Pi(PseudoInverseAllocator),
    Qp(Box<QpAllocator>),
}

/// Thrust allocation for one module, built from an [`AllocatorConfig`] and the thruster specs.
pub struct Allocator {
    count: usize,
    specs: [ThrusterSpec; MAX_THRUSTERS],
    failed: [bool; MAX_THRUSTERS],
    engine: Engine,
    out: Allocation,
    /// Demand low-pass time constant (s; 0 = off) and its state (None until the first step).
    filter_s: f64,
    tau_f: Option<Vec3>,
}

impl std::fmt::Debug for Allocator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Allocator")
            .field("count", &self.count)
            .field("failed", &&self.failed[..self.count])
            .field(
                "engine",
                &match self.engine {
                    Engine::Pi(_) => "PseudoInverse",
                    Engine::Qp(_) => "Qp",
                },
            )
            .finish()
    }
}

/// Thrust below which a thruster keeps its present angle instead of pointing along a
/// numerically meaningless direction (N).
pub const ANGLE_HOLD_THRUST_N: f64 = 1e-6;

/// Turn a Cartesian thrust (f_x, f_y) (N), of norm `thrust`, into a command for a thruster
/// now at `current`:
///
/// - angle: α = atan2(f_y, f_x); if the thruster is `reversible` and α is more than 90° from the
///   present angle, α + π with negative thrust instead (the same force, at most a 90° turn);
/// - thrust: the projection of f on the *present* direction, F = f·(cos α_now, sin α_now),
///   clamped at ≥ 0 for a non-reversible thruster, so while the thruster slews it only pushes
///   with the useful component and never the wrong way. Once it points along α this is ±‖f‖.
#[inline]
fn steer(
    fx: f64,
    fy: f64,
    thrust: f64,
    current: &ThrusterState,
    (s, c): (f64, f64),
    reversible: bool,
) -> ThrusterCommand {
    let mut angle = fy.atan2(fx);
    if reversible && crate::math::wrap_angle(angle - current.angle_rad).abs() > FRAC_PI_2 {
        angle = crate::math::wrap_angle(angle + PI);
    }
    let along = fx * c + fy * s;
    let thrust_n = if reversible {
        along.clamp(-thrust, thrust)
    } else {
        along.clamp(0.0, thrust)
    };
    ThrusterCommand {
        thrust_n,
        angle_rad: angle,
    }
}

impl Allocator {
    /// Build the allocator `config` names for `specs` (1..=[`MAX_THRUSTERS`] thrusters).
    pub fn new(config: &AllocatorConfig, specs: &[ThrusterSpec]) -> Result<Self, AllocError> {
        let spec_arr = thruster::spec_array(specs)?;
        let filter_s = match config {
            AllocatorConfig::PseudoInverse {
                demand_filter_s, ..
            }
            | AllocatorConfig::Qp {
                demand_filter_s, ..
            } => *demand_filter_s,
        };
        if !(filter_s.is_finite() && filter_s >= 0.0) {
            return Err(AllocError::InvalidConfig {
                field: "demand_filter_s",
                value: filter_s,
                reason: "must be finite and >= 0",
            });
        }
        let engine = match config {
            AllocatorConfig::PseudoInverse {
                weights, bias_n, ..
            } => {
                let mut a = PseudoInverseAllocator::new(specs, weights)?;
                a.set_bias(*bias_n)?;
                Engine::Pi(a)
            }
            AllocatorConfig::Qp {
                polygon_sides,
                polygon,
                slack_weight,
                delta_weight,
                ..
            } => Engine::Qp(Box::new(QpAllocator::new(
                specs,
                QpParams {
                    polygon_sides: *polygon_sides,
                    polygon: *polygon,
                    slack_weight: *slack_weight,
                    delta_weight: *delta_weight,
                },
            )?)),
        };
        Ok(Self {
            count: specs.len(),
            specs: spec_arr,
            failed: [false; MAX_THRUSTERS],
            engine,
            out: Allocation {
                count: specs.len(),
                commands: [ThrusterCommand::default(); MAX_THRUSTERS],
                achieved_tau: Vec3::zeros(),
                saturated: false,
            },
            filter_s,
            tau_f: None,
        })
    }

    /// Number of thrusters.
    pub fn len(&self) -> usize {
        self.count
    }

    /// True when there are no thrusters (never after a successful `new`).
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Remove thruster `i` from the allocation (`true`) or put it back; the pseudo-inverse /
    /// QP matrices are rebuilt here, not per step.
    pub fn set_failed(&mut self, i: usize, failed: bool) -> Result<(), AllocError> {
        match &mut self.engine {
            Engine::Pi(a) => a.set_failed(i, failed)?,
            Engine::Qp(a) => a.set_failed(i, failed)?,
        }
        self.failed[i] = failed;
        Ok(())
    }

    /// The last allocation.
    pub fn last(&self) -> &Allocation {
        &self.out
    }

    /// Allocate the body-frame demand `tau` (N, N, N·m). `current` is each thruster's present
    /// state (angles are kept for thrusters commanded ~0 N; the QP uses it for rate limits and
    /// the change penalty); `dt` is the control step (checked when built). NaN or infinite τ is an error naming
    /// the component. The pseudo-inverse path does not allocate.
    pub fn allocate(
        &mut self,
        tau: Vec3,
        current: &[ThrusterState],
        dt: TimeStep,
    ) -> Result<&Allocation, AllocError> {
        self.allocate_with_directions(tau, current, &[], dt)
    }

    /// [`Allocator::allocate`] with the sine and cosine of each present angle as the actuator
    /// model reported them ([`Thrusters::directions`]; the same numbers, not computed again).
    /// An entry whose angle is not the state's, or a missing one, is computed here.
    pub fn allocate_with_directions(
        &mut self,
        tau: Vec3,
        current: &[ThrusterState],
        directions: &[ThrusterDirection],
        dt: TimeStep,
    ) -> Result<&Allocation, AllocError> {
        if !all_finite(&tau) {
            let index = tau.iter().position(|v| !v.is_finite()).unwrap_or(0);
            return Err(AllocError::NonFinite {
                what: "tau",
                index,
                value: tau[index],
            });
        }
        thruster::check_len(self.count, current.len())?;
        let dt = dt.get();
        for (i, s) in current.iter().enumerate() {
            if !(s.thrust_n.is_finite() && s.angle_rad.is_finite()) {
                return Err(AllocError::NonFinite {
                    what: "current thruster state",
                    index: i,
                    value: if s.thrust_n.is_finite() {
                        s.angle_rad
                    } else {
                        s.thrust_n
                    },
                });
            }
        }
        let tau = if self.filter_s > 0.0 {
            // exact discretisation of τ̇_f = (τ − τ_f)/T
            let prev = self.tau_f.unwrap_or(tau);
            let k = 1.0 - (-dt / self.filter_s).exp();
            let tf = prev + (tau - prev) * k;
            self.tau_f = Some(tf);
            tf
        } else {
            tau
        };
        let (f, saturated) = match &mut self.engine {
            Engine::Pi(a) => {
                let o = a.solve(&tau);
                (o.f, o.saturated)
            }
            Engine::Qp(a) => a.solve(&tau, current, dt)?,
        };
        let mut achieved = Vec3::zeros();
        for i in 0..self.count {
            let thrust = f[i].norm();
            let cmd = if self.failed[i] || thrust < ANGLE_HOLD_THRUST_N {
                ThrusterCommand {
                    thrust_n: 0.0,
                    angle_rad: current[i].angle_rad,
                }
            } else {
                // F cos α = F_x, F sin α = F_y: the achieved τ follows from f directly
                // (vessel-data.md E), without a sin/cos per thruster.
                let (fx, fy) = (f[i].x, f[i].y);
                let s = &self.specs[i];
                achieved += Vec3::new(fx, fy, s.x_m * fy - s.y_m * fx);
                let d = ThrusterDirection::known_or_of(directions.get(i), current[i].angle_rad);
                steer(fx, fy, thrust, &current[i], (d.sin, d.cos), s.reversible)
            };
            self.out.commands[i] = cmd;
        }
        self.out.achieved_tau = achieved;
        self.out.saturated = saturated;
        Ok(&self.out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ts(seconds: f64) -> TimeStep {
        TimeStep::new(seconds).unwrap()
    }

    fn cost(a: &Allocation) -> f64 {
        a.commands().iter().map(|c| c.thrust_n * c.thrust_n).sum()
    }

    fn qp(polygon: PolygonFit, delta_weight: f64) -> AllocatorConfig {
        AllocatorConfig::Qp {
            polygon_sides: 16,
            polygon,
            slack_weight: 1e8,
            delta_weight,
            demand_filter_s: 0.0,
        }
    }

    const REST: [ThrusterState; 4] = [ThrusterState {
        thrust_n: 0.0,
        angle_rad: 0.0,
    }; 4];

    #[test]
    fn reversible_steering_turns_at_most_90_degrees_and_projects_thrust() {
        let now = ThrusterState {
            thrust_n: 0.3,
            angle_rad: 0.0,
        };
        // Demand 0.5 N straight astern: reverse at angle 0 (α + π wrapped), F = −0.5 N.
        let c = steer(-0.5, 0.0, 0.5, &now, now.angle_rad.sin_cos(), true);
        assert!(
            c.angle_rad.abs() < 1e-12 && (c.thrust_n + 0.5).abs() < 1e-12,
            "{c:?}"
        );
        // Not reversible: slew to π, and push nothing until the thruster points within 90°.
        let c = steer(-0.5, 0.0, 0.5, &now, now.angle_rad.sin_cos(), false);
        assert!(
            (c.angle_rad - PI).abs() < 1e-12 && c.thrust_n == 0.0,
            "{c:?}"
        );
        // 0.4 N at 60° from the present angle: F = 0.4 cos 60° = 0.2 N while slewing.
        let (fx, fy) = (0.4 * (PI / 3.0).cos(), 0.4 * (PI / 3.0).sin());
        let c = steer(fx, fy, 0.4, &now, now.angle_rad.sin_cos(), true);
        assert!((c.angle_rad - PI / 3.0).abs() < 1e-12 && (c.thrust_n - 0.2).abs() < 1e-12);
    }

    #[test]
    fn thrust_bias_is_in_the_null_space_even_with_a_failure() {
        let specs = ThrusterSpec::module_corners();
        let cfg = AllocatorConfig::PseudoInverse {
            weights: vec![],
            bias_n: 0.2,
            demand_filter_s: 0.0,
        };
        let mut a = Allocator::new(&cfg, &specs).unwrap();
        for failed in [None, Some(1)] {
            if let Some(k) = failed {
                a.set_failed(k, true).unwrap();
            }
            let tau = Vec3::new(0.1, -0.05, 0.02);
            let out = *a.allocate(tau, &REST, ts(0.01)).unwrap();
            assert!((out.achieved_tau - tau).norm() < 1e-9, "{failed:?}");
            let Engine::Pi(pi) = &a.engine else { panic!() };
            let b = pi.bias_pattern();
            let largest = b.iter().map(|v| v.norm()).fold(0.0, f64::max);
            assert!((largest - 0.2).abs() < 1e-12);
            let tb: Vec3 = specs
                .iter()
                .zip(b)
                .map(|(s, v)| Vec3::new(v.x, v.y, s.x_m * v.y - s.y_m * v.x))
                .sum();
            assert!(tb.norm() < 1e-12, "{failed:?}: T b = {tb}");
        }
        // Four corners: radial outward, 0.2 N each (|r| equal).
        let bad = AllocatorConfig::PseudoInverse {
            weights: vec![],
            bias_n: 2.5,
            demand_filter_s: 0.0,
        };
        assert!(
            Allocator::new(&bad, &specs)
                .unwrap_err()
                .to_string()
                .contains("bias_n")
        );
    }

    #[test]
    fn demand_filter_is_a_first_order_lag() {
        let cfg = AllocatorConfig::PseudoInverse {
            weights: vec![],
            bias_n: 0.0,
            demand_filter_s: 0.5,
        };
        let mut a = Allocator::new(&cfg, &ThrusterSpec::module_corners()).unwrap();
        a.allocate(Vec3::zeros(), &REST, ts(0.01)).unwrap();
        let mut got = Vec3::zeros();
        for _ in 0..50 {
            got = a
                .allocate(Vec3::new(1.0, 0.0, 0.0), &REST, ts(0.01))
                .unwrap()
                .achieved_tau;
        }
        // after 0.5 s = T: 1 − e^{−1}
        assert!((got.x - (1.0 - (-1.0f64).exp())).abs() < 1e-9, "{got}");
    }

    #[test]
    fn config_from_ron() {
        let p = std::path::Path::new("t.ron");
        let c: AllocatorConfig = crate::ronfile::from_str("PseudoInverse()", p).unwrap();
        assert_eq!(c, AllocatorConfig::default());
        let c: AllocatorConfig =
            crate::ronfile::from_str("Qp(polygon_sides: 8, delta_weight: 0.5)", p).unwrap();
        assert_eq!(
            c,
            AllocatorConfig::Qp {
                polygon_sides: 8,
                polygon: PolygonFit::Inscribed,
                slack_weight: 1e6,
                delta_weight: 0.5,
                demand_filter_s: 0.0,
            }
        );
        assert!(crate::ronfile::from_str::<AllocatorConfig>("Qp(sides: 8)", p).is_err());
        let s: Vec<ThrusterSpec> = crate::ronfile::from_str(
            "[(x_m: 0.8, y_m: 0.17, max_thrust_n: 2.0, thrust_rate_n_per_s: 4.0, \
             slew_rate_rad_per_s: 2.0, time_constant_s: 0.1)]",
            p,
        )
        .unwrap();
        assert_eq!(s[0], ThrusterSpec::module_corners()[0]);
    }

    #[test]
    fn nan_tau_is_an_error_naming_the_value() {
        let mut a =
            Allocator::new(&AllocatorConfig::default(), &ThrusterSpec::module_corners()).unwrap();
        let e = a
            .allocate(Vec3::new(0.0, f64::NAN, 0.0), &REST, ts(0.01))
            .unwrap_err();
        assert!(matches!(
            e,
            AllocError::NonFinite {
                what: "tau",
                index: 1,
                ..
            }
        ));
        assert!(
            e.to_string().contains("tau[1]") && e.to_string().contains("NaN"),
            "{e}"
        );
        assert!(a.allocate(Vec3::zeros(), &REST[..3], ts(0.01)).is_err());
        // a NaN time step is refused where it is built, naming the value
        let e = TimeStep::new(f64::NAN).unwrap_err().to_string();
        assert!(e.contains("NaN s") && e.contains("> 0"), "{e}");
    }

    #[test]
    fn pseudo_inverse_achieved_tau_and_angle_hold() {
        let mut a =
            Allocator::new(&AllocatorConfig::default(), &ThrusterSpec::module_corners()).unwrap();
        let tau = Vec3::new(0.4, -0.7, 0.15);
        let out = a.allocate(tau, &REST, ts(0.01)).unwrap();
        assert!((out.achieved_tau - tau).norm() < 1e-9);
        assert!(!out.saturated);
        // Zero demand: every thruster keeps its present angle.
        let cur = [ThrusterState {
            thrust_n: 0.3,
            angle_rad: 1.234,
        }; 4];
        let out = a.allocate(Vec3::zeros(), &cur, ts(0.01)).unwrap();
        for c in out.commands() {
            assert_eq!(
                *c,
                ThrusterCommand {
                    thrust_n: 0.0,
                    angle_rad: 1.234
                }
            );
        }
    }

    #[test]
    fn failed_thruster_via_allocator() {
        let mut a =
            Allocator::new(&AllocatorConfig::default(), &ThrusterSpec::module_corners()).unwrap();
        a.set_failed(3, true).unwrap();
        let tau = Vec3::new(0.5, 0.5, -0.1);
        let out = a.allocate(tau, &REST, ts(0.01)).unwrap();
        assert_eq!(out.commands()[3].thrust_n, 0.0);
        assert!((out.achieved_tau - tau).norm() < 1e-9);
        assert!(a.set_failed(4, true).is_err());
    }

    #[test]
    fn qp_matches_pseudo_inverse_when_unconstrained() {
        let specs = ThrusterSpec::module_corners();
        let mut pi = Allocator::new(&AllocatorConfig::default(), &specs).unwrap();
        let mut q = Allocator::new(&qp(PolygonFit::Inscribed, 0.0), &specs).unwrap();
        let tau = Vec3::new(0.5, -0.3, 0.1);
        let cp = cost(pi.allocate(tau, &REST, ts(10.0)).unwrap());
        let out = q.allocate(tau, &REST, ts(10.0)).unwrap();
        assert!(
            (out.achieved_tau - tau).norm() < 1e-5,
            "{}",
            out.achieved_tau
        );
        assert!(cost(out) <= cp + 1e-6, "qp {} pi {cp}", cost(out));
        assert!((cost(out) - cp).abs() < 1e-5);
    }

    #[test]
    fn qp_cost_not_above_pseudo_inverse_when_redistributing() {
        let specs = ThrusterSpec::module_corners();
        let mut pi = Allocator::new(&AllocatorConfig::default(), &specs).unwrap();
        let mut q = Allocator::new(&qp(PolygonFit::Circumscribed, 0.0), &specs).unwrap();
        let tau = Vec3::new(4.5, 4.5, 1.8);
        let p_out = *pi.allocate(tau, &REST, ts(10.0)).unwrap();
        assert!(p_out.saturated && (p_out.achieved_tau - tau).norm() < 1e-9);
        let out = q.allocate(tau, &REST, ts(10.0)).unwrap();
        assert!(
            (out.achieved_tau - tau).norm() < 1e-4,
            "{}",
            out.achieved_tau
        );
        assert!(
            cost(out) <= cost(&p_out) + 1e-6,
            "qp {} pi {}",
            cost(out),
            cost(&p_out)
        );
    }

    #[test]
    fn qp_respects_thrust_and_rate_limits() {
        let specs = ThrusterSpec::module_corners();
        let mut q = Allocator::new(
            &AllocatorConfig::Qp {
                polygon_sides: 16,
                polygon: PolygonFit::Inscribed,
                slack_weight: 1e6,
                delta_weight: 1.0,
                demand_filter_s: 0.0,
            },
            &specs,
        )
        .unwrap();
        // Infeasible demand from rest with dt = 0.1 s: each F ≤ 4 N/s·0.1 s = 0.4 N.
        let out = q
            .allocate(Vec3::new(20.0, 5.0, 1.0), &REST, ts(0.1))
            .unwrap();
        assert!(out.saturated);
        for c in out.commands() {
            assert!(c.thrust_n <= 0.4 + 1e-6, "{c:?}");
        }
        // Long step: thrust limited by the inscribed polygon, never above F_max.
        let out = q
            .allocate(Vec3::new(20.0, 5.0, 1.0), &REST, ts(10.0))
            .unwrap();
        for c in out.commands() {
            assert!(c.thrust_n <= 2.0 + 1e-9, "{c:?}");
        }
        assert!(out.achieved_tau.x > 6.0, "{}", out.achieved_tau);
    }

    #[test]
    fn qp_with_one_failed_reproduces() {
        let specs = ThrusterSpec::module_corners();
        let mut q = Allocator::new(&qp(PolygonFit::Inscribed, 0.0), &specs).unwrap();
        q.set_failed(0, true).unwrap();
        let tau = Vec3::new(0.5, 0.4, 0.1);
        let out = q.allocate(tau, &REST, ts(10.0)).unwrap();
        assert_eq!(out.commands()[0].thrust_n, 0.0);
        assert!(
            (out.achieved_tau - tau).norm() < 1e-5,
            "{}",
            out.achieved_tau
        );
    }

    #[test]
    fn allocator_and_actuators_converge_to_demand() {
        // Closed chain allocate → step at 100 Hz: the real τ reaches the demand once the
        // actuators have slewed (≤ π rad at 2 rad/s: ≤ 1.6 s) and ramped (lag 0.1 s).
        for config in [AllocatorConfig::default(), qp(PolygonFit::Inscribed, 1.0)] {
            let specs = ThrusterSpec::module_corners();
            let mut a = Allocator::new(&config, &specs).unwrap();
            let mut th = Thrusters::new(&specs).unwrap();
            let tau = Vec3::new(-0.6, 0.9, 0.2);
            let mut real = Vec3::zeros();
            for _ in 0..500 {
                let cmds = *a.allocate(tau, th.states(), ts(0.01)).unwrap();
                real = th.step(cmds.commands(), ts(0.01)).unwrap();
            }
            assert!((real - tau).norm() < 1e-4, "{config:?}: {real}");
            let w = th.wear();
            assert!(w.peak_thrust_n <= 2.0 && w.angle_travel_rad > 0.0);
        }
    }

    #[test]
    fn reported_directions_give_the_same_allocation_bit_for_bit() {
        // Two identical chains, one handing the actuators' sin/cos back to the allocator: the
        // commands and the real τ are the same bits at every step; a direction reported for
        // another angle is not used.
        let specs = ThrusterSpec::module_corners();
        let config = AllocatorConfig::default();
        let (mut a1, mut a2) = (
            Allocator::new(&config, &specs).unwrap(),
            Allocator::new(&config, &specs).unwrap(),
        );
        let (mut t1, mut t2) = (
            Thrusters::new(&specs).unwrap(),
            Thrusters::new(&specs).unwrap(),
        );
        for k in 0..300 {
            let tau = Vec3::new((k as f64 * 0.05).sin(), 0.8, 0.1 * (k as f64 * 0.02).cos());
            let c1 = *a1.allocate(tau, t1.states(), ts(0.01)).unwrap();
            let c2 = *a2
                .allocate_with_directions(tau, t2.states(), t2.directions(), ts(0.01))
                .unwrap();
            assert_eq!(c1, c2, "step {k}");
            let (r1, r2) = (
                t1.step(c1.commands(), ts(0.01)).unwrap(),
                t2.step(c2.commands(), ts(0.01)).unwrap(),
            );
            assert_eq!(r1, r2, "step {k}");
            for (s, d) in t2.states().iter().zip(t2.directions()) {
                assert_eq!(d.angle_rad.to_bits(), s.angle_rad.to_bits());
                assert_eq!((d.sin, d.cos), s.angle_rad.sin_cos());
            }
        }
        // a direction of another angle is ignored: the result is that of no direction at all
        let wrong = [ThrusterDirection {
            angle_rad: 1.0,
            sin: 0.0,
            cos: 0.0,
        }; 4];
        let cur = [ThrusterState {
            thrust_n: 0.5,
            angle_rad: 0.3,
        }; 4];
        let tau = Vec3::new(0.5, 0.2, 0.0);
        let want = *a1.allocate(tau, &cur, ts(0.01)).unwrap();
        let got = *a2
            .allocate_with_directions(tau, &cur, &wrong, ts(0.01))
            .unwrap();
        assert_eq!(want, got);
    }
    #[test]
    fn bad_config_is_an_error() {
        let specs = ThrusterSpec::module_corners();
        let e = Allocator::new(
            &AllocatorConfig::Qp {
                polygon_sides: 2,
                polygon: PolygonFit::Inscribed,
                slack_weight: 1.0,
                delta_weight: 0.0,
                demand_filter_s: 0.0,
            },
            &specs,
        )
        .unwrap_err();
        assert!(e.to_string().contains("polygon_sides"), "{e}");
    }
}
