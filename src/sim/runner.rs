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
use super::log::{Log, LogRow};
use super::scenario::LoadedScenario;
use super::summary::{EdgeSummary, ErrorStats, Summary};
use crate::formation::Formation;
use crate::manoeuvre::ManoeuvreLibrary;
use crate::math::{Vec3, pose_error, rotation};
use crate::network::{Delivery, Network};
use crate::onboard::{Incoming, Inputs, OnboardStack, Outputs, Payload};
use crate::plant::VesselModel;
use crate::protocol::engine::TraceEntry;
use crate::supervisor::SwitchRecord;
use crate::types::{ModuleIndex, PeerState, ResolvedCommand};
use crate::units::TimeStep;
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
    operator: Vec<String>,
    faults: Vec<(usize, bool)>,
    lost: Vec<ModuleIndex>,
    /// False once the module lost power (`PowerLoss`): its stack no longer steps.
    powered: bool,
    out: Outputs,
    stats: ErrorStats,
    row: Option<LogRow>,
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
            stats: ErrorStats::default(),
            row: None,
            error: None,
        }
    }
}

/// A module's state broadcast for the direct exchange: `None` while it has no power.
type Broadcast = Option<(PeerState, bool)>;

/// What every module's step reads (the same for all modules).
#[derive(Clone, Copy)]
struct StepShared<'a> {
    t: f64,
    /// Time after this step (s): the stamp of this step's broadcasts.
    t_next: f64,
    dt: f64,
    /// The same step, typed (the actuators take it).
    step: TimeStep,
    band_pos: f64,
    band_yaw: f64,
    model: &'a VesselModel,
    names: &'a [String],
    neighbours: &'a [Vec<(usize, Vec3)>],
    /// The direct exchange (no network): every module's broadcast of the previous step.
    broadcasts: Option<&'a [Broadcast]>,
}

/// Step one module: sense, onboard step, actuate, metrics, integrate. Touches only this
/// module's hull, stack and io, so modules can run on any thread in any order.
fn step_module(
    sh: StepShared,
    i: usize,
    hull: &mut Hull,
    stack: &mut OnboardStack,
    io: &mut ModuleIo,
    publish: &mut Broadcast,
) -> Result<(), SimError> {
    let world_err = |source| SimError::World {
        module: sh.names[i].clone(),
        source,
    };
    let tau = if io.powered {
        onboard_step(sh, i, hull, stack, io)?
    } else {
        // no computer: the thrusters spin down and the hull drifts (logged, not in the stats)
        hull.actuate_unpowered(sh.step).map_err(world_err)?
    };
    // metrics on the true LF pose, body-frame error (against the last set point)
    let st = &io.out.status;
    let eta = hull.state().eta;
    let e = pose_error(&eta, &st.reference.eta);
    let eb = rotation(eta.z).transpose() * Vec3::new(e.x, e.y, 0.0);
    let err = Vec3::new(eb.x, eb.y, e.z);
    if io.powered {
        io.stats
            .record(sh.t, sh.dt, &err, &tau, sh.band_pos, sh.band_yaw);
    }
    io.row = Some(LogRow {
        t: sh.t,
        module: i as u32,
        eta,
        nu: hull.state().nu,
        tau,
        eta_d: st.reference.eta,
        err,
        mode: st.spec as u16,
    });
    if !hull.integrate(sh.model, sh.t, sh.dt) {
        return Err(SimError::Diverged {
            module: sh.names[i].clone(),
            t: sh.t,
        });
    }
    if sh.broadcasts.is_some() {
        *publish = io.powered.then(|| stack.broadcast(sh.t_next));
    }
    Ok(())
}

/// Sense, the onboard step, actuate: τ applied.
fn onboard_step(
    sh: StepShared,
    i: usize,
    hull: &mut Hull,
    stack: &mut OnboardStack,
    io: &mut ModuleIo,
) -> Result<Vec3, SimError> {
    let world_err = |source| SimError::World {
        module: sh.names[i].clone(),
        source,
    };
    if let Some(published) = sh.broadcasts {
        // the direct exchange: the neighbours' states as they published them last step (the
        // inbox the eqs (17)–(19) coupling is formed from)
        for &(j, _) in &sh.neighbours[i] {
            if let Some((st, c)) = published[j] {
                io.incoming.push(Incoming {
                    from: j,
                    sent_s: st.stamp_s,
                    payload: Payload::State(st, c),
                });
            }
        }
    }
    let meas = hull.sense(sh.t, sh.dt).map_err(world_err)?;
    let inputs = Inputs {
        measurement: meas,
        feedback: hull.feedback(),
        messages: &io.incoming,
        commands: &io.commands,
        operator: &io.operator,
        thruster_faults: &io.faults,
        lost: &io.lost,
    };
    stack
        .step(sh.t, &inputs, &mut io.out)
        .map_err(|source| SimError::Onboard {
            module: sh.names[i].clone(),
            source,
        })?;
    io.incoming.clear();
    io.commands.clear();
    io.operator.clear();
    io.faults.clear();
    io.lost.clear();
    hull.actuate(&io.out.actuator, sh.step).map_err(world_err)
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
    hulls: Vec<Hull>,
    stacks: Vec<OnboardStack>,
    io: Vec<ModuleIo>,
    network: Option<(Network<Payload>, u64)>,
    delivered: Vec<Delivery<Payload>>,
    /// Direct exchange (no network): the broadcasts read this step and those written by it.
    broadcasts: Vec<Broadcast>,
    published: Vec<Broadcast>,
    events: Vec<ResolvedEvent>,
    next_event: usize,
    /// (time, module): a module that lost power, to be declared lost to the others then.
    lost_notices: Vec<(f64, usize)>,
    /// Delay of those notices (s): `protocol.lost_after_s`.
    lost_after_s: f64,
    /// Simulation time (s).
    pub t: f64,
    /// Steps taken.
    pub steps: u64,
    log: Log,
    trace: Vec<TraceEntry>,
    edges: Vec<(usize, usize, Vec3)>,
    edge_stats: Vec<[f64; 3]>,
    min_separation: f64,
    pool: Option<Arc<rayon::ThreadPool>>,
}

impl Simulation {
    /// Build the world and every module's onboard stack from the scenario.
    pub fn new(loaded: LoadedScenario) -> Result<Self, SimError> {
        let a = assemble(&loaded)?;
        let s = &loaded.scenario;
        let n_log = a.formation.len().min(s.log.max_modules);
        let steps_total = (s.duration_s / s.dt_s).round() as usize;
        let log = Log {
            modules: a.formation.names.clone(),
            modes: a
                .library
                .specs()
                .iter()
                .map(|c| c.spec.name.clone())
                .collect(),
            // the row count is bounded at load (limits::MAX_LOG_ROWS); reserve at most 64 k
            // rows up front and let the vector grow past that
            rows: Vec::with_capacity(
                ((steps_total / s.log.every_n_steps + 1).saturating_mul(n_log)).min(1 << 16),
            ),
        };
        let edges: Vec<(usize, usize, Vec3)> = a
            .formation
            .graph
            .edge_indices()
            .filter_map(|e| {
                let (x, y) = a.formation.graph.edge_endpoints(e)?;
                Some((
                    a.formation.graph[x],
                    a.formation.graph[y],
                    a.formation.graph[e].delta,
                ))
            })
            .collect();
        let io = a
            .formation
            .neighbours
            .iter()
            .map(|n| ModuleIo::new(n.len()))
            .collect();
        let mut sim = Self {
            formation: a.formation,
            model: a.model,
            library: a.library,
            hulls: a.hulls,
            stacks: a.stacks,
            io,
            network: a.network,
            delivered: Vec::with_capacity(64),
            broadcasts: Vec::new(),
            published: Vec::new(),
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
            log,
            trace: Vec::new(),
            edge_stats: vec![[0.0; 3]; edges.len()],
            edges,
            min_separation: f64::INFINITY,
            pool: None,
            loaded,
        };
        if sim.network.is_none() {
            // the exchange before the first step: every module's initial estimate at t = 0
            sim.broadcasts = sim.stacks.iter().map(|s| Some(s.broadcast(0.0))).collect();
        }
        sim.published = vec![None; sim.stacks.len()];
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
        self.hulls.get(i)
    }

    /// Module `i`'s onboard stack, or `None` past the fleet.
    pub fn stack(&self, i: usize) -> Option<&OnboardStack> {
        self.stacks.get(i)
    }

    /// Take the simulation apart into the world's hulls and the onboard stacks, for a host that
    /// steps them itself (a benchmark, a process per vessel).
    pub fn into_parts(self) -> (Vec<Hull>, Vec<OnboardStack>) {
        (self.hulls, self.stacks)
    }

    /// The protocol state of a module's automaton, if it runs one.
    pub fn protocol_state(&self, module: usize) -> Option<&str> {
        self.stacks.get(module)?.protocol_state()
    }

    fn apply_events(&mut self) -> Result<(), SimError> {
        while let Some(ev) = self.events.get(self.next_event)
            && ev.at_s <= self.t + 1e-9
        {
            let range = match ev.module {
                Some(i) => i..i + 1,
                None => 0..self.stacks.len(),
            };
            for i in range {
                let world_err = |source| SimError::World {
                    module: self.formation.names[i].clone(),
                    source,
                };
                events::apply_to_hull(&ev.action, &mut self.hulls[i], self.t).map_err(world_err)?;
                let io = &mut self.io[i];
                match events::onboard_part(ev) {
                    OnboardPart::None => {}
                    OnboardPart::Command(c) => io.commands.push(c),
                    OnboardPart::Operator(o) => io.operator.push(o.to_string()),
                    OnboardPart::Thruster(k, failed) => io.faults.push((k, failed)),
                    OnboardPart::PowerLoss if io.powered => {
                        io.powered = false;
                        io.out.messages.clear();
                        io.incoming.clear();
                        self.lost_notices.push((self.t + self.lost_after_s, i));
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
                if j != lost && io.powered {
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
        if let Some((net, _)) = &mut self.network {
            self.delivered.clear();
            net.deliver_until(self.t, &mut self.delivered);
            for d in &self.delivered {
                if !self.io[d.to].powered {
                    continue; // nobody listens
                }
                self.io[d.to].incoming.push(Incoming {
                    from: d.from,
                    sent_s: d.sent_s,
                    payload: d.payload,
                });
            }
        }
        // 3. every module: sense, onboard step, actuate, integrate
        let s = &self.loaded.scenario;
        let direct = self.network.is_none();
        let sh = StepShared {
            t: self.t,
            t_next: (self.steps + 1) as f64 * s.dt_s.get(),
            dt: s.dt_s.get(),
            step: TimeStep::from(s.dt_s),
            band_pos: s.metrics.settle_pos_m,
            band_yaw: s.metrics.settle_yaw_deg.to_radians(),
            model: &self.model,
            names: &self.formation.names,
            neighbours: &self.formation.neighbours,
            broadcasts: direct.then_some(&self.broadcasts[..]),
        };
        type Module<'m> = (
            usize,
            (
                ((&'m mut Hull, &'m mut OnboardStack), &'m mut ModuleIo),
                &'m mut Broadcast,
            ),
        );
        let one = |(i, (((hull, stack), io), publish)): Module| {
            io.error = step_module(sh, i, hull, stack, io, publish).err();
        };
        let slots = &mut self.published; // one per module (unused without the direct exchange)
        let parallel = self.stacks.len() >= PARALLEL_MIN_MODULES;
        match &self.pool {
            Some(pool) if parallel => pool.install(|| {
                self.hulls
                    .par_iter_mut()
                    .zip(self.stacks.par_iter_mut())
                    .zip(self.io.par_iter_mut())
                    .zip(slots.par_iter_mut())
                    .enumerate()
                    .with_min_len(PARALLEL_MIN_MODULES / 2)
                    .for_each(one)
            }),
            _ => self
                .hulls
                .iter_mut()
                .zip(self.stacks.iter_mut())
                .zip(self.io.iter_mut())
                .zip(slots.iter_mut())
                .enumerate()
                .for_each(one),
        }
        if direct {
            std::mem::swap(&mut self.broadcasts, &mut self.published);
        }
        // 4. in module order: errors, trace, sends, log
        let log_this = self.steps.is_multiple_of(s.log.every_n_steps as u64);
        let n_log = s.log.max_modules;
        for i in 0..self.stacks.len() {
            let io = &mut self.io[i];
            if let Some(e) = io.error.take() {
                return Err(e);
            }
            self.trace.append(&mut io.out.trace);
            if let Some((net, _)) = &mut self.network {
                for o in &io.out.messages {
                    let outcome = net.send(self.t, o.from, o.to, Payload::Protocol(o.msg))?;
                    if let Some(p) = self.stacks[i].protocol() {
                        p.record_send(self.t, o, outcome, &mut self.trace);
                    }
                }
            }
            if log_this
                && i < n_log
                && let Some(row) = io.row
            {
                self.log.rows.push(row);
            }
        }
        let dt = s.dt_s.get();
        self.record_formation_metrics();
        self.steps += 1;
        self.t = self.steps as f64 * dt;
        // 5. state broadcasts over the network (the direct exchange happened in step 3)
        if let Some((net, state_every)) = &mut self.network
            && self.steps.is_multiple_of(*state_every)
        {
            for i in 0..self.stacks.len() {
                if !self.io[i].powered {
                    continue;
                }
                let (st, c) = self.stacks[i].broadcast(self.t);
                for &(j, _) in &self.formation.neighbours[i] {
                    net.send(self.t, i, j, Payload::State(st, c))?;
                }
            }
        }
        Ok(())
    }

    /// Relative-pose errors over the formation edges; hull separation in protocol fleets.
    fn record_formation_metrics(&mut self) {
        let s = &self.loaded.scenario;
        if self.t >= s.metrics.relative_from_s {
            let (hulls, io) = (&self.hulls, &self.io);
            let heading0 = self.formation.heading0;
            let one = |(st, &(a, b, d)): (&mut [f64; 3], &(usize, usize, Vec3))| {
                let heading = heading0 + io[a].out.status.rotation_rad;
                let rel = pose_error(
                    &pose_error(&hulls[a].state().eta, &hulls[b].state().eta),
                    &Formation::delta_earth(&d, heading),
                );
                let p = rel.x.hypot(rel.y);
                st[0] = st[0].max(p);
                st[1] = st[1].max(rel.z.abs());
                st[2] = p;
            };
            match &self.pool {
                Some(pool) if self.edges.len() >= PARALLEL_MIN_MODULES => pool.install(|| {
                    self.edge_stats
                        .par_iter_mut()
                        .zip(self.edges.par_iter())
                        .with_min_len(PARALLEL_MIN_MODULES)
                        .for_each(one)
                }),
                _ => self
                    .edge_stats
                    .iter_mut()
                    .zip(self.edges.iter())
                    .for_each(one),
            }
        }
        if self.network.is_some() {
            // hull separation (centre to centre) between every pair (protocol fleets are small)
            for a in 0..self.hulls.len() {
                for b in a + 1..self.hulls.len() {
                    let d = self.hulls[a].state().eta - self.hulls[b].state().eta;
                    self.min_separation = self.min_separation.min(d.x.hypot(d.y));
                }
            }
        }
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

    fn finish(self, wall_s: f64) -> RunOutput {
        let s = &self.loaded.scenario;
        let names = &self.formation.names;
        let modules = (0..self.stacks.len())
            .map(|i| {
                let stack = &self.stacks[i];
                let mut sum = self.io[i].stats.summary(&names[i], s.dt_s.get());
                if let Some(t) = self.hulls[i].thrusters() {
                    let w = t.wear();
                    sum.peak_thrust_n = w.peak_thrust_n;
                    sum.thruster_travel_rad = w.angle_travel_rad;
                    sum.thrust_travel_n = w.thrust_travel_n;
                }
                sum.manoeuvre_switches = stack.supervisor().switch_log().len();
                sum.final_manoeuvre = stack.supervisor().active().to_string();
                sum.protocol_state = stack.protocol_state().map(str::to_string);
                sum.refusals = stack.supervisor().refusals().to_vec();
                sum
            })
            .collect();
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
        let summary = Summary {
            scenario: s.name.clone(),
            duration_s: self.t,
            steps: self.steps,
            wall_s,
            real_time_factor: if wall_s > 0.0 {
                self.t / wall_s
            } else {
                f64::INFINITY
            },
            module_count: self.stacks.len(),
            modules,
            edges: self
                .edges
                .iter()
                .zip(&self.edge_stats)
                .map(|(&(a, b, _), st)| EdgeSummary {
                    a: names[a].clone(),
                    b: names[b].clone(),
                    peak_rel_pos_error_m: st[0],
                    peak_rel_yaw_error_deg: st[1].to_degrees(),
                    final_rel_pos_error_m: st[2],
                })
                .collect(),
            peak_relative_pos_error_m: self.edge_stats.iter().map(|s| s[0]).fold(0.0, f64::max),
            min_separation_m: self
                .min_separation
                .is_finite()
                .then_some(self.min_separation),
            final_spacing_error_m: self.edge_stats.iter().map(|s| s[2]).fold(0.0, f64::max),
            network: self.network.as_ref().map(|(n, _)| n.stats()),
        };
        RunOutput {
            summary,
            log: self.log,
            switches,
            protocol_trace: self.trace,
        }
    }
}
