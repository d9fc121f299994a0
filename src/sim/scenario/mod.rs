//! The scenario file: everything a run needs, in RON, reproducible from the file and its seed.
//! See `docs/scenarios.md`.

use crate::control::ControllerSpec;
use crate::formation::FleetSpec;
use crate::plant::sensor::SensorSpec;
use crate::plant::{EnvironmentSpec, VesselParams};
use crate::ronfile::{self, RonError};
use crate::types::ManoeuvreCommand;
use crate::units::{NonNegativeSeconds, PositiveSeconds};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

mod validate;
mod vessel;

pub use vessel::load_vessel_file;
use vessel::resolve_vessel;

/// Resource limits checked when a scenario is loaded (`docs/scenarios.md`, "Limits"). A file
/// beyond any of them is refused with an error naming the field, its value and the limit, so
/// that no input can make a run allocate without bound, hang or feed absurd numbers to the
/// plant or a plot.
pub mod limits {
    /// Most modules in a fleet.
    pub const MAX_FLEET_MODULES: usize = crate::formation::MAX_FLEET_MODULES;
    /// Most modules in a fleet with a protocol section (the network is all-pairs, and
    /// protocol module ids are bytes).
    pub const MAX_PROTOCOL_MODULES: usize = 255;
    /// Most simulation steps (`duration_s / dt_s`).
    pub const MAX_STEPS: u64 = 100_000_000;
    /// Most module-steps (`steps × modules`): bounds the run time of one file.
    pub const MAX_MODULE_STEPS: u64 = 10_000_000_000;
    /// Most log rows (`steps / log.every_n_steps × min(modules, log.max_modules)`); a row is
    /// 136 bytes, so the log stays under ~300 MB.
    pub const MAX_LOG_ROWS: u64 = 2_000_000;
    /// Smallest step (s).
    pub const MIN_DT_S: f64 = 1e-4;
    /// Largest step (s).
    pub const MAX_DT_S: f64 = 0.1;
    /// Longest simulated duration (s).
    pub const MAX_DURATION_S: f64 = 1e7;
    /// Largest |x|, |y| of any start pose or set point (m): plots and the plant stay in range.
    pub const MAX_COORD_M: f64 = crate::formation::MAX_COORD_M;
    /// Largest |value| of any float in a scenario file (and not NaN or infinite).
    pub const MAX_FLOAT: f64 = 1e9;
    /// Largest |value| of any float in a vessel file.
    pub const MAX_VESSEL_FLOAT: f64 = 1e15;
    /// Deepest chain of vessel files (`FroudeScaled` naming another file as its base).
    pub const MAX_VESSEL_DEPTH: usize = 8;
    /// Longest scenario name (bytes); the name is also the output folder.
    pub const MAX_NAME_LEN: usize = 128;
    /// Most timed events.
    pub const MAX_EVENTS: usize = 100_000;
}

/// Is `name` usable as one output-folder component: non-empty, at most
/// [`limits::MAX_NAME_LEN`] bytes, only letters, digits, `-`, `_`, `.`, not starting with `.`
/// (so never `..`, an absolute path or a separator)?
pub fn safe_name(name: &str) -> Result<(), String> {
    if name.is_empty() {
        return Err("must not be empty".into());
    }
    if name.len() > limits::MAX_NAME_LEN {
        return Err(format!(
            "is {} bytes long, at most {}",
            name.len(),
            limits::MAX_NAME_LEN
        ));
    }
    if name.starts_with('.') {
        return Err("must not start with '.'".into());
    }
    if let Some(c) = name
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.')))
    {
        return Err(format!(
            "contains {c:?}: only letters, digits, '-', '_' and '.' (it names output files and folders)"
        ));
    }
    Ok(())
}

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
        /// Duration (s), ≥ 0.
        duration_s: NonNegativeSeconds,
        /// Load [N, N, N·m].
        load: [f64; 3],
    },
    /// Mark thruster `index` failed (allocation uses the rest). Needs `thrusters` and an
    /// index below the thruster count.
    FailThruster(usize),
    /// Restore thruster `index`.
    RestoreThruster(usize),
    /// Thruster `index` jams for good at its present thrust and angle (a stuck azimuth and
    /// pitch). The module's health monitor reports it failed, so the allocator carries on with
    /// the others; the stuck thruster's force acts on the hull as a disturbance the DSC absorbs.
    /// Needs `thrusters` and an index below the thruster count.
    StuckThruster(usize),
    /// Fail one thruster drawn at random (uniform over the module's thrusters) at a time drawn
    /// uniformly in [`from_s`, `to_s`]; both draws come from the scenario seed and the module
    /// index, so the run stays reproducible from file + seed. `at_s` is ignored (use 0).
    FailRandomThruster {
        /// Earliest failure time (s).
        from_s: f64,
        /// Latest failure time (s), ≥ `from_s`.
        to_s: f64,
    },
    /// A sensor fault on the module's position/velocity reference for `duration_s` (s): the
    /// onboard measurement gate detects it and the estimator coasts (`docs/reliability.md`).
    SensorFault {
        /// What the sensor does.
        kind: crate::plant::sensor::SensorFaultKind,
        /// How long (s), ≥ 0.
        duration_s: NonNegativeSeconds,
    },
    /// An operator command to the module's protocol automaton.
    Operator(String),
    /// The module loses power for good: its onboard stack stops (no more commands, messages
    /// or state broadcasts), its thrusters spin down and the hull drifts. The other modules'
    /// failure detector declares it lost `protocol.lost_after_s` later (a `Lost` event for
    /// their automata). Under `flotilla fleet` the module's node process exits.
    PowerLoss,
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
    /// Period of the neighbour-state broadcast over the network (s), ≥ `dt_s`.
    #[serde(default = "default_state_period")]
    pub state_period_s: PositiveSeconds,
    /// How long after a module stops (a `PowerLoss` event) the others are told it is lost (s):
    /// the simulator's stand-in for a failure detector's lease (zenoh's liveliness tokens
    /// under `flotilla fleet`); at most 1e6 s.
    #[serde(default = "default_lost_after")]
    pub lost_after_s: NonNegativeSeconds,
    /// Named conditions for the automata's `Condition(name)` triggers, in the manoeuvre
    /// vocabulary, evaluated for each module on its own estimate (goal = its current set point).
    /// A name that is not defined never holds.
    #[serde(default)]
    pub conditions: std::collections::BTreeMap<String, crate::manoeuvre::Condition>,
}

fn default_state_period() -> PositiveSeconds {
    PositiveSeconds::new(0.1).expect("0.1 s is a positive duration")
}

fn default_lost_after() -> NonNegativeSeconds {
    NonNegativeSeconds::new(3.0).expect("3 s is a non-negative duration")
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
    /// The after-settling statistics of the summary (RMS/max position and yaw error) start no
    /// earlier than this instant (s, ≥ 0; default 0). The summary says which rule applied
    /// (`stats_window`) and from when (`stats_from_s`).
    #[serde(default)]
    pub stats_from_s: f64,
    /// ... and no earlier than this long after the settle instant (s, ≥ 0; default 0: from the
    /// settle instant, where the error is still at the band's edge by construction).
    #[serde(default)]
    pub stats_hold_s: f64,
}

impl Default for MetricsSpec {
    /// The paper's experimental figure: 2 cm in surge and sway, 1° in yaw.
    fn default() -> Self {
        Self {
            settle_pos_m: 0.02,
            settle_yaw_deg: 1.0,
            relative_from_s: 0.0,
            stats_from_s: 0.0,
            stats_hold_s: 0.0,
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
    /// Simulated duration (s), in [`dt_s`, [`limits::MAX_DURATION_S`]].
    pub duration_s: PositiveSeconds,
    /// Integration and control step (s), in [[`limits::MIN_DT_S`], [`limits::MAX_DT_S`]].
    pub dt_s: PositiveSeconds,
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
        /// Scenario file (with `:line:col` where the field was found in the text).
        file: String,
        /// What is wrong, with the value.
        what: String,
        /// The field's dotted path, when the error is about one field.
        field: Option<String>,
    },
}

/// The default scenario, embedded so `flotilla run` works from any directory.
pub const DEFAULT_SCENARIO: &str = include_str!("../../../examples/scenarios/fig9_docking.ron");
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
    /// Every limit of [`limits`] is checked here; range errors name the field, the value, the
    /// limit and, where it can be found, the line and column in `text`.
    pub fn from_str(text: &str, origin: &Path) -> Result<Self, ScenarioError> {
        let scenario: Scenario = ronfile::from_str(text, origin)?;
        let s = Self::from_scenario(scenario, origin).map_err(|e| match e {
            ScenarioError::Invalid {
                file,
                what,
                field: Some(field),
            } if file == origin.display().to_string() => {
                let file = match super::floats::locate(text, &field) {
                    Some((line, col)) => format!("{file}:{line}:{col}"),
                    None => file,
                };
                ScenarioError::Invalid {
                    file,
                    what,
                    field: Some(field),
                }
            }
            e => e,
        })?;
        Ok(s)
    }

    /// Check an already parsed scenario (e.g. one a campaign varied) as [`Self::from_str`]
    /// does; `origin` is where its relative paths resolve and what errors name.
    pub fn from_scenario(scenario: Scenario, origin: &Path) -> Result<Self, ScenarioError> {
        let base = origin.parent().unwrap_or(Path::new("."));
        // plain-number checks first: nothing below reads a NaN
        if let Some(b) = super::floats::first_bad_float(&scenario, limits::MAX_FLOAT) {
            return Err(ScenarioError::Invalid {
                file: origin.display().to_string(),
                what: format!(
                    "{} = {:?} must be finite with magnitude at most {:e}",
                    b.path,
                    b.value,
                    limits::MAX_FLOAT
                ),
                field: Some(b.path),
            });
        }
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
        let text = crate::ronfile::read_text(path).map_err(|source| RonError::Io {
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
            field: None,
        }
    }

    fn bad_field(&self, field: &str, what: String) -> ScenarioError {
        ScenarioError::Invalid {
            file: self.origin.display().to_string(),
            what: format!("{field} {what}"),
            field: Some(field.to_string()),
        }
    }

    /// Number of simulation steps the scenario asks for (valid scenarios only).
    pub fn steps(&self) -> u64 {
        (self.scenario.duration_s / self.scenario.dt_s).round() as u64
    }
}
