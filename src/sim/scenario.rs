//! The scenario file: everything a run needs, in RON, reproducible from the file and its seed.
//! See `docs/scenarios.md`.

use crate::control::ControllerSpec;
use crate::formation::FleetSpec;
use crate::plant::sensor::SensorSpec;
use crate::plant::{EnvironmentSpec, VesselParams, VesselSpec};
use crate::ronfile::{self, RonError};
use crate::types::ManoeuvreCommand;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The vessel every module uses: a built-in name or a vessel file (relative to the scenario).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum VesselRef {
    /// `"module_6ft"` (default) or `"cybership2"`.
    Builtin(String),
    /// Path to a vessel RON file, relative to the scenario file.
    File(String),
}

impl Default for VesselRef {
    fn default() -> Self {
        VesselRef::Builtin("module_6ft".into())
    }
}

/// Something that happens at a time during the run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum EventAction {
    /// Send a manoeuvre command to the module's supervisor.
    Command(ManoeuvreCommand),
    /// Apply an extra Earth-fixed load [N, N, N·m] for `duration_s`.
    Disturbance {
        /// Duration (s).
        duration_s: f64,
        /// Load [N, N, N·m].
        load: [f64; 3],
    },
    /// Mark thruster `index` failed (allocation uses the rest).
    FailThruster(usize),
    /// Restore thruster `index`.
    RestoreThruster(usize),
    /// An operator command to the module's protocol automaton.
    Operator(String),
}

/// A timed event for one module (by name) or every module (`module: None`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimedEvent {
    /// When (s).
    pub at_s: f64,
    /// Module name, or every module.
    #[serde(default)]
    pub module: Option<String>,
    /// What.
    pub action: EventAction,
}

/// Azimuth thrusters and their allocation (replaces per-axis saturation).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct ThrusterSetup {
    /// The thrusters; empty = the default four corner azimuths (`ThrusterSpec::module_corners`).
    #[serde(default)]
    pub specs: Vec<crate::allocation::ThrusterSpec>,
    /// The allocator (default: weighted pseudo-inverse).
    #[serde(default)]
    pub allocator: crate::allocation::AllocatorConfig,
}

/// Where the controller's η, ν come from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
pub enum EstimatorSpec {
    /// The raw measurement (pose and velocity, with any wave-frequency motion).
    #[default]
    Raw,
    /// The passive nonlinear observer of Fossen & Strand (1999).
    Observer {
        /// Observer gains.
        gains: crate::estimation::ObserverGains,
        /// Feed the bias estimate forward: τ_ff = −Jᵀ(ψ̂) b̂.
        #[serde(default)]
        bias_feedforward: bool,
    },
}

/// Which manoeuvre specs the supervisors use.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
pub enum ManoeuvreSource {
    /// The shipped `automata/manoeuvres/*.ron`, embedded in the binary.
    #[default]
    Builtin,
    /// Every `*.ron` of a folder (relative to the scenario file).
    Dir(String),
}

/// Which protocol automata the protocol engine runs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum AutomataSource {
    /// The shipped docking automata (`automata/docking/{stationary,moving}.ron`), embedded.
    BuiltinDocking,
    /// Automaton files (relative to the scenario file).
    Files(Vec<String>),
    /// Every automaton in a folder (relative to the scenario file): its `*.ron` files in name
    /// order, except property files (`properties.ron`, `*.props.ron`).
    Dir(String),
}

/// Protocol automata bound to modules, and the network they talk over.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProtocolSetup {
    /// The automata.
    pub automata: AutomataSource,
    /// One instance per module that runs a protocol.
    pub instances: Vec<crate::protocol::semantics::InstanceSpec>,
    /// Links (latency, jitter, loss, duplication, partitions); protocol messages and neighbour
    /// state both cross it.
    #[serde(default)]
    pub network: crate::network::NetworkSpec,
    /// Period of the neighbour-state broadcast over the network (s).
    #[serde(default = "default_state_period")]
    pub state_period_s: f64,
    /// Named conditions for the automata's `Condition(name)` triggers, in the manoeuvre
    /// vocabulary, evaluated for each module on its own estimate (goal = its current set point).
    /// A name that is not defined never holds.
    #[serde(default)]
    pub conditions: std::collections::BTreeMap<String, crate::manoeuvre::Condition>,
}

fn default_state_period() -> f64 {
    0.1
}

/// What every module does at t = 0, before any command.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum Startup {
    /// Individual DP to the module's set point (its formation slot).
    #[default]
    DpAtSetpoint,
    /// Individual DP holding the start pose (the paper's safety default at start-up); a
    /// `coordinated_dp` command later takes the modules to their slots.
    DpAtStart,
}

/// Settling and error-metric definitions of the summary.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MetricsSpec {
    /// Band on each of the surge and sway errors (body frame) (m).
    pub settle_pos_m: f64,
    /// Band on the yaw error (deg).
    pub settle_yaw_deg: f64,
    /// Relative-pose (edge) errors are tracked from this time on (s).
    #[serde(default)]
    pub relative_from_s: f64,
}

impl Default for MetricsSpec {
    /// The paper's experimental figure: 2 cm in surge and sway, 1° in yaw.
    fn default() -> Self {
        Self {
            settle_pos_m: 0.02,
            settle_yaw_deg: 1.0,
            relative_from_s: 0.0,
        }
    }
}

/// What the CSV log records.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LogSpec {
    /// Record every n-th step (1 = every step).
    pub every_n_steps: usize,
    /// Record at most this many modules (the first ones).
    pub max_modules: usize,
}

impl Default for LogSpec {
    fn default() -> Self {
        Self {
            every_n_steps: 10,
            max_modules: 12,
        }
    }
}

/// A simulation scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name (used in the summary and output file names).
    pub name: String,
    /// One-line description.
    #[serde(default)]
    pub description: String,
    /// Simulated duration (s).
    pub duration_s: f64,
    /// Integration and control step (s).
    pub dt_s: f64,
    /// Seed of every random source in the run.
    pub seed: u64,
    /// The vessel of every module.
    #[serde(default)]
    pub vessel: VesselRef,
    /// The controller of every module.
    #[serde(default)]
    pub controller: ControllerSpec,
    /// Environment (current, drift, wind).
    #[serde(default)]
    pub environment: EnvironmentSpec,
    /// Sensor noise.
    #[serde(default)]
    pub sensors: SensorSpec,
    /// Waves: wave-frequency motion added to the measurement (none by default).
    #[serde(default)]
    pub waves: Option<crate::estimation::WaveSpec>,
    /// State estimation.
    #[serde(default)]
    pub estimator: EstimatorSpec,
    /// Thrusters and allocation; without them τ is saturated per axis.
    #[serde(default)]
    pub thrusters: Option<ThrusterSetup>,
    /// The fleet and its neighbour graph.
    pub fleet: FleetSpec,
    /// What the modules do at t = 0.
    #[serde(default)]
    pub startup: Startup,
    /// Manoeuvre blend time on every switch (s), overriding the specs' `blend_s`; 0 = every
    /// switch hard; absent = each spec's own.
    #[serde(default)]
    pub blend_s: Option<f64>,
    /// Manoeuvre specs.
    #[serde(default)]
    pub manoeuvres: ManoeuvreSource,
    /// Protocol automata and the network (none: perfect neighbour exchange every step).
    #[serde(default)]
    pub protocol: Option<ProtocolSetup>,
    /// Timed events.
    #[serde(default)]
    pub events: Vec<TimedEvent>,
    /// Metric definitions.
    #[serde(default)]
    pub metrics: MetricsSpec,
    /// Logging.
    #[serde(default)]
    pub log: LogSpec,
}

/// A scenario that loaded but is inconsistent, or whose referenced files fail.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// RON syntax/shape error (file:line:col).
    #[error(transparent)]
    Ron(#[from] RonError),
    /// A value is out of range (names it).
    #[error("{file}: {what}")]
    Invalid {
        /// Scenario file.
        file: String,
        /// What is wrong, with the value.
        what: String,
    },
}

/// The default scenario, embedded so `flotilla run` works from any directory.
pub const DEFAULT_SCENARIO: &str = include_str!("../../examples/scenarios/fig9_docking.ron");
/// Name under which the embedded default is reported.
pub const DEFAULT_SCENARIO_PATH: &str = "examples/scenarios/fig9_docking.ron";

/// A loaded scenario with the directory its relative paths resolve against.
#[derive(Clone, Debug)]
pub struct LoadedScenario {
    /// The scenario.
    pub scenario: Scenario,
    /// Where it came from (for messages).
    pub origin: PathBuf,
    /// The vessel it names, resolved.
    pub vessel: VesselParams,
}

impl LoadedScenario {
    /// Parse scenario text from `origin` (relative files resolve against its directory).
    pub fn from_str(text: &str, origin: &Path) -> Result<Self, ScenarioError> {
        let scenario: Scenario = ronfile::from_str(text, origin)?;
        let base = origin.parent().unwrap_or(Path::new("."));
        let vessel = resolve_vessel(&scenario.vessel, base, origin)?;
        let s = Self {
            scenario,
            origin: origin.to_path_buf(),
            vessel,
        };
        s.validate()?;
        Ok(s)
    }

    /// Load a scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| RonError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_str(&text, path)
    }

    /// The embedded default scenario.
    pub fn default_scenario() -> Result<Self, ScenarioError> {
        Self::from_str(DEFAULT_SCENARIO, Path::new(DEFAULT_SCENARIO_PATH))
    }

    fn invalid(&self, what: String) -> ScenarioError {
        ScenarioError::Invalid {
            file: self.origin.display().to_string(),
            what,
        }
    }

    fn validate(&self) -> Result<(), ScenarioError> {
        let s = &self.scenario;
        if !(s.dt_s.is_finite() && s.dt_s > 0.0 && s.dt_s <= 0.1) {
            return Err(self.invalid(format!("dt_s = {} must be in (0, 0.1] s", s.dt_s)));
        }
        if !(s.duration_s.is_finite() && s.duration_s > 0.0) {
            return Err(self.invalid(format!("duration_s = {} must be > 0", s.duration_s)));
        }
        if let Some(b) = s.blend_s
            && !(b.is_finite() && b >= 0.0)
        {
            return Err(self.invalid(format!("blend_s = {b} must be ≥ 0")));
        }
        if let Some(p) = &s.protocol
            && !(p.state_period_s.is_finite() && p.state_period_s > 0.0)
        {
            return Err(self.invalid(format!(
                "protocol.state_period_s = {} must be > 0",
                p.state_period_s
            )));
        }
        if let Some(p) = &s.protocol {
            for (name, c) in &p.conditions {
                c.validate(&format!("protocol.conditions[{name}]"))
                    .map_err(|e| self.invalid(e))?;
            }
        }
        for (i, l) in s.controller.force_limit.iter().enumerate() {
            if !(l.is_finite() && *l > 0.0) {
                return Err(self.invalid(format!("controller.force_limit[{i}] = {l} must be > 0")));
            }
        }
        if s.log.every_n_steps == 0 {
            return Err(self.invalid("log.every_n_steps must be ≥ 1".into()));
        }
        for e in &s.events {
            if !(e.at_s.is_finite() && e.at_s >= 0.0) {
                return Err(self.invalid(format!("event at_s = {} must be ≥ 0", e.at_s)));
            }
        }
        s.environment
            .validate()
            .map_err(|e| self.invalid(e.to_string()))?;
        Ok(())
    }
}

fn resolve_vessel(
    v: &VesselRef,
    base: &Path,
    origin: &Path,
) -> Result<VesselParams, ScenarioError> {
    let invalid = |what: String| ScenarioError::Invalid {
        file: origin.display().to_string(),
        what,
    };
    let p = match v {
        VesselRef::Builtin(name) => {
            VesselParams::builtin(name).map_err(|e| invalid(e.to_string()))?
        }
        VesselRef::File(rel) => load_vessel_file(&base.join(rel))?,
    };
    p.validate().map_err(|e| invalid(e.to_string()))?;
    Ok(p)
}

/// Load a vessel file (`Params(..)` or `FroudeScaled(..)`), resolving a scaled base.
pub fn load_vessel_file(path: &Path) -> Result<VesselParams, ScenarioError> {
    let spec: VesselSpec = ronfile::load(path)?;
    let invalid = |what: String| ScenarioError::Invalid {
        file: path.display().to_string(),
        what,
    };
    match spec {
        VesselSpec::Params(p) => {
            p.validate().map_err(|e| invalid(e.to_string()))?;
            Ok(p)
        }
        VesselSpec::FroudeScaled {
            base,
            length_m,
            name,
        } => {
            if !(length_m.is_finite() && length_m > 0.0) {
                return Err(invalid(format!("length_m = {length_m} must be > 0")));
            }
            let b = match VesselParams::builtin(&base) {
                Ok(b) => b,
                Err(_) => load_vessel_file(&path.parent().unwrap_or(Path::new(".")).join(&base))?,
            };
            let mut p = b.froude_scaled(length_m);
            p.name = name;
            Ok(p)
        }
    }
}
