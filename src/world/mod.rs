//! The world the onboard stacks live in: each hull's low-frequency dynamics (eqs 1–3), its
//! environment (current, drift, wind, scheduled loads), its sensors with their noise and
//! wave-frequency motion, and its actuators (azimuth thrusters with their dynamics, or a force
//! applied as commanded). Everything here is physics and measurement; everything a vessel
//! computes is in [`crate::onboard`].
//!
//! Per control period a host calls, for each hull: [`Hull::sense`] (what the sensors read now),
//! then, with the stack's command, [`Hull::actuate`] (the τ the actuators produce) and
//! [`Hull::integrate`] (RK4 of eqs 1–2 over the period). The world side of a whole fleet's step
//! (statistics, log, formation metrics, summary) is `sim::stepper::Stepper`, which both hosts use.

use crate::allocation::{AllocError, MAX_THRUSTERS, ThrusterCommand, ThrusterSpec, Thrusters};
use crate::estimation::{EstimationError, WaveMotion};
use crate::math::{Mat3, Vec3, all_finite, rotation};
use crate::onboard::{ActuatorCommand, ActuatorFeedback};
use crate::plant::sensor::{Measurement, Sensor, SensorFaultKind};
use crate::plant::{Environment, HullState, VesselModel, rk4_step_rotated};
use crate::units::TimeStep;

/// Largest |x|, |y| of a hull before the run is declared diverged (m): ten times the largest
/// start or set point a scenario may have.
pub const MAX_STATE_POS_M: f64 = 1e7;
/// Largest |u|, |v| (m/s) or |r| (rad/s) of a hull before the run is declared diverged.
pub const MAX_STATE_VEL: f64 = 1e4;

/// A world-side failure.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// Thruster dynamics or a thruster index.
    #[error(transparent)]
    Thrusters(#[from] AllocError),
    /// Wave motion failed.
    #[error(transparent)]
    Waves(#[from] EstimationError),
    /// A thruster command for a hull without thrusters, or the reverse.
    #[error("actuator command does not match the hull's actuators ({0})")]
    ActuatorMismatch(&'static str),
}

/// A scheduled load on one hull.
#[derive(Clone, Copy, Debug)]
struct ActiveLoad {
    until: f64,
    load: Vec3,
}

/// One hull in the world: true state, environment, sensors, actuators.
#[derive(Debug)]
pub struct Hull {
    state: HullState,
    env: Environment,
    sensor: Sensor,
    /// Boxed: the JONSWAP tables (~1.5 KB) stay out of the hull's lines, and a hull without
    /// waves carries a pointer's worth.
    waves: Option<Box<WaveMotion>>,
    last_wave: Option<Vec3>,
    /// Boxed: ~1 KB of per-thruster tables out of the hull's lines (one pointer without).
    thrusters: Option<Box<Thrusters>>,
    loads: Vec<ActiveLoad>,
    tau: Vec3,
    /// Active sensor fault and when it ends (s).
    fault: Option<(SensorFaultKind, f64)>,
    last_measurement: Option<Measurement>,
}

impl Hull {
    /// A hull at rest at `eta`.
    pub fn new(
        eta: Vec3,
        env: Environment,
        sensor: Sensor,
        waves: Option<WaveMotion>,
        thrusters: Option<&[ThrusterSpec]>,
    ) -> Result<Self, WorldError> {
        Ok(Self {
            state: HullState {
                eta,
                nu: Vec3::zeros(),
            },
            env,
            sensor,
            waves: waves.map(Box::new),
            last_wave: None,
            thrusters: thrusters
                .map(|t| Thrusters::new(t).map(Box::new))
                .transpose()?,
            loads: Vec::with_capacity(4),
            tau: Vec3::zeros(),
            fault: None,
            last_measurement: None,
        })
    }

    /// The true low-frequency state.
    pub fn state(&self) -> &HullState {
        &self.state
    }

    /// τ the actuators applied over the last period (N, N, N·m).
    pub fn tau(&self) -> Vec3 {
        self.tau
    }

    /// The thruster bank, if the hull has thrusters.
    pub fn thrusters(&self) -> Option<&Thrusters> {
        self.thrusters.as_deref()
    }

    /// What the actuators report to the onboard stack.
    pub fn feedback(&self) -> ActuatorFeedback<'_> {
        ActuatorFeedback {
            tau: self.tau,
            thrusters: self.thrusters.as_ref().map_or(&[], |t| t.states()),
            directions: self.thrusters.as_ref().map_or(&[], |t| t.directions()),
        }
    }

    /// Add a load `load` (body frame; N, N, N·m) until `until_s`.
    pub fn add_load(&mut self, until_s: f64, load: Vec3) {
        self.loads.push(ActiveLoad {
            until: until_s,
            load,
        });
    }

    /// Fail or restore thruster `k` (no-op for a hull without thrusters).
    pub fn set_thruster_failed(&mut self, k: usize, failed: bool) -> Result<(), WorldError> {
        if let Some(t) = &mut self.thrusters {
            t.set_failed(k, failed)?;
        }
        Ok(())
    }

    /// Jam thruster `k` at its present thrust and angle (no-op for a hull without thrusters).
    pub fn set_thruster_stuck(&mut self, k: usize) -> Result<(), WorldError> {
        if let Some(t) = &mut self.thrusters {
            t.set_stuck(k, true)?;
        }
        Ok(())
    }

    /// Inject a sensor fault until `until_s` (replaces any active one).
    pub fn sensor_fault(&mut self, kind: SensorFaultKind, until_s: f64) {
        self.fault = Some((kind, until_s));
    }

    /// The sensors' reading at `t_s`: LF state + wave-frequency motion + noise, altered by an
    /// active sensor fault. `dt` is the sampling period.
    pub fn sense(&mut self, t_s: f64, dt: f64) -> Result<Measurement, WorldError> {
        let m = self.sense_healthy(t_s, dt)?;
        let out = match self.fault {
            Some((kind, until)) if t_s < until => match kind {
                SensorFaultKind::Dropout => Measurement {
                    eta: Vec3::repeat(f64::NAN),
                    nu: Vec3::repeat(f64::NAN),
                },
                SensorFaultKind::Frozen => self.last_measurement.unwrap_or(m),
                SensorFaultKind::Wild { offset } => Measurement {
                    eta: m.eta + Vec3::from(offset),
                    nu: m.nu,
                },
            },
            _ => {
                self.fault = None;
                m
            }
        };
        if self.fault.is_none() {
            self.last_measurement = Some(out);
        }
        Ok(out)
    }

    fn sense_healthy(&mut self, t_s: f64, dt: f64) -> Result<Measurement, WorldError> {
        let (wave_pose, wave_vel) = match &mut self.waves {
            None => (Vec3::zeros(), Vec3::zeros()),
            Some(w) => {
                let p = w.sample(t_s, self.state.eta.z)?.pose;
                // body-frame wave-frequency velocity, by difference of the wave pose
                let v = self
                    .last_wave
                    .map(|q| rotation(self.state.eta.z).transpose() * (p - q) / dt)
                    .unwrap_or_else(Vec3::zeros);
                self.last_wave = Some(p);
                (p, v)
            }
        };
        Ok(self
            .sensor
            .measure(&(self.state.eta + wave_pose), &(self.state.nu + wave_vel)))
    }

    /// Apply the stack's command for one period; returns τ applied.
    pub fn actuate(&mut self, cmd: &ActuatorCommand, dt: TimeStep) -> Result<Vec3, WorldError> {
        self.tau = match (cmd, &mut self.thrusters) {
            (ActuatorCommand::Force(tau), None) => *tau,
            (ActuatorCommand::Thrusters { .. }, Some(t)) => t.step(cmd.thruster_commands(), dt)?,
            (ActuatorCommand::Force(_), Some(_)) => {
                return Err(WorldError::ActuatorMismatch(
                    "force command, hull has thrusters",
                ));
            }
            (ActuatorCommand::Thrusters { .. }, None) => {
                return Err(WorldError::ActuatorMismatch(
                    "thruster command, hull has none",
                ));
            }
        };
        Ok(self.tau)
    }

    /// The actuators without power (the module's computer is off): thrusters are commanded to
    /// zero thrust and spin down with their own dynamics; a force actuator gives zero at once.
    /// Returns τ applied.
    pub fn actuate_unpowered(&mut self, dt: TimeStep) -> Result<Vec3, WorldError> {
        self.tau = match &mut self.thrusters {
            None => Vec3::zeros(),
            Some(t) => {
                let mut off = [ThrusterCommand::default(); MAX_THRUSTERS];
                let n = t.states().len().min(MAX_THRUSTERS);
                for (c, s) in off.iter_mut().zip(t.states()) {
                    c.angle_rad = s.angle_rad;
                }
                t.step(&off[..n], dt)?
            }
        };
        Ok(self.tau)
    }

    /// Integrate eqs (1)–(2) over `dt` from `t_s` with the applied τ, wind, current and loads.
    /// Returns false if the state became non-finite or left the sane range
    /// ([`MAX_STATE_POS_M`], [`MAX_STATE_VEL`]): a diverging run stops there instead of
    /// carrying ~1e308 into the metrics and plots.
    pub fn integrate(&mut self, model: &VesselModel, t_s: f64, dt: f64) -> bool {
        let j = rotation(self.state.eta.z);
        self.integrate_rotated(model, t_s, dt, &j)
    }

    /// [`Self::integrate`] with J(ψ) of the hull's present heading given (`j` must be
    /// `rotation(self.state().eta.z)`, e.g. the one the host took the body-frame error with):
    /// the same numbers, one `sin_cos` fewer.
    pub fn integrate_rotated(&mut self, model: &VesselModel, t_s: f64, dt: f64, j: &Mat3) -> bool {
        let mut load = self.env.advance(dt);
        self.loads.retain(|l| l.until > t_s);
        for l in &self.loads {
            load += l.load;
        }
        let wind_body = self.env.wind_body(self.state.eta.z, model.params.length_m);
        let current = self.env.current_earth();
        self.state = rk4_step_rotated(
            model,
            &self.state,
            j,
            &(self.tau + wind_body),
            &load,
            &current,
            dt,
        );
        all_finite(&self.state.eta)
            && all_finite(&self.state.nu)
            && self.state.eta.x.abs().max(self.state.eta.y.abs()) <= MAX_STATE_POS_M
            && self.state.nu.amax() <= MAX_STATE_VEL
    }
}
