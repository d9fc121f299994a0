//! The statig hierarchical state machine behind [`super::Supervisor`].
//!
//! ```text
//! top
//! ├── off                                  (no thrust)
//! └── engaged                              (thrust on; handles every command: abort to off/dp, ...)
//!     ├── dp
//!     ├── assemble
//!     ├── separate
//!     └── coordinated                      (neighbour coupling of eqs 17–19 on)
//!         ├── coordinated_dp
//!         └── rotate_into_wind
//! ```
//!
//! Each leaf owns an [`Active`] as state-local data: its spec index, its typed generator, its
//! target peer and berth, and the `HeldFor` timers of its invariants and termination. Per step,
//! in order: every `Command`, then one `Step`: the tick (invariants, then termination) and, if
//! it did not switch, the output (reference + blend; superstates add the thrust and coupling
//! flags on the way up); after a switch the new state gets an `Output` of its own.

#![allow(missing_docs)] // statig generates the `State`/`Superstate` enums.

use super::{Setpoint, SupervisorError, SwitchRecord};
use crate::manoeuvre::condition::{EvalEnv, Timers, compose};
use crate::manoeuvre::generators::{
    AssembleGen, Generate, Generator, HoldGen, OffGen, RotateGen, SeparateGen,
};
use crate::manoeuvre::reference::Blend;
use crate::manoeuvre::spec::Parameters;
use crate::manoeuvre::transitions::{CauseKind, transition_allowed};
use crate::manoeuvre::{ManoeuvreContext, ManoeuvreLibrary};
use crate::math::Vec3;
use crate::types::{
    ManoeuvreKind, ModuleId, Reference, ResolvedCommand, SpecId, SupervisorEvent, SwitchCause,
};
use statig::prelude::*;
use std::sync::Arc;

/// Sentinel spec index of the initial Off state (resolved to the library's `off`).
const INITIAL_OFF: usize = usize::MAX;

/// Events into the machine.
pub(crate) enum Event<'a> {
    /// A command from a protocol automaton or an operator.
    Command(&'a ResolvedCommand),
    /// Evaluate invariants and termination (the tick), then, if they changed nothing, produce
    /// the set point, in one dispatch (one walk through the machine a step instead of two). A
    /// tick that transitions (or fails) leaves [`StepCtx::output_done`] false, and the caller
    /// sends `Output` to the new state.
    Step,
    /// Produce the set point.
    Output,
}

/// The per-step context handed to statig.
pub(crate) struct StepCtx<'a> {
    pub ctx: &'a ManoeuvreContext<'a>,
    pub events: &'a mut Vec<SupervisorEvent>,
    pub out: Setpoint,
    pub error: Option<SupervisorError>,
    /// Set when a state produced this step's set point (`Output`, or `Step` without a
    /// transition).
    pub output_done: bool,
}

/// State-local data of an active manoeuvre.
#[derive(Clone, Debug, PartialEq)]
pub struct Active<G> {
    pub spec: usize,
    pub generator: G,
    /// The target peer, by module (resolved when the manoeuvre was built).
    pub target: Option<ModuleId>,
    pub berth: Vec3,
    pub inv: Timers,
    pub term: Timers,
    pub completed: bool,
}

impl<G> Active<G> {
    fn new(spec: usize, generator: G, target: Option<ModuleId>, berth: Vec3) -> Self {
        Self {
            spec,
            generator,
            target,
            berth,
            inv: Timers::default(),
            term: Timers::default(),
            completed: false,
        }
    }
}

/// What the blend keeps of the previous manoeuvre.
#[derive(Clone, Debug)]
enum OldRef {
    /// The previous generator, still running.
    Gen(Generator),
    /// A snapshot (p₀, v₀, a₀) of the last output at `t`, continued as a C² stop over `h` s:
    /// p₀ + v₀·g₁(τ) + a₀·g₂(τ), see [`braking`]. Used when the previous manoeuvre was itself
    /// still blending, or was Off.
    Snapshot { r: Reference, t: f64, h: f64 },
}

/// The braking continuation of a snapshot over horizon `h`, x = min(τ/h, 1):
/// g₁ = h(x − x³ + x⁴/2) (g₁' = 1 − 3x² + 2x³ falls from 1 to 0, g₁'' = 0 at both ends),
/// g₂ = h²(x²/2 − x³ + 3x⁴/4 − x⁵/5) (g₂'' = (1 − x)²(1 − 4x) from 1 to 0, g₂' = 0 at both ends).
/// Returns (g₁, g₁', g₁'', g₂, g₂', g₂''). The continuation matches position, velocity and
/// acceleration at τ = 0 and comes to rest at τ = h (travel v₀·h/2 + a₀·h²/20).
pub(crate) fn braking(tau: f64, h: f64) -> [f64; 6] {
    if h <= 0.0 {
        return [0.0; 6];
    }
    let x = (tau / h).clamp(0.0, 1.0);
    let (x2, x3) = (x * x, x * x * x);
    [
        h * (x - x3 + 0.5 * x2 * x2),
        1.0 - 3.0 * x2 + 2.0 * x3,
        (-6.0 * x + 6.0 * x2) / h,
        h * h * (0.5 * x2 - x3 + 0.75 * x2 * x2 - 0.2 * x2 * x3),
        h * (x - 3.0 * x2 + 3.0 * x3 - x2 * x2),
        1.0 - 6.0 * x + 9.0 * x2 - 4.0 * x3,
    ]
}

impl OldRef {
    fn sample(&mut self, ctx: &ManoeuvreContext<'_>) -> Reference {
        match self {
            OldRef::Gen(g) => g.reference(ctx),
            OldRef::Snapshot { r, t, h } => {
                let [g1, g1d, g1dd, g2, g2d, g2dd] = braking(ctx.t_s - *t, *h);
                let p = r.eta + r.eta_dot * g1 + r.eta_ddot * g2;
                Reference {
                    eta: Vec3::new(p.x, p.y, crate::math::wrap_angle(p.z)),
                    eta_dot: r.eta_dot * g1d + r.eta_ddot * g2d,
                    eta_ddot: r.eta_dot * g1dd + r.eta_ddot * g2dd,
                }
            }
        }
    }
}

/// Shared storage of the machine.
pub(crate) struct Hsm {
    pub lib: Arc<ManoeuvreLibrary>,
    pub default_blend_s: f64,
    pub blend_override_s: Option<f64>,
    pub log: Vec<SwitchRecord>,
    pending: Option<SwitchCause>,
    pub active_spec: usize,
    pub active_kind: ManoeuvreKind,
    /// The target peer of the active manoeuvre (a repeated command compares against it).
    active_target: Option<ModuleId>,
    entered_t: f64,
    blend: Option<(Blend, OldRef)>,
    last_output: Option<(Reference, f64)>,
    theta: f64,
}

impl Hsm {
    pub fn new(
        lib: Arc<ManoeuvreLibrary>,
        default_blend_s: f64,
        blend_override_s: Option<f64>,
    ) -> Self {
        let off = lib.off_index();
        Self {
            lib,
            default_blend_s,
            blend_override_s,
            log: Vec::with_capacity(64),
            pending: None,
            active_spec: off,
            active_kind: ManoeuvreKind::Off,
            active_target: None,
            entered_t: 0.0,
            blend: None,
            last_output: None,
            theta: 0.0,
        }
    }

    fn resolve(&self, spec: usize) -> usize {
        if spec == INITIAL_OFF {
            self.lib.off_index()
        } else {
            spec
        }
    }
}

#[state_machine(
    initial = "State::off(Active::new(INITIAL_OFF, OffGen::default(), None, Vec3::zeros()))",
    state(derive(Debug, Clone)),
    after_transition = "Self::after_transition"
)]
impl Hsm {
    /// Off: no thrust; accepts commands through the table.
    #[state]
    fn off(
        &mut self,
        m: &mut Active<OffGen>,
        context: &mut StepCtx<'_>,
        event: &Event<'_>,
    ) -> Outcome<State> {
        match event {
            Event::Command(c) => self.command(c, context),
            Event::Output | Event::Step => {
                self.output(m, context);
                Handled
            }
        }
    }

    /// Engaged: every thrusting mode. Handles commands for all of them (abort to Off or DP is a
    /// command like any other, checked against the table).
    #[superstate]
    fn engaged(&mut self, context: &mut StepCtx<'_>, event: &Event<'_>) -> Outcome<State> {
        match event {
            Event::Command(c) => self.command(c, context),
            Event::Output | Event::Step => {
                context.out.thrust_enabled = true;
                Handled
            }
        }
    }

    /// Coordinated: modes that use the neighbour coupling (eqs 17–19).
    #[superstate(superstate = "engaged")]
    fn coordinated(context: &mut StepCtx<'_>, event: &Event<'_>) -> Outcome<State> {
        if let Event::Output | Event::Step = event {
            context.out.coupling = true;
        }
        Super
    }

    #[state(superstate = "engaged")]
    fn dp(
        &mut self,
        m: &mut Active<HoldGen>,
        context: &mut StepCtx<'_>,
        event: &Event<'_>,
    ) -> Outcome<State> {
        self.leaf(m, context, event)
    }

    #[state(superstate = "engaged")]
    fn assemble(
        &mut self,
        m: &mut Active<AssembleGen>,
        context: &mut StepCtx<'_>,
        event: &Event<'_>,
    ) -> Outcome<State> {
        self.leaf(m, context, event)
    }

    #[state(superstate = "engaged")]
    fn separate(
        &mut self,
        m: &mut Active<SeparateGen>,
        context: &mut StepCtx<'_>,
        event: &Event<'_>,
    ) -> Outcome<State> {
        self.leaf(m, context, event)
    }

    #[state(superstate = "coordinated")]
    fn coordinated_dp(
        &mut self,
        m: &mut Active<HoldGen>,
        context: &mut StepCtx<'_>,
        event: &Event<'_>,
    ) -> Outcome<State> {
        self.leaf(m, context, event)
    }

    #[state(superstate = "coordinated")]
    fn rotate_into_wind(
        &mut self,
        m: &mut Active<RotateGen>,
        context: &mut StepCtx<'_>,
        event: &Event<'_>,
    ) -> Outcome<State> {
        self.leaf(m, context, event)
    }
}

/// The parts of a state conditions are evaluated against.
struct Parts {
    spec: usize,
    kind: ManoeuvreKind,
    goal: Vec3,
    target: Option<ModuleId>,
    berth: Vec3,
}

impl State {
    fn parts(&self) -> Parts {
        fn p<G: Generate>(kind: ManoeuvreKind, m: &Active<G>) -> Parts {
            Parts {
                spec: m.spec,
                kind,
                goal: m.generator.goal(),
                target: m.target,
                berth: m.berth,
            }
        }
        match self {
            State::Off { m } => p(ManoeuvreKind::Off, m),
            State::Dp { m } => p(ManoeuvreKind::Dp, m),
            State::Assemble { m } => p(ManoeuvreKind::Assemble, m),
            State::Separate { m } => p(ManoeuvreKind::Separate, m),
            State::CoordinatedDp { m } => p(ManoeuvreKind::CoordinatedDp, m),
            State::RotateIntoWind { m } => p(ManoeuvreKind::RotateIntoWind, m),
        }
    }

    fn generator(&self) -> Option<Generator> {
        match self {
            State::Off { .. } => None,
            State::Dp { m } | State::CoordinatedDp { m } => Some(Generator::Hold(m.generator)),
            State::Assemble { m } => Some(Generator::Assemble(m.generator.clone())),
            State::Separate { m } => Some(Generator::Separate(m.generator)),
            State::RotateIntoWind { m } => Some(Generator::Rotate(m.generator)),
        }
    }
}

fn refuse(context: &mut StepCtx<'_>, spec: SpecId, condition: String) -> Outcome<State> {
    context
        .events
        .push(SupervisorEvent::Refused { spec, condition });
    Handled
}

impl Hsm {
    /// A command: table check, generator construction, pre-conditions; refused with a reason or
    /// accepted as a transition.
    fn command(&mut self, cmd: &ResolvedCommand, context: &mut StepCtx<'_>) -> Outcome<State> {
        let lib = self.lib.clone();
        let idx = cmd.spec.index();
        if idx >= lib.specs().len() {
            context.error = Some(SupervisorError::UnknownManoeuvre(format!(
                "spec #{idx} (the library has {})",
                lib.specs().len()
            )));
            return Handled;
        }
        let name = lib.name(cmd.spec);
        if let Some(o) = cmd.offset
            && o.iter().any(|x| !x.is_finite())
        {
            context.error = Some(SupervisorError::InvalidCommand(format!(
                "{name}: offset {o:?} is not finite"
            )));
            return Handled;
        }
        let spec = lib.get(idx);
        let to = spec.spec.kind;
        // The manoeuvre already running, commanded again (same spec, no new offset, the same
        // target or none): accepted, nothing changes. DP re-holds at the current pose instead
        // (its own table row). Issue 24: every docking run used to record a harmless
        // `coordinated_dp -> coordinated_dp` refusal.
        if idx == self.active_spec
            && to != ManoeuvreKind::Dp
            && cmd.offset.is_none()
            && cmd.target.is_none_or(|t| Some(t) == self.active_target)
        {
            return Handled;
        }
        if !transition_allowed(self.active_kind, to, CauseKind::Command) {
            return refuse(
                context,
                cmd.spec,
                format!(
                    "transition {} -> {} by command is not in the transition table",
                    self.active_kind.name(),
                    to.name()
                ),
            );
        }
        let candidate = match self.build(idx, Some(cmd), context.ctx) {
            Ok(s) => s,
            Err(reason) => return refuse(context, cmd.spec, reason),
        };
        let verdict = {
            let parts = candidate.parts();
            let env = EvalEnv {
                ctx: context.ctx,
                time_in_manoeuvre_s: 0.0,
                goal: parts.goal,
                target: parts.target,
                berth_offset: parts.berth,
            };
            let mut timers = Timers::default();
            spec.pre.evaluate(&env, &mut timers).and_then(|ok| {
                if ok {
                    Ok(None)
                } else {
                    spec.pre.explain(&env, &timers)
                }
            })
        };
        match verdict {
            Err(e) => {
                context.error = Some(e.into());
                Handled
            }
            Ok(Some(why)) => refuse(context, cmd.spec, why),
            Ok(None) => {
                self.pending = Some(SwitchCause::Command);
                Transition(candidate)
            }
        }
    }

    /// Build the state for spec `idx` (a command may give target and offset). `Err` is the
    /// reason to refuse.
    fn build(
        &self,
        idx: usize,
        cmd: Option<&ResolvedCommand>,
        ctx: &ManoeuvreContext<'_>,
    ) -> Result<State, String> {
        let spec = self.lib.get(idx);
        let name = &spec.spec.name;
        let offset = cmd.and_then(|c| c.offset).map(Vec3::from);
        let target_of = |default: &Option<String>| -> Result<(ModuleId, Vec3), String> {
            let view = match (cmd.and_then(|c| c.target), default) {
                (Some(m), _) => ctx
                    .peer_module(m)
                    .ok_or_else(|| format!("{name}: module #{m} is not a neighbour"))?,
                (None, Some(t)) => ctx
                    .peer(t)
                    .ok_or_else(|| format!("{name}: unknown peer '{t}'"))?,
                (None, None) => return Err(format!("{name}: no target peer given")),
            };
            let t = view.name;
            let st = view
                .state
                .ok_or_else(|| format!("{name}: nothing received from peer '{t}'"))?;
            Ok((view.module, st.eta))
        };
        let e = |err: crate::manoeuvre::ManoeuvreError| format!("{name}: {err}");
        Ok(match &spec.parameters {
            Parameters::Off => State::off(Active::new(idx, OffGen::default(), None, Vec3::zeros())),
            Parameters::Dp(p) => {
                let pose = offset.or(p.pose.map(Vec3::from)).unwrap_or(ctx.eta);
                State::dp(Active::new(idx, HoldGen { pose }, None, Vec3::zeros()))
            }
            Parameters::CoordinatedDp => {
                let slot = ctx
                    .slot
                    .ok_or_else(|| format!("{name}: module has no formation slot"))?;
                let frame = Vec3::new(slot.centroid.x, slot.centroid.y, slot.heading_rad);
                let pose = compose(&frame, &slot.offset);
                State::coordinated_dp(Active::new(idx, HoldGen { pose }, None, Vec3::zeros()))
            }
            Parameters::Assemble(p) => {
                let (t, pose) = target_of(&p.target)?;
                let berth = offset
                    .or(p.berth_offset.map(Vec3::from))
                    .ok_or_else(|| format!("{name}: no berth offset given"))?;
                let g = AssembleGen::new(ctx, t, pose, berth, p).map_err(e)?;
                State::assemble(Active::new(idx, g, Some(t), berth))
            }
            Parameters::Separate(p) => {
                let (t, pose) = target_of(&p.target)?;
                let g = SeparateGen::new(ctx, pose, p).map_err(e)?;
                State::separate(Active::new(idx, g, Some(t), Vec3::zeros()))
            }
            Parameters::RotateIntoWind(p) => {
                let g = RotateGen::new(ctx, self.theta, p).map_err(e)?;
                State::rotate_into_wind(Active::new(idx, g, None, Vec3::zeros()))
            }
        })
    }

    /// Leaf behaviour shared by every engaged manoeuvre.
    fn leaf<G: Generate>(
        &mut self,
        m: &mut Active<G>,
        context: &mut StepCtx<'_>,
        event: &Event<'_>,
    ) -> Outcome<State> {
        match event {
            Event::Command(_) => Super,
            Event::Output => {
                self.output(m, context);
                Super
            }
            Event::Step => match self.tick(m, context) {
                // no transition and no error: the set point from this state, as `Output`
                Handled if context.error.is_none() => {
                    self.output(m, context);
                    Super
                }
                other => other,
            },
        }
    }

    /// Invariants (violation → DP at the current pose), then termination (→ Complete, `next`).
    fn tick<G: Generate>(
        &mut self,
        m: &mut Active<G>,
        context: &mut StepCtx<'_>,
    ) -> Outcome<State> {
        let lib = &*self.lib; // a borrow: cloning the shared Arc each tick made threads contend
        let spec = lib.get(m.spec);
        let ctx = context.ctx;
        let env = EvalEnv {
            ctx,
            time_in_manoeuvre_s: ctx.t_s - self.entered_t,
            goal: m.generator.goal(),
            target: m.target,
            berth_offset: m.berth,
        };
        let inv = spec.invariants.evaluate(&env, &mut m.inv).and_then(|ok| {
            if ok {
                Ok(None)
            } else {
                spec.invariants.explain(&env, &m.inv)
            }
        });
        match inv {
            Err(e) => {
                context.error = Some(e.into());
                return Handled;
            }
            Ok(Some(why)) => {
                context.events.push(SupervisorEvent::InvariantViolated {
                    spec: SpecId::from_index(m.spec),
                    condition: why.clone(),
                });
                self.pending = Some(SwitchCause::InvariantViolated(why));
                let dp = lib.dp_index();
                return Transition(State::dp(Active::new(
                    dp,
                    HoldGen { pose: ctx.eta },
                    None,
                    Vec3::zeros(),
                )));
            }
            Ok(None) => {}
        }
        let Some(term) = &spec.termination else {
            return Handled;
        };
        match term.evaluate(&env, &mut m.term) {
            Err(e) => {
                context.error = Some(e.into());
                Handled
            }
            Ok(false) => Handled,
            Ok(true) if m.completed => Handled,
            Ok(true) => {
                m.completed = true;
                context.events.push(SupervisorEvent::Complete {
                    spec: SpecId::from_index(m.spec),
                });
                let Some(next) = spec.next else {
                    return Handled;
                };
                let next_id = SpecId::from_index(next);
                match self.build(next, None, ctx) {
                    Err(reason) => refuse(context, next_id, reason),
                    Ok(st) => {
                        let verdict = {
                            let parts = st.parts();
                            let env = EvalEnv {
                                ctx,
                                time_in_manoeuvre_s: 0.0,
                                goal: parts.goal,
                                target: parts.target,
                                berth_offset: parts.berth,
                            };
                            let pre = &lib.get(next).pre;
                            let mut timers = Timers::default();
                            pre.evaluate(&env, &mut timers).and_then(|ok| {
                                if ok {
                                    Ok(None)
                                } else {
                                    pre.explain(&env, &timers)
                                }
                            })
                        };
                        match verdict {
                            Err(e) => {
                                context.error = Some(e.into());
                                Handled
                            }
                            Ok(Some(why)) => refuse(context, next_id, why),
                            Ok(None) => {
                                self.pending = Some(SwitchCause::Completed);
                                Transition(st)
                            }
                        }
                    }
                }
            }
        }
    }

    /// The set point: the generator's reference, blended from the previous manoeuvre's.
    fn output<G: Generate>(&mut self, m: &mut Active<G>, context: &mut StepCtx<'_>) {
        let ctx = context.ctx;
        let t = ctx.t_s;
        let new = m.generator.reference(ctx);
        if let Some(th) = m.generator.theta(t) {
            self.theta = th;
        }
        let mut blending = false;
        let r = match &mut self.blend {
            Some((b, old)) if b.active(t) => {
                blending = true;
                let o = old.sample(ctx);
                b.apply(t, &o, &new)
            }
            _ => {
                self.blend = None;
                new
            }
        };
        self.last_output = Some((r, t));
        context.output_done = true;
        context.out = Setpoint {
            reference: r,
            thrust_enabled: false,
            coupling: false,
            formation_rotation_rad: self.theta,
            kind: self.active_kind,
            spec: SpecId::from_index(self.resolve(m.spec)),
            blending,
        };
    }

    /// Record every transition (source and target are right in `after_transition`, unlike
    /// `before_transition` in statig 0.4.1, issue #76), check it against the table, set up the
    /// blend.
    fn after_transition(&mut self, source: &State, target: &State, context: &mut StepCtx<'_>) {
        let t = context.ctx.t_s;
        let from = source.parts();
        let to = target.parts();
        let (from_spec, to_spec) = (self.resolve(from.spec), self.resolve(to.spec));
        let from_name = self.lib.get(from_spec).spec.name.clone();
        let to_name = self.lib.get(to_spec).spec.name.clone();
        let cause = self.pending.take();
        let ok = cause
            .as_ref()
            .is_some_and(|c| transition_allowed(from.kind, to.kind, CauseKind::of(c)));
        if !ok && context.error.is_none() {
            context.error = Some(SupervisorError::UnexpectedTransition {
                from: from_name.clone(),
                to: to_name.clone(),
                cause: cause.clone(),
            });
        }
        let cause = cause.unwrap_or(SwitchCause::Command);
        self.log.push(SwitchRecord {
            t_s: t,
            from: from_name,
            to: to_name,
            cause: cause.clone(),
        });
        context.events.push(SupervisorEvent::Switched {
            from: SpecId::from_index(from_spec),
            to: SpecId::from_index(to_spec),
            cause,
        });
        let dur = self
            .blend_override_s
            .or(self.lib.get(to_spec).spec.blend_s)
            .unwrap_or(self.default_blend_s);
        let still_blending = self.blend.as_ref().is_some_and(|(b, _)| b.active(t));
        let old = match (source.generator(), self.last_output) {
            (Some(g), _) if !still_blending => Some(OldRef::Gen(g)),
            (_, Some((r, lt))) => Some(OldRef::Snapshot {
                r,
                t: lt,
                h: dur + (t - lt),
            }),
            (g, None) => g.map(OldRef::Gen),
        };
        self.blend = match old {
            Some(old) if dur > 0.0 => Some((
                Blend {
                    t0: t,
                    duration_s: dur,
                },
                old,
            )),
            _ => None,
        };
        self.active_spec = to_spec;
        self.active_kind = to.kind;
        self.active_target = to.target;
        self.entered_t = t;
    }
}

#[cfg(test)]
mod tests {
    use super::braking;

    #[test]
    fn braking_matches_at_start_and_stops() {
        let h = 4.0;
        let g = braking(0.0, h);
        assert_eq!(
            [g[0], g[1], g[2], g[3], g[4], g[5]],
            [0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        );
        let e = braking(h, h);
        assert!((e[0] - h / 2.0).abs() < 1e-12 && (e[3] - h * h / 20.0).abs() < 1e-12);
        for v in [e[1], e[2], e[4], e[5]] {
            assert!(v.abs() < 1e-12);
        }
        // Derivatives are consistent.
        let d = 1e-5;
        for k in 1..10 {
            let t = h * k as f64 / 10.0;
            let (a, b, c) = (braking(t - d, h), braking(t, h), braking(t + d, h));
            for (i, j) in [(0, 1), (1, 2), (3, 4), (4, 5)] {
                assert!(
                    ((c[i] - a[i]) / (2.0 * d) - b[j]).abs() < 1e-6,
                    "{i} at {t}"
                );
            }
        }
    }
}
