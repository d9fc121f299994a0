//! Azimuth thrusters: parameters, state and the first-order thrust/slew actuator bank.
//!
//! The force a set of azimuths produces follows vessel-data.md E:
//! τ = Σᵢ [Fᵢ cos αᵢ, Fᵢ sin αᵢ, l_xᵢ Fᵢ sin αᵢ − l_yᵢ Fᵢ cos αᵢ].

use super::AllocError;
use crate::math::{Vec3, wrap_angle};
use crate::units::TimeStep;
use serde::{Deserialize, Serialize};

/// Maximum number of thrusters per module (fixed capacity, so nothing allocates per step).
pub const MAX_THRUSTERS: usize = 8;

/// One azimuthing thruster: where it sits and what it can do.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThrusterSpec {
    /// Longitudinal position l_x in the body frame, forward positive (m).
    pub x_m: f64,
    /// Transverse position l_y in the body frame, starboard positive (m).
    pub y_m: f64,
    /// Maximum thrust F_max (N).
    pub max_thrust_n: f64,
    /// Thrust-rate limit |Ḟ| ≤ this (N/s).
    pub thrust_rate_n_per_s: f64,
    /// Slew-rate limit |α̇| ≤ this (rad/s).
    pub slew_rate_rad_per_s: f64,
    /// Time constant of the first-order thrust lag Ḟ = (F_cmd − F)/T (s); 0 = no lag.
    pub time_constant_s: f64,
    /// The propeller can run astern: thrust F ∈ [−F_max, F_max] (symmetric, a simplification:
    /// real propellers give somewhat less astern). Default `true` (model-scale azimuths are
    /// driven by reversible electric motors). The allocator then turns a thruster at most 90°
    /// and reverses the thrust instead of slewing through 180° (docs/allocation.md).
    #[serde(default = "default_reversible")]
    pub reversible: bool,
}

fn default_reversible() -> bool {
    ThrusterSpec::MODULE_REVERSIBLE
}

impl ThrusterSpec {
    /// Default maximum thrust of a 6 ft module corner azimuth (N): vessel-data.md D.
    pub const MODULE_MAX_THRUST_N: f64 = 2.0;
    /// Default slew-rate limit (rad/s): the CSAD value, vessel-data.md D.
    pub const MODULE_SLEW_RATE_RAD_PER_S: f64 = 2.0;
    /// Default thrust-rate limit (N/s): zero to full thrust in 0.5 s (assumed, see docs).
    pub const MODULE_THRUST_RATE_N_PER_S: f64 = 4.0;
    /// Default thrust lag (s): assumed, see docs/allocation.md.
    pub const MODULE_TIME_CONSTANT_S: f64 = 0.1;
    /// Default: thrusters can reverse (see [`ThrusterSpec::reversible`]).
    pub const MODULE_REVERSIBLE: bool = true;
    /// Corner positions of the default layout: ±0.80 m fore/aft, ±0.17 m port/starboard (a
    /// 1.83 m × 0.42 m hull with the azimuths inset 0.115 m and 0.04 m from the edges).
    pub const MODULE_CORNER_X_M: f64 = 0.80;
    /// See [`Self::MODULE_CORNER_X_M`].
    pub const MODULE_CORNER_Y_M: f64 = 0.17;

    /// The default four-corner layout of a 1.83 m × 0.42 m module: fore-starboard,
    /// fore-port, aft-port, aft-starboard (numbers: vessel-data.md D–E, docs/allocation.md).
    pub fn module_corners() -> [ThrusterSpec; 4] {
        let (x, y) = (Self::MODULE_CORNER_X_M, Self::MODULE_CORNER_Y_M);
        [(x, y), (x, -y), (-x, -y), (-x, y)].map(|(x_m, y_m)| ThrusterSpec {
            x_m,
            y_m,
            max_thrust_n: Self::MODULE_MAX_THRUST_N,
            thrust_rate_n_per_s: Self::MODULE_THRUST_RATE_N_PER_S,
            slew_rate_rad_per_s: Self::MODULE_SLEW_RATE_RAD_PER_S,
            time_constant_s: Self::MODULE_TIME_CONSTANT_S,
            reversible: Self::MODULE_REVERSIBLE,
        })
    }

    /// Check every field is finite and in range; `index` names the thruster in the error.
    pub fn validate(&self, index: usize) -> Result<(), AllocError> {
        let bad = |field: &'static str, value: f64, reason: &'static str| AllocError::InvalidSpec {
            index,
            field,
            value,
            reason,
        };
        for (field, value) in [("x_m", self.x_m), ("y_m", self.y_m)] {
            if !value.is_finite() {
                return Err(bad(field, value, "must be finite"));
            }
        }
        for (field, value) in [
            ("max_thrust_n", self.max_thrust_n),
            ("thrust_rate_n_per_s", self.thrust_rate_n_per_s),
            ("slew_rate_rad_per_s", self.slew_rate_rad_per_s),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(bad(field, value, "must be finite and > 0"));
            }
        }
        if !(self.time_constant_s.is_finite() && self.time_constant_s >= 0.0) {
            return Err(bad(
                "time_constant_s",
                self.time_constant_s,
                "must be finite and >= 0",
            ));
        }
        Ok(())
    }

    /// The generalised force this thruster gives at thrust `thrust_n` (N) and angle
    /// `angle_rad` (rad): [F cos α, F sin α, l_x F sin α − l_y F cos α] (vessel-data.md E).
    #[inline]
    pub fn tau(&self, thrust_n: f64, angle_rad: f64) -> Vec3 {
        self.tau_towards(thrust_n, &ThrusterDirection::of(angle_rad))
    }

    /// The same for a direction already computed.
    #[inline]
    pub fn tau_towards(&self, thrust_n: f64, d: &ThrusterDirection) -> Vec3 {
        let (fx, fy) = (thrust_n * d.cos, thrust_n * d.sin);
        Vec3::new(fx, fy, self.x_m * fy - self.y_m * fx)
    }
}

/// What one thruster is doing: thrust (N; ≥ 0, or in [−F_max, F_max] when the spec is
/// `reversible`, negative = astern) and azimuth angle (rad, wrapped to (−π, π]).
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct ThrusterState {
    /// Thrust F (N).
    pub thrust_n: f64,
    /// Azimuth angle α from the body x axis (rad).
    pub angle_rad: f64,
}

/// A thrust/angle set point for one thruster (N, rad). Same shape as [`ThrusterState`].
pub type ThrusterCommand = ThrusterState;

/// The unit direction of a thruster's azimuth: sin α and cos α of `angle_rad` (rad), as the
/// actuator model computed them for the force it produced. The allocator takes them with the
/// thruster states ([`crate::allocation::Allocator::allocate_with_directions`]) instead of
/// computing the same sine and cosine again; one whose angle is not the state's is ignored.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ThrusterDirection {
    /// The azimuth α these are of (rad).
    pub angle_rad: f64,
    /// sin α.
    pub sin: f64,
    /// cos α.
    pub cos: f64,
}

impl ThrusterDirection {
    /// The direction of azimuth `angle_rad` (rad).
    #[inline]
    pub fn of(angle_rad: f64) -> Self {
        let (sin, cos) = angle_rad.sin_cos();
        Self {
            angle_rad,
            sin,
            cos,
        }
    }

    /// The direction of `angle_rad`: `known` if it is of that angle (the same bits), else
    /// computed.
    #[inline]
    pub fn known_or_of(known: Option<&Self>, angle_rad: f64) -> Self {
        match known {
            Some(d) if d.angle_rad.to_bits() == angle_rad.to_bits() => *d,
            _ => Self::of(angle_rad),
        }
    }
}

/// Wear counters accumulated over a run.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct ThrusterWear {
    /// Σ over steps and thrusters of |ΔF| (N).
    pub thrust_travel_n: f64,
    /// Σ over steps and thrusters of |Δα| (rad).
    pub angle_travel_rad: f64,
    /// Largest |thrust| any thruster produced (N).
    pub peak_thrust_n: f64,
}

/// The actuator bank of one module: up to [`MAX_THRUSTERS`] azimuths with a first-order thrust
/// lag, thrust-rate and slew-rate limits, failure flags and wear counters. `step` does not
/// allocate.
#[derive(Clone, Debug)]
pub struct Thrusters {
    count: usize,
    specs: [ThrusterSpec; MAX_THRUSTERS],
    states: [ThrusterState; MAX_THRUSTERS],
    failed: [bool; MAX_THRUSTERS],
    wear: ThrusterWear,
    tau: Vec3,
    /// dt the lag factors below were computed for (s); NaN = none yet.
    lag_dt: f64,
    /// 1 − e^{−dt/T} per thruster for `lag_dt` (1 when T = 0).
    lag_factor: [f64; MAX_THRUSTERS],
    /// Stuck (jammed): holds its thrust and angle whatever it is commanded.
    stuck: [bool; MAX_THRUSTERS],
    /// sin/cos of each state's angle.
    directions: [ThrusterDirection; MAX_THRUSTERS],
}

const ZERO_SPEC: ThrusterSpec = ThrusterSpec {
    x_m: 0.0,
    y_m: 0.0,
    max_thrust_n: 1.0,
    thrust_rate_n_per_s: 1.0,
    slew_rate_rad_per_s: 1.0,
    time_constant_s: 0.0,
    reversible: false,
};

/// Copy validated specs into a fixed array.
pub(crate) fn spec_array(
    specs: &[ThrusterSpec],
) -> Result<[ThrusterSpec; MAX_THRUSTERS], AllocError> {
    if specs.is_empty() {
        return Err(AllocError::NoThrusters);
    }
    if specs.len() > MAX_THRUSTERS {
        return Err(AllocError::TooManyThrusters {
            count: specs.len(),
            max: MAX_THRUSTERS,
        });
    }
    let mut out = [ZERO_SPEC; MAX_THRUSTERS];
    for (i, s) in specs.iter().enumerate() {
        s.validate(i)?;
        out[i] = *s;
    }
    Ok(out)
}

impl Thrusters {
    /// A bank of thrusters, all at zero thrust and angle 0, none failed.
    pub fn new(specs: &[ThrusterSpec]) -> Result<Self, AllocError> {
        Ok(Self {
            count: specs.len(),
            specs: spec_array(specs)?,
            states: [ThrusterState::default(); MAX_THRUSTERS],
            failed: [false; MAX_THRUSTERS],
            wear: ThrusterWear::default(),
            tau: Vec3::zeros(),
            lag_dt: f64::NAN,
            lag_factor: [1.0; MAX_THRUSTERS],
            stuck: [false; MAX_THRUSTERS],
            directions: [ThrusterDirection::of(0.0); MAX_THRUSTERS],
        })
    }

    /// Number of thrusters.
    pub fn len(&self) -> usize {
        self.count
    }

    /// True when the bank has no thrusters (never, after a successful `new`).
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// The thruster parameters.
    pub fn specs(&self) -> &[ThrusterSpec] {
        &self.specs[..self.count]
    }

    /// The current thrust and angle of each thruster.
    pub fn states(&self) -> &[ThrusterState] {
        &self.states[..self.count]
    }

    /// sin/cos of each thruster's current angle (see [`ThrusterDirection`]).
    pub fn directions(&self) -> &[ThrusterDirection] {
        &self.directions[..self.count]
    }

    /// Set the initial angles (rad), e.g. to match a previous run.
    pub fn set_angles(&mut self, angles_rad: &[f64]) -> Result<(), AllocError> {
        check_len(self.count, angles_rad.len())?;
        for (i, &a) in angles_rad.iter().enumerate() {
            if !a.is_finite() {
                return Err(AllocError::NonFinite {
                    what: "thruster angle",
                    index: i,
                    value: a,
                });
            }
            self.states[i].angle_rad = wrap_angle(a);
            self.directions[i] = ThrusterDirection::of(self.states[i].angle_rad);
        }
        Ok(())
    }

    /// Whether thruster `i` is marked failed.
    pub fn is_failed(&self, i: usize) -> bool {
        i < self.count && self.failed[i]
    }

    /// Mark thruster `i` failed (it produces no thrust and its state freezes at F = 0) or
    /// repaired.
    pub fn set_failed(&mut self, i: usize, failed: bool) -> Result<(), AllocError> {
        self.check_index(i)?;
        self.failed[i] = failed;
        if failed {
            self.states[i].thrust_n = 0.0;
        }
        Ok(())
    }

    /// Jam thruster `i` at its present thrust and angle (`stuck`), or free it. A stuck
    /// thruster ignores its commands and keeps producing the force it produced when it jammed.
    pub fn set_stuck(&mut self, i: usize, stuck: bool) -> Result<(), AllocError> {
        self.check_index(i)?;
        self.stuck[i] = stuck;
        Ok(())
    }

    fn check_index(&self, i: usize) -> Result<(), AllocError> {
        if i >= self.count {
            return Err(AllocError::IndexOutOfRange {
                index: i,
                count: self.count,
            });
        }
        Ok(())
    }

    /// Whether thruster `i` is stuck.
    pub fn is_stuck(&self, i: usize) -> bool {
        i < self.count && self.stuck[i]
    }

    /// Wear counters so far.
    pub fn wear(&self) -> ThrusterWear {
        self.wear
    }

    /// The generalised force the thrusters produced at the last `step` (N, N, N·m).
    pub fn tau(&self) -> Vec3 {
        self.tau
    }

    /// Advance the actuators by `dt` (s) towards `commands` (one per thruster) and return the
    /// generalised force they really produce at the end of the step, body frame (N, N, N·m).
    ///
    /// Thrust: commanded F clamped to [0, F_max] ([−F_max, F_max] if reversible), first-order
    /// lag (exact discretisation
    /// F += (F_cmd − F)(1 − e^{−dt/T})), then |ΔF| ≤ thrust_rate·dt. Angle: shortest way
    /// round, |Δα| ≤ slew_rate·dt, wrapped to (−π, π]. Failed thrusters stay at F = 0; stuck
    /// ones hold their thrust and angle.
    pub fn step(&mut self, commands: &[ThrusterCommand], dt: TimeStep) -> Result<Vec3, AllocError> {
        check_len(self.count, commands.len())?;
        let dt = dt.get();
        for (i, c) in commands.iter().enumerate() {
            if !c.thrust_n.is_finite() {
                return Err(AllocError::NonFinite {
                    what: "commanded thrust",
                    index: i,
                    value: c.thrust_n,
                });
            }
            if !c.angle_rad.is_finite() {
                return Err(AllocError::NonFinite {
                    what: "commanded angle",
                    index: i,
                    value: c.angle_rad,
                });
            }
        }
        if dt != self.lag_dt {
            for i in 0..self.count {
                let t = self.specs[i].time_constant_s;
                self.lag_factor[i] = if t > 0.0 { 1.0 - (-dt / t).exp() } else { 1.0 };
            }
            self.lag_dt = dt;
        }
        let mut tau = Vec3::zeros();
        for (i, c) in commands.iter().enumerate() {
            if self.failed[i] {
                continue;
            }
            let spec = &self.specs[i];
            if self.stuck[i] {
                let st = &self.states[i];
                let d = ThrusterDirection::known_or_of(Some(&self.directions[i]), st.angle_rad);
                tau += spec.tau_towards(st.thrust_n, &d);
                continue;
            }
            let st = &mut self.states[i];
            let f_min = if spec.reversible {
                -spec.max_thrust_n
            } else {
                0.0
            };
            let target = c.thrust_n.clamp(f_min, spec.max_thrust_n);
            let lagged = (target - st.thrust_n) * self.lag_factor[i];
            let max_df = spec.thrust_rate_n_per_s * dt;
            let df = lagged.clamp(-max_df, max_df);
            let max_da = spec.slew_rate_rad_per_s * dt;
            let da = wrap_angle(c.angle_rad - st.angle_rad).clamp(-max_da, max_da);
            st.thrust_n = (st.thrust_n + df).clamp(f_min, spec.max_thrust_n);
            st.angle_rad = wrap_angle(st.angle_rad + da);
            self.wear.thrust_travel_n += df.abs();
            self.wear.angle_travel_rad += da.abs();
            self.wear.peak_thrust_n = self.wear.peak_thrust_n.max(st.thrust_n.abs());
            let d = ThrusterDirection::of(st.angle_rad);
            self.directions[i] = d;
            tau += spec.tau_towards(st.thrust_n, &d);
        }
        self.tau = tau;
        Ok(tau)
    }
}

pub(crate) fn check_len(expected: usize, got: usize) -> Result<(), AllocError> {
    if expected != got {
        return Err(AllocError::LengthMismatch { expected, got });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn ts(seconds: f64) -> TimeStep {
        TimeStep::new(seconds).unwrap()
    }

    fn one(time_constant_s: f64) -> Thrusters {
        Thrusters::new(&[ThrusterSpec {
            x_m: 0.5,
            y_m: 0.2,
            max_thrust_n: 2.0,
            thrust_rate_n_per_s: 4.0,
            slew_rate_rad_per_s: 2.0,
            time_constant_s,
            reversible: false,
        }])
        .unwrap()
    }

    #[test]
    fn tau_of_one_thruster_by_hand() {
        let s = ThrusterSpec::module_corners()[0];
        // F = 2 N at 90°: pure sway 2 N, yaw l_x·2 = 1.6 N·m.
        let t = s.tau(2.0, PI / 2.0);
        assert!((t - Vec3::new(0.0, 2.0, 1.6)).norm() < 1e-12, "{t}");
        // F = 1 N at 0°: surge 1 N, yaw −l_y·1 = −0.17 N·m.
        let t = s.tau(1.0, 0.0);
        assert!((t - Vec3::new(1.0, 0.0, -0.17)).norm() < 1e-12, "{t}");
    }

    #[test]
    fn rate_and_slew_limits_never_exceeded() {
        let mut th = one(0.0);
        let dt = 0.01;
        let cmds = [
            ThrusterCommand {
                thrust_n: 2.0,
                angle_rad: 3.0,
            },
            ThrusterCommand {
                thrust_n: 0.0,
                angle_rad: -3.0,
            },
            ThrusterCommand {
                thrust_n: 5.0,
                angle_rad: 1.0,
            },
        ];
        let mut prev = th.states()[0];
        for k in 0..600 {
            th.step(&[cmds[(k / 100) % 3]], ts(dt)).unwrap();
            let s = th.states()[0];
            assert!((s.thrust_n - prev.thrust_n).abs() <= 4.0 * dt + 1e-12);
            assert!(wrap_angle(s.angle_rad - prev.angle_rad).abs() <= 2.0 * dt + 1e-12);
            assert!(s.thrust_n <= 2.0 && s.thrust_n >= 0.0);
            assert!(s.angle_rad > -PI && s.angle_rad <= PI);
            prev = s;
        }
        // From rest: after 0.1 s at 4 N/s without lag, F = 0.4 N exactly.
        let mut th = one(0.0);
        for _ in 0..10 {
            th.step(
                &[ThrusterCommand {
                    thrust_n: 2.0,
                    angle_rad: 0.0,
                }],
                ts(dt),
            )
            .unwrap();
        }
        assert!((th.states()[0].thrust_n - 0.4).abs() < 1e-12);
        assert!((th.wear().thrust_travel_n - 0.4).abs() < 1e-12);
    }

    #[test]
    fn first_order_lag_matches_exponential() {
        // Small command so the rate limit (4 N/s) does not bind: F(t) = 0.1(1 − e^{−t/T}).
        let mut th = one(0.5);
        for _ in 0..100 {
            th.step(
                &[ThrusterCommand {
                    thrust_n: 0.1,
                    angle_rad: 0.0,
                }],
                ts(0.01),
            )
            .unwrap();
        }
        let want = 0.1 * (1.0 - (-1.0f64 / 0.5).exp());
        assert!((th.states()[0].thrust_n - want).abs() < 1e-12);
    }

    #[test]
    fn slew_takes_the_short_way_across_pi() {
        let mut th = one(0.0);
        th.set_angles(&[3.0]).unwrap();
        // Target −3.0 rad is 0.283 rad away going up through π, not 6 rad going down.
        let mut travelled = 0.0;
        for _ in 0..20 {
            let before = th.states()[0].angle_rad;
            th.step(
                &[ThrusterCommand {
                    thrust_n: 0.0,
                    angle_rad: -3.0,
                }],
                ts(0.01),
            )
            .unwrap();
            let after = th.states()[0].angle_rad;
            let d = wrap_angle(after - before);
            assert!(d >= 0.0, "slewed the long way: {before} -> {after}");
            travelled += d;
        }
        assert!((th.states()[0].angle_rad - -3.0).abs() < 1e-12);
        assert!((travelled - (2.0 * PI - 6.0)).abs() < 1e-12);
        assert!((th.wear().angle_travel_rad - (2.0 * PI - 6.0)).abs() < 1e-12);
    }

    #[test]
    fn failed_thruster_gives_nothing() {
        let mut th = Thrusters::new(&ThrusterSpec::module_corners()).unwrap();
        th.set_failed(2, true).unwrap();
        let c = [ThrusterCommand {
            thrust_n: 1.0,
            angle_rad: 0.0,
        }; 4];
        let mut tau = Vec3::zeros();
        for _ in 0..400 {
            tau = th.step(&c, ts(0.01)).unwrap();
        }
        assert_eq!(th.states()[2].thrust_n, 0.0);
        // Three thrusters at 1 N surge: X = 3, N = −(0.17 − 0.17 + 0.17)·1 = −0.17.
        assert!((tau - Vec3::new(3.0, 0.0, -0.17)).norm() < 1e-9, "{tau}");
        assert!(th.set_failed(4, true).is_err());
    }

    #[test]
    fn bad_inputs_are_errors() {
        let mut th = one(0.0);
        let e = th
            .step(
                &[ThrusterCommand {
                    thrust_n: f64::NAN,
                    angle_rad: 0.0,
                }],
                ts(0.01),
            )
            .unwrap_err();
        assert!(e.to_string().contains("NaN"), "{e}");
        assert!(th.step(&[], ts(0.01)).is_err());
        // a zero time step is refused where it is built, naming the value
        let e = TimeStep::new(0.0).unwrap_err().to_string();
        assert!(e.contains("0.0 s") && e.contains("> 0"), "{e}");
        let mut s = ThrusterSpec::module_corners();
        s[1].max_thrust_n = -1.0;
        let e = Thrusters::new(&s).unwrap_err().to_string();
        assert!(e.contains("max_thrust_n") && e.contains("-1"), "{e}");
        assert!(Thrusters::new(&[]).is_err());
        assert!(Thrusters::new(&[ThrusterSpec::module_corners()[0]; 9]).is_err());
    }
}
