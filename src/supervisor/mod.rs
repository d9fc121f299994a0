//! The manoeuvre supervisor: a statig hierarchical state machine, one per module (§7 of the
//! paper: "only one manoeuvre is active at any given time").
//!
//! Semantics (see `docs/manoeuvres.md`):
//! - a command whose transition is not in [`TRANSITIONS`], whose generator cannot be
//!   built (unknown or silent target, no formation slot) or whose pre-conditions fail is
//!   **refused**: a [`SupervisorEvent::Refused`] naming the failing condition, state unchanged;
//! - an **invariant** violation falls back to DP at the current pose and raises
//!   [`SupervisorEvent::InvariantViolated`];
//! - **termination** raises [`SupervisorEvent::Complete`] (once) and switches to the spec's
//!   `next` (if its pre-conditions hold; else `Refused` for `next` and the manoeuvre stays);
//! - every switch raises [`SupervisorEvent::Switched`], is logged ([`SwitchRecord`]) in statig's
//!   `after_transition`, and is checked against the table: an unexpected one is an error;
//! - on every switch the reference blends from the old generator to the new one over the new
//!   spec's `blend_s` (quintic weight, C²); the DSC filter state is the host's and is not reset.

mod machine;

pub use crate::manoeuvre::transitions::{
    CauseKind, TRANSITIONS, transition_allowed, transition_table_dot,
};

use crate::manoeuvre::{ManoeuvreContext, ManoeuvreError, ManoeuvreLibrary};
use crate::types::{
    ManoeuvreKind, Reference, ResolvedCommand, SpecId, SupervisorEvent, SwitchCause,
};
use machine::{Event, Hsm, StepCtx};
use serde::{Deserialize, Serialize};
use statig::prelude::*;
use std::sync::Arc;

/// What the supervisor hands the host each step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Setpoint {
    /// η_d, η̇_d, η̈_d for the DSC (eq. 4), blended.
    pub reference: Reference,
    /// False in Off: the host must command no thrust.
    pub thrust_enabled: bool,
    /// True in the coordinated modes: the host applies the neighbour coupling L_r of eqs 17–19.
    pub coupling: bool,
    /// Formation rotation θ (rad): the host rotates the formation offsets δ_ij by θ
    /// (`math::rotate_offset`). Changed only by RotateIntoWind; sticky otherwise.
    pub formation_rotation_rad: f64,
    /// Kind of the active manoeuvre.
    pub kind: ManoeuvreKind,
    /// The active spec (name: [`Supervisor::active`]).
    pub spec: SpecId,
    /// True while a blend from the previous manoeuvre is in progress.
    pub blending: bool,
}

/// One manoeuvre switch, as recorded in `after_transition`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SwitchRecord {
    /// Simulation time (s).
    pub t_s: f64,
    /// Previous spec name.
    pub from: String,
    /// New spec name.
    pub to: String,
    /// Why.
    pub cause: SwitchCause,
}

/// Errors of the supervisor (bugs in the caller or the specs, not refusals).
#[derive(Debug, thiserror::Error)]
pub enum SupervisorError {
    /// A command names no spec of the library.
    #[error("no manoeuvre spec named '{0}'")]
    UnknownManoeuvre(String),
    /// A command carries a bad value.
    #[error("invalid command: {0}")]
    InvalidCommand(String),
    /// A transition happened that the declared table does not allow.
    #[error("unexpected transition {from} -> {to} (cause {cause:?}) not in the transition table")]
    UnexpectedTransition {
        /// From spec.
        from: String,
        /// To spec.
        to: String,
        /// The cause, if one was pending.
        cause: Option<SwitchCause>,
    },
    /// A condition or context error.
    #[error(transparent)]
    Manoeuvre(#[from] ManoeuvreError),
    /// The configuration is invalid.
    #[error("invalid supervisor config: {0}")]
    Config(String),
}

/// Where the supervisor starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum StartIn {
    /// Off (no thrust) until commanded.
    #[default]
    Off,
    /// DP at the pose of the first step (logged as an `off -> dp` command switch at t₀).
    Dp,
}

/// Supervisor configuration.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupervisorConfig {
    /// Blend time for specs without `blend_s` (s), ≥ 0 (0 = hard switch).
    pub default_blend_s: f64,
    /// Blend time for every switch, overriding the specs' `blend_s` (s), ≥ 0; `None` = use the
    /// specs'. The scenario's single knob: `Some(0.0)` makes every switch hard.
    #[serde(default)]
    pub blend_override_s: Option<f64>,
    /// Starting state.
    #[serde(default)]
    pub start: StartIn,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            default_blend_s: 3.0,
            blend_override_s: None,
            start: StartIn::Off,
        }
    }
}

/// A refused command: when, what, and the pre-condition that failed (run summaries).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Refusal {
    /// Simulation time (s).
    pub t_s: f64,
    /// The manoeuvre that was commanded.
    pub manoeuvre: String,
    /// The failing pre-condition, rendered readably.
    pub condition: String,
}

/// A manoeuvre that ran past its duration contract (run summaries, the replay viewer).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContractRecord {
    /// Simulation time it was raised (s).
    pub t_s: f64,
    /// The manoeuvre.
    pub manoeuvre: String,
    /// When it started (s).
    pub started_s: f64,
    /// The contract's `max_s` (s).
    pub max_s: f64,
}

/// The running manoeuvre's contract, watched.
#[derive(Clone, Copy, Debug)]
struct ContractWatch {
    spec: usize,
    started_s: f64,
    max_s: f64,
    raised: bool,
}

/// One module's manoeuvre supervisor.
pub struct Supervisor {
    sm: StateMachine<Hsm>,
    start_cmd: Option<ResolvedCommand>,
    refusals: Vec<Refusal>,
    watch: Option<ContractWatch>,
    exceeded: Vec<ContractRecord>,
}

impl Supervisor {
    /// A supervisor over `library`.
    pub fn new(
        library: Arc<ManoeuvreLibrary>,
        config: SupervisorConfig,
    ) -> Result<Self, SupervisorError> {
        if !(config.default_blend_s.is_finite() && config.default_blend_s >= 0.0) {
            return Err(SupervisorError::Config(format!(
                "default_blend_s = {} (must be finite and ≥ 0)",
                config.default_blend_s
            )));
        }
        if let Some(b) = config.blend_override_s
            && !(b.is_finite() && b >= 0.0)
        {
            return Err(SupervisorError::Config(format!(
                "blend_override_s = {b} (must be finite and ≥ 0)"
            )));
        }
        let start_cmd = match config.start {
            StartIn::Off => None,
            StartIn::Dp => Some(ResolvedCommand {
                spec: library.dp_id(),
                target: None,
                offset: None,
            }),
        };
        Ok(Self {
            sm: Hsm::new(library, config.default_blend_s, config.blend_override_s).state_machine(),
            start_cmd,
            refusals: Vec::new(),
            watch: None,
            exceeded: Vec::new(),
        })
    }

    /// One control step: apply `commands` in order, evaluate invariants and termination, and
    /// return the set point. Events are appended to `events` (not cleared; reuse the Vec).
    pub fn step(
        &mut self,
        ctx: &ManoeuvreContext<'_>,
        commands: &[ResolvedCommand],
        events: &mut Vec<SupervisorEvent>,
    ) -> Result<Setpoint, SupervisorError> {
        ctx.validate()?;
        let first = events.len();
        let out = self.step_inner(ctx, commands, events);
        self.watch_contract(ctx.t_s, events, first);
        for e in &events[first..] {
            if let SupervisorEvent::Refused { spec, condition } = e {
                // the record is the edge: the spec's name rendered here, once per refusal
                self.refusals.push(Refusal {
                    t_s: ctx.t_s,
                    manoeuvre: self.library().name(*spec).to_string(),
                    condition: condition.clone(),
                });
            }
        }
        out
    }

    fn step_inner(
        &mut self,
        ctx: &ManoeuvreContext<'_>,
        commands: &[ResolvedCommand],
        events: &mut Vec<SupervisorEvent>,
    ) -> Result<Setpoint, SupervisorError> {
        let mut sc = StepCtx {
            ctx,
            events,
            out: Setpoint {
                reference: Reference::hold(ctx.eta),
                thrust_enabled: false,
                coupling: false,
                formation_rotation_rad: 0.0,
                kind: ManoeuvreKind::Off,
                spec: SpecId::from_index(0),
                blending: false,
            },
            error: None,
            output_done: false,
        };
        if let Some(c) = self.start_cmd.take() {
            self.sm.handle_with_context(&Event::Command(&c), &mut sc);
            if let Some(e) = sc.error.take() {
                return Err(e);
            }
        }
        for c in commands {
            self.sm.handle_with_context(&Event::Command(c), &mut sc);
            if let Some(e) = sc.error.take() {
                return Err(e);
            }
        }
        // Tick and Output in one dispatch; Output again only if the Tick switched manoeuvre
        self.sm.handle_with_context(&Event::Step, &mut sc);
        if let Some(e) = sc.error.take() {
            return Err(e);
        }
        if !sc.output_done {
            self.sm.handle_with_context(&Event::Output, &mut sc);
            if let Some(e) = sc.error.take() {
                return Err(e);
            }
        }
        Ok(sc.out)
    }

    /// The contract monitor: a switch starts watching the new spec's contract (if it has
    /// one); a spec still active at `max_s` after it started raises
    /// [`SupervisorEvent::ContractExceeded`], once.
    fn watch_contract(&mut self, t_s: f64, events: &mut Vec<SupervisorEvent>, first: usize) {
        for e in &events[first..] {
            if let SupervisorEvent::Switched { to, .. } = e {
                let lib = &self.sm.inner().lib;
                self.watch = lib
                    .get(to.index())
                    .spec
                    .contract
                    .as_ref()
                    .map(|c| ContractWatch {
                        spec: to.index(),
                        started_s: t_s,
                        max_s: c.max_s,
                        raised: false,
                    });
            }
        }
        let active = self.sm.inner().active_spec;
        if let Some(w) = &mut self.watch
            && !w.raised
            && w.spec == active
            && t_s - w.started_s >= w.max_s
        {
            w.raised = true;
            events.push(SupervisorEvent::ContractExceeded {
                spec: crate::types::SpecId::from_index(w.spec),
                elapsed_s: t_s - w.started_s,
            });
            let name = self.sm.inner().lib.get(w.spec).spec.name.clone();
            self.exceeded.push(ContractRecord {
                t_s,
                manoeuvre: name,
                started_s: w.started_s,
                max_s: w.max_s,
            });
        }
    }

    /// Every manoeuvre that ran past its contract so far.
    pub fn contracts_exceeded(&self) -> &[ContractRecord] {
        &self.exceeded
    }

    /// Name of the active spec.
    pub fn active(&self) -> &str {
        let h = self.sm.inner();
        &h.lib.get(h.active_spec).spec.name
    }

    /// Kind of the active manoeuvre.
    pub fn active_kind(&self) -> ManoeuvreKind {
        self.sm.inner().active_kind
    }

    /// Every refused command so far, with the failing pre-condition.
    pub fn refusals(&self) -> &[Refusal] {
        &self.refusals
    }

    /// Every switch so far.
    pub fn switch_log(&self) -> &[SwitchRecord] {
        &self.sm.inner().log
    }

    /// The spec library.
    pub fn library(&self) -> &ManoeuvreLibrary {
        &self.sm.inner().lib
    }
}
