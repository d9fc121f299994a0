//! The world side of a step, written once for every host: the simulator
//! ([`crate::sim::Simulation`]) and the zenoh world (`distributed::world`) both step
//! their hulls through a [`Stepper`], so their logs, statistics and summaries are equal by
//! construction.
//!
//! Per module and step, at time t: the host hands the module's command ([`Applied`]: the
//! actuator command, or none while its computer is off, and the set point it steered to); the
//! stepper actuates the hull, takes the body-frame error against the set point into the module's
//! error statistics, writes its log row, integrates eqs (1)–(2) over the period and checks for
//! divergence ([`StepContext::step_module`]). Then, over the fleet: the relative-pose metrics of
//! the formation edges ([`Stepper::record_edges`]) and the minimum hull separation
//! ([`Stepper::record_separation`]). At the end, [`Stepper::finish`] assembles the [`Summary`]
//! and hands back the log.
//!
//! The per-module part touches only that module's [`WorldModule`], so the simulator runs it on
//! threads; transport (a network, zenoh) stays in the host. Nothing here allocates per step.

use super::SimError;
use super::Summary;
use super::events::ResolvedAction;
use super::log::{Log, LogRow};
use super::scenario::Scenario;
use super::summary::{
    EdgeSummary, ErrorStats, ModuleSummary, StatsWindow, edge_figures, record_edge,
};
use crate::formation::Formation;
use crate::math::{RotationCache, Vec3, pose_error, rotation};
use crate::network::NetworkStats;
use crate::onboard::{ActuatorCommand, MAX_NEIGHBOURS, OnboardError};
use crate::plant::VesselModel;
use crate::units::TimeStep;
use crate::world::{Hull, WorldError};

/// What a module's computer asks of its hull this step.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Applied<'a> {
    /// The actuator command; `None`: unpowered (the thrusters spin down, the hull drifts).
    pub command: Option<&'a ActuatorCommand>,
    /// The set point the error is measured against.
    pub reference_eta: Vec3,
    /// The active manoeuvre (index into the log's modes).
    pub spec: u16,
    /// The formation rotation of the module's last step (rad): its edges' heading offset.
    pub rotation_rad: f64,
    /// Whether the step counts in the module's error statistics.
    pub record_stats: bool,
}

/// A formation edge (a, b) kept by module a, and its relative-pose metrics.
#[derive(Clone, Copy, Debug, Default)]
struct OwnedEdge {
    /// The other endpoint.
    b: usize,
    /// Position of the edge in the formation graph's edge order (the summary's order).
    index: usize,
    /// δ_ab of eqs (17)–(19) in the formation frame (m, m, rad).
    delta: Vec3,
    /// Peak position error (m), peak yaw error (rad), last position error's x and y (m)
    /// ([`record_edge`]).
    stats: [f64; 4],
}

/// One module's world: its hull, error statistics, last log row and the formation edges it owns
/// (it is their first endpoint).
///
/// `repr(C)`: what every step reads first, then the owned edges (the first `edge_count`
/// read), then the log row (written on logged steps only), so that the lines a step needs are
/// one address range ([`WorldModule::prefetch`]).
#[derive(Debug)]
#[repr(C)]
pub(crate) struct WorldModule {
    hull: Hull,
    stats: ErrorStats,
    /// The formation rotation of the last step (rad).
    rotation_rad: f64,
    /// J(formation heading) of the last edge metrics (the heading changes only with
    /// RotateIntoWind).
    heading_rotation: RotationCache,
    edge_count: usize,
    edges: [OwnedEdge; MAX_NEIGHBOURS],
    row: Option<LogRow>,
}

impl WorldModule {
    /// Ask for the lines a step reads — the hull, the statistics and the owned edges, not the
    /// unused edge slots nor the log row (the `repr(C)` order) — ahead of the step
    /// ([`crate::prefetch`]).
    #[inline]
    pub fn prefetch(&self) {
        crate::prefetch::range(self, std::mem::offset_of!(Self, edges));
        crate::prefetch::lines(&self.edges[..self.edge_count]);
    }

    /// The hull.
    pub fn hull(&self) -> &Hull {
        &self.hull
    }

    /// The hull, to sense it.
    pub fn hull_mut(&mut self) -> &mut Hull {
        &mut self.hull
    }

    /// Record the relative-pose metrics of this module's edges from its own pose and the other
    /// ends' poses `pose_of(b)`, at the formation heading `heading0` plus its rotation.
    #[inline]
    pub fn record_edges(&mut self, pose_of: impl Fn(usize) -> Vec3, heading0: f64) {
        let eta = self.hull.state().eta;
        let heading = heading0 + self.rotation_rad;
        let j = self.heading_rotation.get(heading);
        for e in &mut self.edges[..self.edge_count] {
            // δ_ab in the Earth frame: `Formation::delta_earth(δ, heading)`, J(heading) δ
            record_edge(&mut e.stats, &eta, &pose_of(e.b), &(j * e.delta));
        }
    }
}

/// What every module's step reads: the model, the period, the settle band, the names.
#[derive(Debug)]
pub(crate) struct StepContext {
    model: VesselModel,
    names: Vec<String>,
    step: TimeStep,
    band_pos: f64,
    band_yaw: f64,
    heading0: f64,
    relative_from_s: f64,
}

impl StepContext {
    /// Module names, by index.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// The control period.
    pub fn step(&self) -> TimeStep {
        self.step
    }

    /// The formation heading (rad).
    pub fn heading0(&self) -> f64 {
        self.heading0
    }

    /// A world failure of module `i`.
    pub fn world_error(&self, i: usize, source: WorldError) -> SimError {
        SimError::World {
            module: self.names[i].clone(),
            source,
        }
    }

    /// Whether the formation metrics of the step at `t_s` count (`metrics.relative_from_s`).
    pub fn metrics_due(&self, t_s: f64) -> bool {
        t_s >= self.relative_from_s
    }

    /// Module `i`'s world step at `t_s`: actuate as `applied` says, the body-frame error against
    /// its set point into the statistics, the log row (if `log_row`), integrate eqs (1)–(2).
    /// Returns the τ applied. Touches only `m`.
    #[inline]
    pub fn step_module(
        &self,
        i: usize,
        m: &mut WorldModule,
        t_s: f64,
        applied: Applied<'_>,
        log_row: bool,
    ) -> Result<Vec3, SimError> {
        let tau = match applied.command {
            Some(cmd) => m.hull.actuate(cmd, self.step),
            None => m.hull.actuate_unpowered(self.step),
        }
        .map_err(|source| self.world_error(i, source))?;
        m.rotation_rad = applied.rotation_rad;
        // metrics on the true LF pose, body-frame error (against the last set point)
        let eta = m.hull.state().eta;
        let e = pose_error(&eta, &applied.reference_eta);
        // J(ψ) of the true heading: the body-frame error here and RK4's first stage below
        let j = rotation(eta.z);
        let eb = j.transpose() * Vec3::new(e.x, e.y, 0.0);
        let err = Vec3::new(eb.x, eb.y, e.z);
        if applied.record_stats {
            m.stats.record(
                t_s,
                self.step.get(),
                &err,
                &tau,
                self.band_pos,
                self.band_yaw,
            );
        }
        if log_row {
            m.row = Some(LogRow {
                t: t_s,
                module: i as u32,
                eta,
                nu: m.hull.state().nu,
                tau,
                eta_d: applied.reference_eta,
                err,
                mode: applied.spec,
            });
        }
        if !m
            .hull
            .integrate_rotated(&self.model, t_s, self.step.get(), &j)
        {
            return Err(SimError::Diverged {
                module: self.names[i].clone(),
                t: t_s,
            });
        }
        Ok(tau)
    }
}

/// The figures of a run the host adds to the summary.
#[derive(Clone, Debug)]
pub(crate) struct RunFigures {
    /// Scenario name.
    pub scenario: String,
    /// Simulated time reached (s).
    pub duration_s: f64,
    /// Steps taken.
    pub steps: u64,
    /// Wall time of the loop (s); 0: not measured.
    pub wall_s: f64,
    /// Network counters (protocol scenarios).
    pub network: Option<NetworkStats>,
}

/// The world of a fleet, stepped by a host: every module's [`WorldModule`], the log, the
/// formation edges and the minimum separation.
#[derive(Debug)]
pub(crate) struct Stepper {
    ctx: StepContext,
    modules: Vec<WorldModule>,
    log: Log,
    log_every: u64,
    log_modules: usize,
    /// The formation edges (a, b), in graph order; their metrics are kept by module a.
    edges: Vec<(usize, usize)>,
    /// Whether the minimum separation is kept (protocol fleets: small).
    track_separation: bool,
    min_separation: f64,
    /// Every hull's pose, gathered for the fleet-wide metrics (no allocation per step).
    poses: Vec<Vec3>,
}

impl Stepper {
    /// The world of `formation` (its hulls `hulls`, in module order) under `scenario`; the log
    /// names the manoeuvres `modes`, and reserves room for about `steps` steps. The minimum
    /// separation is kept if `track_separation`.
    pub fn new(
        hulls: Vec<Hull>,
        model: VesselModel,
        formation: &Formation,
        scenario: &Scenario,
        modes: Vec<String>,
        steps: u64,
        track_separation: bool,
    ) -> Result<Self, SimError> {
        let window = StatsWindow {
            from_s: scenario.metrics.stats_from_s,
            hold_s: scenario.metrics.stats_hold_s,
        };
        let mut modules: Vec<WorldModule> = hulls
            .into_iter()
            .map(|hull| WorldModule {
                hull,
                stats: ErrorStats::with_window(window),
                row: None,
                edges: [OwnedEdge::default(); MAX_NEIGHBOURS],
                edge_count: 0,
                rotation_rad: 0.0,
                heading_rotation: RotationCache::default(),
            })
            .collect();
        let g = &formation.graph;
        let mut edges = Vec::with_capacity(g.edge_count());
        for e in g.edge_indices() {
            let Some((x, y)) = g.edge_endpoints(e) else {
                continue;
            };
            let (first, b, index) = (g[x], g[y], edges.len());
            edges.push((first, b));
            // an edge's first endpoint is one of its ends' neighbours, and a stack has at most
            // MAX_NEIGHBOURS of them (checked when the stacks were built)
            let owner = &mut modules[first];
            if owner.edge_count == MAX_NEIGHBOURS {
                return Err(SimError::Onboard {
                    module: formation.names[first].clone(),
                    source: OnboardError::TooManyNeighbours(MAX_NEIGHBOURS + 1),
                });
            }
            owner.edges[owner.edge_count] = OwnedEdge {
                b,
                index,
                delta: g[e].delta,
                stats: [0.0; 4],
            };
            owner.edge_count += 1;
        }
        let n_log = modules.len().min(scenario.log.max_modules);
        let log_every = scenario.log.every_n_steps;
        let log = Log {
            modules: formation.names.clone(),
            modes,
            // the row count is bounded at load (limits::MAX_LOG_ROWS); reserve at most 64 k
            // rows up front and let the vector grow past that
            rows: Vec::with_capacity(
                ((steps as usize / log_every + 1).saturating_mul(n_log)).min(1 << 16),
            ),
        };
        let poses = modules.iter().map(|m| m.hull.state().eta).collect();
        Ok(Self {
            ctx: StepContext {
                model,
                names: formation.names.clone(),
                step: TimeStep::from(scenario.dt_s),
                band_pos: scenario.metrics.settle_pos_m,
                band_yaw: scenario.metrics.settle_yaw_deg.to_radians(),
                heading0: formation.heading0,
                relative_from_s: scenario.metrics.relative_from_s,
            },
            modules,
            log,
            log_every: log_every as u64,
            log_modules: scenario.log.max_modules,
            edges,
            track_separation,
            min_separation: f64::INFINITY,
            poses,
        })
    }

    /// What every module's step reads.
    pub fn context(&self) -> &StepContext {
        &self.ctx
    }

    /// The context and every module, to step them (on threads, in any order).
    pub fn split_mut(&mut self) -> (&StepContext, &mut [WorldModule]) {
        (&self.ctx, &mut self.modules)
    }

    /// Number of modules.
    #[cfg_attr(not(feature = "zenoh"), allow(dead_code))] // the zenoh world's
    pub fn len(&self) -> usize {
        self.modules.len()
    }

    /// Module `i`'s hull, or `None` past the fleet.
    pub fn hull(&self, i: usize) -> Option<&Hull> {
        self.modules.get(i).map(|m| &m.hull)
    }

    /// Every hull, in module order.
    pub fn hulls(&self) -> impl Iterator<Item = &Hull> {
        self.modules.iter().map(|m| &m.hull)
    }

    /// Module `i`'s hull, to sense it (panics past the fleet, like indexing).
    #[cfg_attr(not(feature = "zenoh"), allow(dead_code))] // the zenoh world's
    pub fn hull_mut(&mut self, i: usize) -> &mut Hull {
        &mut self.modules[i].hull
    }

    /// The hulls, for a host that steps them itself.
    pub fn into_hulls(self) -> Vec<Hull> {
        self.modules.into_iter().map(|m| m.hull).collect()
    }

    /// The log so far.
    #[cfg_attr(not(feature = "zenoh"), allow(dead_code))] // the zenoh world's
    pub fn log(&self) -> &Log {
        &self.log
    }

    /// How many modules (the first ones) write a log row at step `k` (0 on steps not logged).
    pub fn log_modules_at(&self, k: u64) -> usize {
        if k.is_multiple_of(self.log_every) {
            self.log_modules
        } else {
            0
        }
    }

    /// Apply the world's part of `action` at `t_s` to module `i`'s hull.
    pub fn apply_event(
        &mut self,
        i: usize,
        action: &ResolvedAction,
        t_s: f64,
    ) -> Result<(), SimError> {
        super::events::apply_to_hull(action, &mut self.modules[i].hull, t_s)
            .map_err(|source| self.ctx.world_error(i, source))
    }

    /// [`StepContext::step_module`] for module `i`, its log row (if `log_row`) appended to the
    /// log at once.
    #[cfg_attr(not(feature = "zenoh"), allow(dead_code))] // the zenoh world's
    pub fn step_module(
        &mut self,
        i: usize,
        t_s: f64,
        applied: Applied<'_>,
        log_row: bool,
    ) -> Result<Vec3, SimError> {
        let tau = self
            .ctx
            .step_module(i, &mut self.modules[i], t_s, applied, log_row)?;
        if log_row {
            self.push_row(i);
        }
        Ok(tau)
    }

    /// Append module `i`'s row of this step to the log (the host calls this in module order).
    pub fn push_row(&mut self, i: usize) {
        if let Some(row) = self.modules[i].row {
            self.log.rows.push(row);
        }
    }

    /// The relative-pose metrics of every formation edge from the poses now, if the step at
    /// `t_s` counts ([`StepContext::metrics_due`]).
    pub fn record_edges(&mut self, t_s: f64) {
        if !self.ctx.metrics_due(t_s) {
            return;
        }
        for (p, m) in self.poses.iter_mut().zip(&self.modules) {
            *p = m.hull.state().eta;
        }
        let poses = &self.poses;
        for m in &mut self.modules {
            m.record_edges(|b| poses[b], self.ctx.heading0);
        }
    }

    /// Hull separation (centre to centre) between every pair, if it is kept.
    pub fn record_separation(&mut self) {
        if self.track_separation {
            for a in 0..self.modules.len() {
                for b in a + 1..self.modules.len() {
                    let d = self.modules[a].hull.state().eta - self.modules[b].hull.state().eta;
                    self.min_separation = self.min_separation.min(d.x.hypot(d.y));
                }
            }
        }
    }

    /// The end of a step at `t_s` over the fleet: [`Self::record_edges`] and
    /// [`Self::record_separation`].
    #[cfg_attr(not(feature = "zenoh"), allow(dead_code))] // the zenoh world's
    pub fn end_step(&mut self, t_s: f64) {
        self.record_edges(t_s);
        self.record_separation();
    }

    /// The summary of the run and the log. Each module's summary holds its error statistics
    /// and thruster wear; `onboard(i, summary)` adds what its computer reports (switches,
    /// final manoeuvre, protocol state, refusals).
    pub fn finish(
        self,
        run: RunFigures,
        mut onboard: impl FnMut(usize, &mut ModuleSummary),
    ) -> (Summary, Log) {
        let names = &self.ctx.names;
        let dt = self.ctx.step.get();
        let modules = self
            .modules
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let mut sum = m.stats.summary(&names[i], dt);
                if let Some(t) = m.hull.thrusters() {
                    let w = t.wear();
                    sum.peak_thrust_n = w.peak_thrust_n;
                    sum.thruster_travel_rad = w.angle_travel_rad;
                    sum.thrust_travel_n = w.thrust_travel_n;
                }
                onboard(i, &mut sum);
                sum
            })
            .collect();
        let mut edge_stats = vec![[0.0; 3]; self.edges.len()];
        for m in &self.modules {
            for e in &m.edges[..m.edge_count] {
                edge_stats[e.index] = edge_figures(&e.stats);
            }
        }
        let wall_s = run.wall_s;
        let summary = Summary {
            scenario: run.scenario,
            duration_s: run.duration_s,
            steps: run.steps,
            wall_s,
            real_time_factor: if wall_s > 0.0 {
                run.duration_s / wall_s
            } else {
                f64::INFINITY
            },
            module_count: self.modules.len(),
            modules,
            edges: self
                .edges
                .iter()
                .zip(&edge_stats)
                .map(|(&(a, b), st)| EdgeSummary {
                    a: names[a].clone(),
                    b: names[b].clone(),
                    peak_rel_pos_error_m: st[0],
                    peak_rel_yaw_error_deg: st[1].to_degrees(),
                    final_rel_pos_error_m: st[2],
                })
                .collect(),
            peak_relative_pos_error_m: edge_stats.iter().map(|s| s[0]).fold(0.0, f64::max),
            min_separation_m: self
                .min_separation
                .is_finite()
                .then_some(self.min_separation),
            final_spacing_error_m: edge_stats.iter().map(|s| s[2]).fold(0.0, f64::max),
            network: run.network,
        };
        (summary, self.log)
    }
}
