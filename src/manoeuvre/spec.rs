//! Manoeuvre specs in RON and the validated library loaded from `automata/manoeuvres/*.ron`.
//!
//! A spec: `name` (= file stem), `kind`, `parameters` (the variant must match `kind`),
//! `pre_conditions` (all must hold when the command arrives), `invariants` (all must hold every
//! step), `termination` (when it holds the manoeuvre completes), `next` (the spec switched to on
//! completion; `None` = complete and stay), `blend_s` (blend time into this manoeuvre; `None` =
//! the supervisor's default, 0 = hard switch).

use super::ManoeuvreError;
use super::condition::Condition;
use super::generators::{AssembleParams, DpParams, RotateParams, SeparateParams};
use super::transitions::{CauseKind, transition_allowed};
use crate::types::{ManoeuvreCommand, ManoeuvreKind, ModuleId, ResolvedCommand, SpecId};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Kind-specific parameters (the variant names the kind).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Parameters {
    /// Off: none.
    Off,
    /// DP.
    Dp(DpParams),
    /// Coordinated DP: none (the slot comes from the host).
    CoordinatedDp,
    /// Assemble.
    Assemble(AssembleParams),
    /// Separate.
    Separate(SeparateParams),
    /// RotateIntoWind.
    RotateIntoWind(RotateParams),
}

impl Parameters {
    /// The kind these parameters are for.
    pub fn kind(&self) -> ManoeuvreKind {
        match self {
            Parameters::Off => ManoeuvreKind::Off,
            Parameters::Dp(_) => ManoeuvreKind::Dp,
            Parameters::CoordinatedDp => ManoeuvreKind::CoordinatedDp,
            Parameters::Assemble(_) => ManoeuvreKind::Assemble,
            Parameters::Separate(_) => ManoeuvreKind::Separate,
            Parameters::RotateIntoWind(_) => ManoeuvreKind::RotateIntoWind,
        }
    }

    fn validate(&self) -> Result<(), String> {
        let pos = |n: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("parameters.{n} = {v} (must be finite and > 0)"))
            }
        };
        match self {
            Parameters::Off | Parameters::CoordinatedDp => Ok(()),
            Parameters::Dp(p) => match p.pose {
                Some(a) if a.iter().any(|x| !x.is_finite()) => {
                    Err(format!("parameters.pose = {a:?} (must be finite)"))
                }
                _ => Ok(()),
            },
            Parameters::Assemble(p) => {
                pos("standoff_m", p.standoff_m)?;
                pos("close_speed_m_per_s", p.close_speed_m_per_s)?;
                pos("align_pos_m", p.align_pos_m)?;
                pos("align_yaw_rad", p.align_yaw_rad)?;
                p.approach
                    .validate()
                    .map_err(|e| format!("parameters.approach.{e}"))?;
                if let Some(o) = p.berth_offset
                    && (o.iter().any(|x| !x.is_finite()) || o[0].hypot(o[1]) < 1e-9)
                {
                    return Err(format!(
                        "parameters.berth_offset = {o:?} (must be finite with a non-zero planar part)"
                    ));
                }
                Ok(())
            }
            Parameters::Separate(p) => {
                pos("standoff_m", p.standoff_m)?;
                p.limits
                    .validate()
                    .map_err(|e| format!("parameters.limits.{e}"))
            }
            Parameters::RotateIntoWind(p) => p
                .limits
                .validate()
                .map_err(|e| format!("parameters.limits.{e}")),
        }
    }
}

/// One manoeuvre definition, as written in RON.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManoeuvreSpec {
    /// Name, used by commands and `next` (must equal the file stem).
    pub name: String,
    /// Which of the six manoeuvres.
    pub kind: ManoeuvreKind,
    /// Kind-specific parameters; may be omitted for Off, Dp and CoordinatedDp.
    #[serde(default)]
    pub parameters: Option<Parameters>,
    /// All must hold for a command to be accepted (no `HeldFor`: there is no history yet).
    #[serde(default)]
    pub pre_conditions: Vec<Condition>,
    /// All must hold every step, else fall back to DP at the current pose.
    #[serde(default)]
    pub invariants: Vec<Condition>,
    /// When it holds the manoeuvre is complete.
    #[serde(default)]
    pub termination: Option<Condition>,
    /// Manoeuvre switched to on completion (`None`: raise Complete once and stay).
    #[serde(default)]
    pub next: Option<String>,
    /// Blend time into this manoeuvre (s); `None` = the supervisor's default; 0 = hard switch.
    #[serde(default)]
    pub blend_s: Option<f64>,
    /// Duration contract (`None`: none declared): what `flotilla check --timed` assumes and
    /// the onboard monitor checks (docs/model-checking.md, "Timed check").
    #[serde(default)]
    pub contract: Option<DurationContract>,
}

/// A manoeuvre's duration contract: `Complete` comes at least `min_s` and at most `max_s`
/// after the command, unless one of the stated early outcomes ends it first. A manoeuvre
/// still running at `max_s` has left its contract (the supervisor raises
/// `ContractExceeded`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DurationContract {
    /// Earliest completion after the command (s, ≥ 0).
    #[serde(default)]
    pub min_s: f64,
    /// Latest completion after the command (s, > `min_s`).
    pub max_s: f64,
    /// The outcomes that may end the manoeuvre before `Complete`, at any time up to
    /// `max_s` (default: both).
    #[serde(default = "both_outcomes")]
    pub early: Vec<EarlyOutcome>,
}

/// An outcome that may end a manoeuvre before it completes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum EarlyOutcome {
    /// The command (or its `next`) is refused.
    Refused,
    /// An invariant fails (the supervisor falls back to DP).
    InvariantViolated,
}

fn both_outcomes() -> Vec<EarlyOutcome> {
    vec![EarlyOutcome::Refused, EarlyOutcome::InvariantViolated]
}

impl DurationContract {
    /// Check the numbers: finite, `0 ≤ min_s < max_s`.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.min_s.is_finite() && self.min_s >= 0.0) {
            return Err(format!(
                "contract.min_s = {} (must be finite and ≥ 0)",
                self.min_s
            ));
        }
        if !(self.max_s.is_finite() && self.max_s > self.min_s) {
            return Err(format!(
                "contract.max_s = {} (must be finite and > min_s = {})",
                self.max_s, self.min_s
            ));
        }
        Ok(())
    }
}

/// A validated spec with its condition lists folded into `All` trees.
#[derive(Clone, Debug, PartialEq)]
pub struct CompiledSpec {
    /// The spec as written.
    pub spec: ManoeuvreSpec,
    /// Its parameters (defaults filled in).
    pub parameters: Parameters,
    /// `All(pre_conditions)`.
    pub pre: Condition,
    /// `All(invariants)`.
    pub invariants: Condition,
    /// The termination condition (its peers resolved to modules once the fleet is known;
    /// `spec.termination` keeps it as written).
    pub termination: Option<Condition>,
    /// Index of `next` in the library.
    pub next: Option<usize>,
    /// The file it came from.
    pub origin: PathBuf,
}

/// The validated set of manoeuvre specs, sorted by name (deterministic indices).
#[derive(Clone, Debug, PartialEq)]
pub struct ManoeuvreLibrary {
    specs: Vec<CompiledSpec>,
    off: usize,
    dp: usize,
}

impl ManoeuvreLibrary {
    /// Load every `*.ron` in `dir` (sorted by file name) and validate.
    pub fn load_dir(dir: &Path) -> Result<Self, ManoeuvreError> {
        let io = |source| ManoeuvreError::Io {
            path: dir.to_path_buf(),
            source,
        };
        let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(io)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "ron"))
            .collect();
        paths.sort();
        let mut specs = Vec::with_capacity(paths.len());
        for p in paths {
            let spec: ManoeuvreSpec = crate::ronfile::load(&p)?;
            let stem = p.file_stem().and_then(|s| s.to_str()).unwrap_or("");
            if spec.name != stem {
                return Err(ManoeuvreError::Spec {
                    file: p.clone(),
                    message: format!(
                        "name \"{}\" differs from the file stem \"{stem}\"",
                        spec.name
                    ),
                });
            }
            specs.push((spec, p));
        }
        Self::from_specs(specs)
    }

    /// Validate specs given with their origins (for errors). Needs specs named `off` (kind Off)
    /// and `dp` (kind Dp): the start state and the invariant fallback.
    pub fn from_specs(specs: Vec<(ManoeuvreSpec, PathBuf)>) -> Result<Self, ManoeuvreError> {
        let mut specs = specs;
        specs.sort_by(|a, b| a.0.name.cmp(&b.0.name));
        for w in specs.windows(2) {
            if w[0].0.name == w[1].0.name {
                return Err(ManoeuvreError::Spec {
                    file: w[1].1.clone(),
                    message: format!(
                        "duplicate manoeuvre name \"{}\" (also in {})",
                        w[1].0.name,
                        w[0].1.display()
                    ),
                });
            }
        }
        let names: Vec<String> = specs.iter().map(|s| s.0.name.clone()).collect();
        let kinds: Vec<ManoeuvreKind> = specs.iter().map(|s| s.0.kind).collect();
        let mut out = Vec::with_capacity(specs.len());
        for (spec, origin) in specs {
            let err = |message: String| ManoeuvreError::Spec {
                file: origin.clone(),
                message,
            };
            let c = compile(spec, &origin, &names, &kinds).map_err(err)?;
            out.push(c);
        }
        let find = |n: &str, k: ManoeuvreKind| {
            out.iter()
                .position(|s| s.spec.name == n && s.spec.kind == k)
                .ok_or_else(|| ManoeuvreError::Spec {
                    file: PathBuf::from("<library>"),
                    message: format!("a spec named \"{n}\" of kind {k:?} is required"),
                })
        };
        let off = find("off", ManoeuvreKind::Off)?;
        let dp = find("dp", ManoeuvreKind::Dp)?;
        Ok(Self {
            specs: out,
            off,
            dp,
        })
    }

    /// Index of the spec named `name`.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.specs
            .binary_search_by(|s| s.spec.name.as_str().cmp(name))
            .ok()
    }

    /// The id of the spec named `name`.
    pub fn id_of(&self, name: &str) -> Option<SpecId> {
        self.index_of(name).map(SpecId::from_index)
    }

    /// The id of the `dp` spec (start state and invariant fallback).
    pub fn dp_id(&self) -> SpecId {
        SpecId::from_index(self.dp)
    }

    /// The name of spec `id`.
    pub fn name(&self, id: SpecId) -> &str {
        &self.get(id.index()).spec.name
    }

    /// Resolve a command's names once: the spec by name, the target by `module_of` (the
    /// fleet's names). The error names what is unknown.
    pub fn resolve(
        &self,
        cmd: &ManoeuvreCommand,
        module_of: impl Fn(&str) -> Option<ModuleId>,
    ) -> Result<ResolvedCommand, String> {
        let spec = self
            .id_of(&cmd.manoeuvre)
            .ok_or_else(|| format!("unknown manoeuvre '{}'", cmd.manoeuvre))?;
        let target = match &cmd.target {
            None => None,
            Some(t) => Some(module_of(t).ok_or_else(|| format!("unknown target module '{t}'"))?),
        };
        Ok(ResolvedCommand {
            spec,
            target,
            offset: cmd.offset,
        })
    }

    /// The spec at `index` (never panics: indices come from this library; an out-of-range index gives
    /// the `dp` spec).
    pub fn get(&self, index: usize) -> &CompiledSpec {
        self.specs.get(index).unwrap_or(&self.specs[self.dp])
    }

    /// Resolve every peer the specs' conditions name (pre-conditions, invariants, termination)
    /// to its module with `module_of`, once, when the fleet is known; a name it does not know
    /// is an error naming the spec and the peer. See [`Condition::resolve_peers`].
    pub fn resolve_peers(
        &mut self,
        module_of: &impl Fn(&str) -> Option<ModuleId>,
    ) -> Result<(), ManoeuvreError> {
        for c in &mut self.specs {
            let named = |e: ManoeuvreError| match e {
                ManoeuvreError::UnknownPeer(p) => ManoeuvreError::Spec {
                    file: c.origin.clone(),
                    message: format!(
                        "spec '{}' names peer '{p}', which is not a module of the fleet",
                        c.spec.name
                    ),
                },
                e => e,
            };
            c.pre.resolve_peers(module_of).map_err(named)?;
            c.invariants.resolve_peers(module_of).map_err(named)?;
            if let Some(t) = &mut c.termination {
                t.resolve_peers(module_of).map_err(named)?;
            }
        }
        Ok(())
    }

    /// All specs, sorted by name.
    pub fn specs(&self) -> &[CompiledSpec] {
        &self.specs
    }

    /// Index of the `off` spec.
    pub fn off_index(&self) -> usize {
        self.off
    }

    /// Index of the `dp` spec (start state and invariant fallback).
    pub fn dp_index(&self) -> usize {
        self.dp
    }
}

fn compile(
    spec: ManoeuvreSpec,
    origin: &Path,
    names: &[String],
    kinds: &[ManoeuvreKind],
) -> Result<CompiledSpec, String> {
    if spec.name.trim().is_empty() {
        return Err("name is empty".into());
    }
    let parameters = match (&spec.parameters, spec.kind) {
        (Some(p), k) if p.kind() != k => {
            return Err(format!(
                "parameters are for {:?} but kind is {k:?}",
                p.kind()
            ));
        }
        (Some(p), _) => p.clone(),
        (None, ManoeuvreKind::Off) => Parameters::Off,
        (None, ManoeuvreKind::Dp) => Parameters::Dp(DpParams::default()),
        (None, ManoeuvreKind::CoordinatedDp) => Parameters::CoordinatedDp,
        (None, k) => return Err(format!("kind {k:?} needs parameters")),
    };
    parameters.validate()?;
    for (i, c) in spec.pre_conditions.iter().enumerate() {
        c.validate(&format!("pre_conditions[{i}]"))?;
        if c.has_timer() {
            return Err(format!(
                "pre_conditions[{i}]: HeldFor is not allowed in pre-conditions (they are checked once, when the command arrives)"
            ));
        }
    }
    let invariants = Condition::All {
        of: spec.invariants.clone(),
        enabled: true,
    };
    invariants.validate("invariants")?;
    if let Some(t) = &spec.termination {
        t.validate("termination")?;
    }
    let has_target = matches!(spec.kind, ManoeuvreKind::Assemble | ManoeuvreKind::Separate);
    let all_conds = spec
        .pre_conditions
        .iter()
        .chain(&spec.invariants)
        .chain(&spec.termination);
    if !has_target && all_conds.clone().any(Condition::uses_target) {
        return Err(format!(
            "a condition refers to peer Target, but {:?} has no target peer",
            spec.kind
        ));
    }
    if matches!(spec.kind, ManoeuvreKind::Off | ManoeuvreKind::Dp) && !spec.invariants.is_empty() {
        return Err(format!(
            "{:?} cannot have invariants (DP is the fallback of every invariant violation)",
            spec.kind
        ));
    }
    if let Some(b) = spec.blend_s
        && !(b.is_finite() && b >= 0.0)
    {
        return Err(format!("blend_s = {b} (must be finite and ≥ 0)"));
    }
    let next = match &spec.next {
        None => None,
        Some(n) => {
            let Some(i) = names.iter().position(|x| x == n) else {
                return Err(format!("next = \"{n}\": no manoeuvre spec of that name"));
            };
            if spec.termination.is_none() {
                return Err(format!("next = \"{n}\" without a termination condition"));
            }
            if !transition_allowed(spec.kind, kinds[i], CauseKind::Completed) {
                return Err(format!(
                    "next = \"{n}\": {:?} → {:?} on completion is not in the transition table",
                    spec.kind, kinds[i]
                ));
            }
            Some(i)
        }
    };
    if let Some(c) = &spec.contract {
        c.validate()?;
        if spec.termination.is_none() {
            return Err(
                "a contract needs a termination condition (it bounds when Complete comes)".into(),
            );
        }
    }
    if spec.kind == ManoeuvreKind::Off && spec.termination.is_some() {
        return Err("Off cannot have a termination condition".into());
    }
    Ok(CompiledSpec {
        pre: Condition::All {
            of: spec.pre_conditions.clone(),
            enabled: true,
        },
        invariants,
        termination: spec.termination.clone(),
        parameters,
        next,
        origin: origin.to_path_buf(),
        spec,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> ManoeuvreSpec {
        crate::ronfile::from_str(text, Path::new("t.ron")).unwrap()
    }
    fn base() -> Vec<(ManoeuvreSpec, PathBuf)> {
        vec![
            (parse("(name: \"off\", kind: Off)"), "off.ron".into()),
            (parse("(name: \"dp\", kind: Dp)"), "dp.ron".into()),
        ]
    }

    #[test]
    fn shipped_library_loads() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("automata/manoeuvres");
        let lib = ManoeuvreLibrary::load_dir(&dir).unwrap();
        let names: Vec<&str> = lib.specs().iter().map(|s| s.spec.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "assemble",
                "coordinated_dp",
                "dp",
                "off",
                "rotate_into_wind",
                "separate"
            ]
        );
        let a = lib.get(lib.index_of("assemble").unwrap());
        assert_eq!(a.next, lib.index_of("coordinated_dp"));
    }

    #[test]
    fn unknown_next_is_an_error_naming_file_and_value() {
        let mut s = base();
        s.push((
            parse("(name: \"sep\", kind: Separate, parameters: Separate((standoff_m: 5.0, limits: (max_speed_m_per_s: 0.2, max_accel_m_per_s2: 0.05, max_yaw_rate_rad_per_s: 0.05, min_duration_s: 1.0))), termination: TimeInManoeuvreAbove(s: 1.0), next: \"nowhere\")"),
            "sep.ron".into(),
        ));
        let e = ManoeuvreLibrary::from_specs(s).unwrap_err().to_string();
        assert!(e.starts_with("sep.ron: next = \"nowhere\""), "{e}");
    }

    #[test]
    fn bad_values_are_errors() {
        let cases = [
            ("(name: \"x\", kind: Dp, blend_s: -1.0)", "blend_s = -1"),
            ("(name: \"x\", kind: Assemble)", "needs parameters"),
            (
                "(name: \"x\", kind: Dp, parameters: Off)",
                "parameters are for Off",
            ),
            (
                "(name: \"x\", kind: Dp, invariants: [SpeedBelow(m_per_s: 1.0, yaw_rate_rad_per_s: 1.0)])",
                "cannot have invariants",
            ),
            (
                "(name: \"x\", kind: CoordinatedDp, pre_conditions: [CommsFresherThan(peer: Target, s: 1.0)])",
                "no target peer",
            ),
            (
                "(name: \"x\", kind: CoordinatedDp, pre_conditions: [HeldFor(condition: SpeedBelow(m_per_s: 1.0, yaw_rate_rad_per_s: 1.0), duration_s: 1.0)])",
                "HeldFor is not allowed",
            ),
            (
                "(name: \"x\", kind: CoordinatedDp, termination: TimeInManoeuvreAbove(s: 1.0), next: \"off\")",
                "not in the transition table",
            ),
            (
                "(name: \"x\", kind: Separate, parameters: Separate((standoff_m: 0.0, limits: (max_speed_m_per_s: 0.2, max_accel_m_per_s2: 0.05, max_yaw_rate_rad_per_s: 0.05, min_duration_s: 1.0))))",
                "parameters.standoff_m = 0",
            ),
        ];
        for (text, want) in cases {
            let mut s = base();
            s.push((parse(text), "x.ron".into()));
            let e = ManoeuvreLibrary::from_specs(s).unwrap_err().to_string();
            assert!(e.starts_with("x.ron: ") && e.contains(want), "{text}: {e}");
        }
    }

    #[test]
    fn parse_errors_carry_line_and_column() {
        let e = crate::ronfile::from_str::<ManoeuvreSpec>(
            "(\n  name: \"x\",\n  kind: Dp,\n  bogus: 1,\n)",
            Path::new("x.ron"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.starts_with("x.ron:4:"), "{e}");
    }

    #[test]
    fn missing_dp_is_an_error() {
        let s = vec![(
            parse("(name: \"off\", kind: Off)"),
            PathBuf::from("off.ron"),
        )];
        let e = ManoeuvreLibrary::from_specs(s).unwrap_err().to_string();
        assert!(e.contains("\"dp\""), "{e}");
    }
}
