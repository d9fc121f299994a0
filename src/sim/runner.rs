//! The simulation loop: the world ([`crate::world`]: hulls, environment, sensors, actuators),
//! the simulated network, and one onboard stack ([`crate::onboard`]) per module. Per step, at
//! time t:
//!
//! 1. timed events due at t are applied (file order): manoeuvre and operator commands and
//!    thruster faults go to the stacks' inputs, loads and faults to the world;
//! 2. the network delivers what is due (protocol messages and neighbour states) into the
//!    receivers' inputs;
//! 3. every module, independently (on threads for large fleets): the world senses, the stack
//!    steps, the world applies its actuator command and integrates eqs (1)–(2);
//! 4. in module order: protocol trace, messages to the network, log and metrics;
//! 5. every module publishes its estimate: over the network every `state_period_s`, or, with no
//!    protocol section, straight to its neighbours (each module's step 3 publishes into its own
//!    slot; the neighbours read the slots of the previous step at their next step 3, so this
//!    exchange runs on the threads too).
//!
//! Everything random is seeded from the scenario seed and the module index, and step 3 shares
//! nothing between modules, so a run is bit-identical from its file and seed for any thread
//! count.

pub use super::error::SimError;

use super::assemble::{ResolvedEvent, assemble};
use super::events::{self, OnboardPart};
use super::log::Log;
use super::scenario::LoadedScenario;
use super::summary::Summary;
use crate::formation::Formation;
use crate::manoeuvre::ManoeuvreLibrary;
use crate::math::Vec3;
use crate::network::{Delivery, Network};
use crate::onboard::{Incoming, Inputs, MAX_NEIGHBOURS, OnboardStack, Outputs, Payload};
use crate::plant::VesselModel;
use crate::prefetch;
use crate::protocol::instance::OperatorCommand;
use crate::protocol::trace::TraceEntry;
use crate::sim::stepper::{Applied, RunFigures, StepContext, Stepper, WorldModule};
use crate::supervisor::SwitchRecord;
use crate::types::{ModuleId, PeerState, ResolvedCommand};
use crate::world::Hull;
use rayon::prelude::*;
use serde::Serialize;
use std::sync::Arc;
use std::time::Instant;

/// Fleets at least this large are stepped on the thread pool (smaller ones are not worth the
/// hand-off).
pub const PARALLEL_MIN_MODULES: usize = 64;

/// One manoeuvre switch of one module, for traces.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModuleSwitch {
    /// Module name.
    pub module: String,
    /// The switch.
    pub switch: SwitchRecord,
}

/// The discrete trace of a run: manoeuvre switches and the protocol trace (serialisable,
/// deterministic: byte-identical RON run to run).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunTrace<'a> {
    /// Scenario name.
    pub scenario: &'a str,
    /// Every manoeuvre switch, in time order.
    pub switches: &'a [ModuleSwitch],
    /// Protocol transitions, messages sent, received, ignored, dropped.
    pub protocol: &'a [TraceEntry],
}

impl RunOutput {
    /// The discrete trace.
    pub fn trace(&self) -> RunTrace<'_> {
        RunTrace {
            scenario: &self.summary.scenario,
            switches: &self.switches,
            protocol: &self.protocol_trace,
        }
    }

    /// The discrete trace as pretty RON.
    pub fn trace_ron(&self) -> Result<String, ron::Error> {
        crate::ronfile::to_string(&self.trace())
    }
}

/// The output of a run.
#[derive(Clone, Debug)]
pub struct RunOutput {
    /// Summary figures.
    pub summary: Summary,
    /// Decimated log.
    pub log: Log,
    /// Every manoeuvre switch, in time order.
    pub switches: Vec<ModuleSwitch>,
    /// The protocol trace (empty without a protocol section).
    pub protocol_trace: Vec<TraceEntry>,
}

/// One module's inputs gathered for the next step and its outputs of the last.
struct ModuleIo {
    incoming: Vec<Incoming>,
    commands: Vec<ResolvedCommand>,
    operator: Vec<OperatorCommand>,
    faults: Vec<(usize, bool)>,
    lost: Vec<ModuleId>,
    /// False once the module lost power (`PowerLoss`): its stack no longer steps.
    powered: bool,
    out: Outputs,
    error: Option<SimError>,
}

impl ModuleIo {
    fn new(neighbours: usize) -> Self {
        Self {
            incoming: Vec::with_capacity(neighbours + 8),
            commands: Vec::with_capacity(8),
            operator: Vec::with_capacity(4),
            faults: Vec::with_capacity(4),
            lost: Vec::with_capacity(4),
            powered: true,
            out: Outputs::default(),
            error: None,
        }
    }

    /// Anything for the in-order stage of the step (errors, trace, messages)?
    fn has_report(&self) -> bool {
        self.error.is_some() || !self.out.trace.is_empty() || !self.out.messages.is_empty()
    }
}

/// A module's state broadcast for the direct exchange: `None` while it has no power.
type Broadcast = Option<(PeerState, bool)>;

thread_local! {
    /// The neighbour states of the module being stepped on this thread (the direct exchange).
    static DIRECT_INBOX: std::cell::RefCell<Vec<Incoming>> =
        std::cell::RefCell::new(Vec::with_capacity(MAX_NEIGHBOURS));
}

/// What every module's step reads (the same for all modules).
#[derive(Clone, Copy)]
struct StepShared<'a> {
    t: f64,
    /// Time after this step (s): the stamp of this step's broadcasts.
    t_next: f64,
    /// The world's side of every module's step (model, period, settle band, names).
    world: &'a StepContext,
    /// Module i's neighbours are `neighbour_ids[neighbour_start[i]..neighbour_start[i + 1]]`
    /// (one flat list: no pointer to chase per module).
    neighbour_ids: &'a [usize],
    neighbour_start: &'a [usize],
    /// What every module published at the end of the previous step.
    previous: &'a [Published],
    /// The direct exchange (no network): read the neighbours' broadcasts in `previous`.
    direct: bool,
    /// Record the edge metrics of the previous step (its time was past
    /// `metrics.relative_from_s`) from the poses in `previous`.
    edge_metrics: bool,
    /// Modules `0..log_modules` write a log row this step (none on steps that are not logged).
    log_modules: usize,
}

/// What one module publishes at the end of its step for the others' next step.
#[derive(Clone, Copy, Debug, Default)]
struct Published {
    /// Its state broadcast for the direct exchange (`None` without power or with a network).
    broadcast: Broadcast,
    /// Its true LF pose after the step (the owners of its formation edges read it).
    pose: Vec3,
}

/// One contiguous run of modules: (chunk number, ((((worlds, stacks), io), published), reports)).
type Chunk<'m> = (
    usize,
    (
        (
            (
                (&'m mut [WorldModule], &'m mut [OnboardStack]),
                &'m mut [ModuleIo],
            ),
            &'m mut [Published],
        ),
        &'m mut [bool],
    ),
);

/// Step modules `first..first + stacks.len()` in order, asking for module i + `AHEAD`'s
/// lines while module i steps ([`prefetch`]: timing only).
fn step_chunk(
    sh: StepShared,
    first: usize,
    world: &mut [WorldModule],
    stacks: &mut [OnboardStack],
    io: &mut [ModuleIo],
    publish: &mut [Published],
    report: &mut [bool],
) {
    for k in 0..stacks.len() {
        if k + prefetch::AHEAD < stacks.len() {
            let a = k + prefetch::AHEAD;
            stacks[a].prefetch();
            world[a].prefetch();
            prefetch::lines(&io[a]);
        }
        let io = &mut io[k];
        io.error = step_module(
            sh,
            first + k,
            &mut world[k],
            &mut stacks[k],
            io,
            &mut publish[k],
        )
        .err();
        report[k] = io.has_report();
    }
}

/// Step one module: sense, onboard step, then the world's step ([`StepContext::step_module`]:
/// actuate, metrics, log row, integrate). Touches only this module's world, stack and io, so
/// modules can run on any thread in any order.
fn step_module(
    sh: StepShared,
    i: usize,
    world: &mut WorldModule,
    stack: &mut OnboardStack,
    io: &mut ModuleIo,
    publish: &mut Published,
) -> Result<(), SimError> {
    if sh.edge_metrics {
        // the previous step's relative-pose errors of the edges this module owns
        world.record_edges(|b| sh.previous[b].pose, sh.world.heading0());
    }
    if io.powered {
        onboard_step(sh, i, world.hull_mut(), stack, io)?;
    }
    // without power: no computer, the thrusters spin down and the hull drifts (logged, not in
    // the stats)
    let st = &io.out.status;
    let applied = Applied {
        command: io.powered.then_some(&io.out.actuator),
        reference_eta: st.reference.eta,
        spec: st.spec.index() as u16,
        rotation_rad: st.rotation_rad,
        record_stats: io.powered,
    };
    // (the row is written only on logged steps, for these modules: the others' rows are not,
    // which keeps their lines out of the cache at 10 000 modules)
    sh.world
        .step_module(i, world, sh.t, applied, i < sh.log_modules)?;
    publish.pose = world.hull().state().eta;
    if sh.direct {
        publish.broadcast = io.powered.then(|| stack.broadcast(sh.t_next));
    }
    Ok(())
}

/// Sense and the onboard step (the actuator command is left in `io.out`).
fn onboard_step(
    sh: StepShared,
    i: usize,
    hull: &mut Hull,
    stack: &mut OnboardStack,
    io: &mut ModuleIo,
) -> Result<(), SimError> {
    let meas = hull
        .sense(sh.t, sh.world.step().get())
        .map_err(|source| sh.world.world_error(i, source))?;
    let mut step = |messages: &[Incoming]| {
        let inputs = Inputs {
            measurement: meas,
            feedback: hull.feedback(),
            messages,
            commands: &io.commands,
            operator: &io.operator,
            thruster_faults: &io.faults,
            lost: &io.lost,
        };
        stack
            .step(sh.t, &inputs, &mut io.out)
            .map_err(|source| SimError::Onboard {
                module: sh.world.names()[i].clone(),
                source,
            })
    };
    if sh.direct {
        // the direct exchange: the neighbours' states as they published them last step (the
        // inbox the eqs (17)–(19) coupling is formed from), gathered in this thread's buffer,
        // which stays in cache from one module to the next
        DIRECT_INBOX.with_borrow_mut(|inbox| {
            inbox.clear();
            for &j in &sh.neighbour_ids[sh.neighbour_start[i]..sh.neighbour_start[i + 1]] {
                if let Some((st, c)) = sh.previous[j].broadcast {
                    inbox.push(Incoming {
                        from: ModuleId::new(j),
                        sent_s: st.stamp_s,
                        payload: Payload::State(st, c),
                    });
                }
            }
            step(inbox)
        })?;
    } else {
        step(&io.incoming)?;
        io.incoming.clear();
    }
    io.commands.clear();
    io.operator.clear();
    io.faults.clear();
    io.lost.clear();
    Ok(())
}

/// A simulation ready to run: the world, the network and one onboard stack per module.
pub struct Simulation {
    /// The scenario.
    pub loaded: LoadedScenario,
    /// The formation.
    pub formation: Formation,
    /// The vessel model (plant).
    pub model: VesselModel,
    /// The manoeuvre library every supervisor uses.
    pub library: Arc<ManoeuvreLibrary>,
    /// The world: hulls, error statistics, log, formation metrics, minimum separation.
    world: Stepper,
    stacks: Vec<OnboardStack>,
    io: Vec<ModuleIo>,
    network: Option<(Network<Payload>, u64)>,
    delivered: Vec<Delivery<Payload>>,
    /// What every module published at the end of the last step (read this step) and the
    /// slots this step writes (swapped after it).
    previous: Vec<Published>,
    published: Vec<Published>,
    /// Per module: its step left something for the in-order stage (errors, trace, messages).
    reports: Vec<bool>,
    /// The neighbour lists, flat (see [`StepShared::neighbour_ids`]).
    neighbour_ids: Vec<usize>,
    neighbour_start: Vec<usize>,
    events: Vec<ResolvedEvent>,
    next_event: usize,
    /// (time, module): a module that lost power, to be declared lost to the others then.
    lost_notices: Vec<(f64, ModuleId)>,
    /// Delay of those notices (s): `protocol.lost_after_s`.
    lost_after_s: f64,
    /// Simulation time (s).
    pub t: f64,
    /// Steps taken.
    pub steps: u64,
    trace: Vec<TraceEntry>,
    pool: Option<Arc<rayon::ThreadPool>>,
}

impl Simulation {
    /// Build the world and every module's onboard stack from the scenario.
    pub fn new(loaded: LoadedScenario) -> Result<Self, SimError> {
        let a = assemble(&loaded)?;
        let s = &loaded.scenario;
        let modes = a
            .library
            .specs()
            .iter()
            .map(|c| c.spec.name.clone())
            .collect();
        let world = Stepper::new(
            a.hulls,
            a.model.clone(),
            &a.formation,
            s,
            modes,
            (s.duration_s / s.dt_s).round() as u64,
            a.network.is_some(),
        )?;
        let io: Vec<ModuleIo> = a
            .formation
            .neighbours
            .iter()
            .map(|n| ModuleIo::new(n.len()))
            .collect();
        let mut neighbour_start = Vec::with_capacity(a.formation.neighbours.len() + 1);
        let mut neighbour_ids = Vec::new();
        neighbour_start.push(0);
        for n in &a.formation.neighbours {
            neighbour_ids.extend(n.iter().map(|&(j, _)| j));
            neighbour_start.push(neighbour_ids.len());
        }
        let mut sim = Self {
            formation: a.formation,
            model: a.model,
            library: a.library,
            world,
            stacks: a.stacks,
            io,
            network: a.network,
            delivered: Vec::with_capacity(64),
            previous: Vec::new(),
            published: Vec::new(),
            reports: Vec::new(),
            neighbour_ids,
            neighbour_start,
            events: a.events,
            next_event: 0,
            lost_notices: Vec::new(),
            lost_after_s: loaded
                .scenario
                .protocol
                .as_ref()
                .map_or(0.0, |p| p.lost_after_s.get()),
            t: 0.0,
            steps: 0,
            trace: Vec::new(),
            pool: None,
            loaded,
        };
        let direct = sim.network.is_none();
        sim.previous = sim
            .stacks
            .iter()
            .zip(sim.world.hulls())
            .map(|(s, h)| Published {
                // the exchange before the first step: every module's initial estimate at t = 0
                broadcast: direct.then(|| s.broadcast(0.0)),
                pose: h.state().eta,
            })
            .collect();
        sim.published = sim.previous.clone();
        sim.reports = vec![false; sim.stacks.len()];
        Ok(sim)
    }

    /// Step fleets of at least [`PARALLEL_MIN_MODULES`] modules on `threads` threads (1: on the
    /// caller's thread). Results are bit-identical for any count.
    pub fn with_threads(mut self, threads: usize) -> Result<Self, SimError> {
        self.pool = if threads > 1 {
            Some(Arc::new(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .map_err(|e| SimError::Threads(e.to_string()))?,
            ))
        } else {
            None
        };
        Ok(self)
    }

    /// Number of modules.
    pub fn module_count(&self) -> usize {
        self.stacks.len()
    }

    /// Module `i`'s hull (true state, actuators), or `None` past the fleet.
    pub fn hull(&self, i: usize) -> Option<&Hull> {
        self.world.hull(i)
    }

    /// Module `i`'s onboard stack, or `None` past the fleet.
    pub fn stack(&self, i: usize) -> Option<&OnboardStack> {
        self.stacks.get(i)
    }

    /// Take the simulation apart into the world's hulls and the onboard stacks, for a host that
    /// steps them itself (a benchmark, a process per vessel).
    pub fn into_parts(self) -> (Vec<Hull>, Vec<OnboardStack>) {
        (self.world.into_hulls(), self.stacks)
    }

    /// The protocol state of a module's automaton, if it runs one.
    pub fn protocol_state(&self, module: ModuleId) -> Option<&str> {
        self.stacks.get(module.index())?.protocol_state()
    }

    fn apply_events(&mut self) -> Result<(), SimError> {
        while let Some(ev) = self.events.get(self.next_event)
            && ev.at_s <= self.t + 1e-9
        {
            let range = match ev.module {
                Some(i) => i.index()..i.index() + 1,
                None => 0..self.stacks.len(),
            };
            for i in range {
                self.world.apply_event(i, &ev.action, self.t)?;
                let io = &mut self.io[i];
                match events::onboard_part(ev) {
                    OnboardPart::None => {}
                    OnboardPart::Command(c) => io.commands.push(c),
                    OnboardPart::Operator(o) => io.operator.push(o.clone()),
                    OnboardPart::Thruster(k, failed) => io.faults.push((k, failed)),
                    OnboardPart::PowerLoss if io.powered => {
                        io.powered = false;
                        io.out.messages.clear();
                        io.incoming.clear();
                        self.lost_notices
                            .push((self.t + self.lost_after_s, ModuleId::new(i)));
                    }
                    OnboardPart::PowerLoss => {}
                }
            }
            self.next_event += 1;
        }
        // the failure detector: a stopped module is declared lost to every powered one
        while let Some(&(at, lost)) = self.lost_notices.first()
            && at <= self.t + 1e-9
        {
            for (j, io) in self.io.iter_mut().enumerate() {
                if j != lost.index() && io.powered {
                    io.lost.push(lost);
                }
            }
            self.lost_notices.remove(0);
        }
        Ok(())
    }

    /// Advance one step.
    pub fn step(&mut self) -> Result<(), SimError> {
        // 1–2. events and deliveries into the stacks' inputs
        self.apply_events()?;
        self.deliver();
        // 3. every module: the previous step's edge metrics, sense, onboard step, actuate,
        // integrate, publish
        let n_log = self.step_modules();
        std::mem::swap(&mut self.previous, &mut self.published);
        // 4. in module order: errors, trace, sends, log (only the modules that have any)
        self.in_order(n_log)?;
        self.world.record_separation();
        self.steps += 1;
        self.t = self.steps as f64 * self.loaded.scenario.dt_s.get();
        // 5. state broadcasts over the network (the direct exchange happened in step 3)
        self.broadcast_states()
    }

    /// What the network delivers now, into the receivers' inputs.
    fn deliver(&mut self) {
        if let Some((net, _)) = &mut self.network {
            self.delivered.clear();
            net.deliver_until(self.t, &mut self.delivered);
            for d in &self.delivered {
                if !self.io[d.to.index()].powered {
                    continue; // nobody listens
                }
                self.io[d.to.index()].incoming.push(Incoming {
                    from: d.from,
                    sent_s: d.sent_s,
                    payload: d.payload,
                });
            }
        }
    }

    /// Step 3 over every module (on the pool for large fleets); returns how many modules (the
    /// first ones) logged.
    fn step_modules(&mut self) -> usize {
        let dt = self.loaded.scenario.dt_s.get();
        let edge_metrics = self
            .steps
            .checked_sub(1)
            .is_some_and(|k| self.metrics_due(k));
        let log_modules = self.world.log_modules_at(self.steps);
        let (world, modules) = self.world.split_mut();
        let sh = StepShared {
            t: self.t,
            t_next: (self.steps + 1) as f64 * dt,
            world,
            neighbour_ids: &self.neighbour_ids,
            neighbour_start: &self.neighbour_start,
            previous: &self.previous,
            direct: self.network.is_none(),
            edge_metrics,
            log_modules,
        };
        let n_log = sh.log_modules;
        let parallel = self.stacks.len() >= PARALLEL_MIN_MODULES;
        let n = self.stacks.len();
        // contiguous runs of modules, each stepped in order (so the loop can prefetch ahead):
        // the whole fleet on one thread, else at least PARALLEL_MIN_MODULES / 2 per run and
        // about eight runs per thread
        let chunk = match &self.pool {
            Some(pool) if parallel => {
                (PARALLEL_MIN_MODULES / 2).max(n.div_ceil(8 * pool.current_num_threads().max(1)))
            }
            _ => n.max(1),
        };
        let run = |(c, ((((world, stacks), io), publish), report)): Chunk| {
            step_chunk(sh, c * chunk, world, stacks, io, publish, report)
        };
        match &self.pool {
            Some(pool) if parallel => pool.install(|| {
                modules
                    .par_chunks_mut(chunk)
                    .zip(self.stacks.par_chunks_mut(chunk))
                    .zip(self.io.par_chunks_mut(chunk))
                    .zip(self.published.par_chunks_mut(chunk))
                    .zip(self.reports.par_chunks_mut(chunk))
                    .enumerate()
                    .for_each(run)
            }),
            _ => modules
                .chunks_mut(chunk)
                .zip(self.stacks.chunks_mut(chunk))
                .zip(self.io.chunks_mut(chunk))
                .zip(self.published.chunks_mut(chunk))
                .zip(self.reports.chunks_mut(chunk))
                .enumerate()
                .for_each(run),
        }
        n_log
    }

    /// Step 4, in module order: the first error, the trace, the sends, the log rows (only the
    /// modules that left any, and the `n_log` logged ones).
    fn in_order(&mut self, n_log: usize) -> Result<(), SimError> {
        for i in 0..self.stacks.len() {
            if !self.reports[i] && i >= n_log {
                continue;
            }
            let io = &mut self.io[i];
            if let Some(e) = io.error.take() {
                return Err(e);
            }
            // the names rendered here, at the edge (the stack records by id)
            if let Some(p) = self.stacks[i].protocol() {
                io.out.trace.drain_into(p.system(), &mut self.trace);
            }
            if let Some((net, _)) = &mut self.network {
                for o in &io.out.messages {
                    let outcome =
                        net.send(self.t, o.from, o.to, Payload::Protocol(o.numbered()))?;
                    if let Some(p) = self.stacks[i].protocol() {
                        p.record_send(self.t, o, outcome, &mut self.trace);
                    }
                }
            }
            if i < n_log {
                self.world.push_row(i);
            }
        }
        Ok(())
    }

    /// Step 5: every powered module's state to its neighbours over the network, every
    /// `state_period_s`.
    fn broadcast_states(&mut self) -> Result<(), SimError> {
        if let Some((net, state_every)) = &mut self.network
            && self.steps.is_multiple_of(*state_every)
        {
            for i in 0..self.stacks.len() {
                if !self.io[i].powered {
                    continue;
                }
                let (st, c) = self.stacks[i].broadcast(self.t);
                for &(j, _) in &self.formation.neighbours[i] {
                    net.send(
                        self.t,
                        ModuleId::new(i),
                        ModuleId::new(j),
                        Payload::State(st, c),
                    )?;
                }
            }
        }
        Ok(())
    }

    /// Whether step `k`'s formation metrics count (its time, k·dt as `t` is kept, is past
    /// `metrics.relative_from_s`).
    fn metrics_due(&self, k: u64) -> bool {
        self.world
            .context()
            .metrics_due(k as f64 * self.loaded.scenario.dt_s.get())
    }

    /// Run to the end; `progress` is called with the fraction done about 100 times.
    pub fn run(mut self, mut progress: impl FnMut(f64)) -> Result<RunOutput, SimError> {
        let s = &self.loaded.scenario;
        let total = (s.duration_s / s.dt_s).round() as u64;
        let every = (total / 100).max(1);
        let start = Instant::now();
        // A large fleet runs its steps from inside the pool, a block between progress reports
        // at a time: the parallel stages of each step then split the work with the other
        // worker directly, instead of handing each stage from this thread to the pool and
        // sleeping until it is done (two wake-ups per stage, twice a step).
        let pool = self
            .pool
            .clone()
            .filter(|_| self.stacks.len() >= PARALLEL_MIN_MODULES);
        let mut k = 0;
        while k < total {
            progress(k as f64 / total as f64);
            let end = (k + every).min(total);
            let block = |sim: &mut Self| -> Result<(), SimError> {
                for _ in k..end {
                    sim.step()?;
                }
                Ok(())
            };
            match &pool {
                Some(p) => p.install(|| block(&mut self))?,
                None => block(&mut self)?,
            }
            k = end;
        }
        let wall = start.elapsed().as_secs_f64();
        Ok(self.finish(wall))
    }

    /// Stop here and summarise (wall time not measured), for callers that step by hand.
    pub fn finish_now(self) -> RunOutput {
        self.finish(0.0)
    }

    fn finish(mut self, wall_s: f64) -> RunOutput {
        // each step records the edge metrics of the step before (step 3): the last step's
        // are recorded here, from the poses now (the ones it published)
        if let Some(k) = self.steps.checked_sub(1) {
            self.world
                .record_edges(k as f64 * self.loaded.scenario.dt_s.get());
        }
        let names = &self.formation.names;
        let mut switches: Vec<ModuleSwitch> = self
            .stacks
            .iter()
            .enumerate()
            .flat_map(|(i, st)| {
                st.supervisor()
                    .switch_log()
                    .iter()
                    .map(move |sw| ModuleSwitch {
                        module: names[i].clone(),
                        switch: sw.clone(),
                    })
            })
            .collect();
        switches.sort_by(|a, b| a.switch.t_s.total_cmp(&b.switch.t_s));
        let run = RunFigures {
            scenario: self.loaded.scenario.name.clone(),
            duration_s: self.t,
            steps: self.steps,
            wall_s,
            network: self.network.as_ref().map(|(n, _)| n.stats()),
        };
        let stacks = &self.stacks;
        let (summary, log) = self.world.finish(run, |i, sum| {
            let sup = stacks[i].supervisor();
            sum.manoeuvre_switches = sup.switch_log().len();
            sum.final_manoeuvre = sup.active().to_string();
            sum.protocol_state = stacks[i].protocol_state().map(str::to_string);
            sum.refusals = sup.refusals().to_vec();
            sum.contracts_exceeded = sup.contracts_exceeded().to_vec();
        });
        RunOutput {
            summary,
            log,
            switches,
            protocol_trace: self.trace,
        }
    }
}
