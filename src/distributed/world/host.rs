//! The world process's state ([`WorldHost`]): start-up (the world built, the zenoh side
//! opened, every node ready) and shutdown (the nodes stopped, their reports collected).

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use zenoh::Wait;

use super::WorldOptions;
use super::inbox::Inbox;
use super::link::Link;
use super::node_state::NodeState;
use crate::distributed::guard::ActuatorLimits;
use crate::distributed::refusal::Refusals;
use crate::distributed::{DistError, StopFlag, recv};
use crate::sim::LoadedScenario;
use crate::sim::assemble::build_world;
use crate::sim::resolve::{ResolvedEvent, resolve};
use crate::sim::scenario::Scenario;
use crate::sim::stepper::Stepper;

/// The world process: the [`Stepper`] (hulls, statistics, log, formation metrics), the
/// scenario's world events, the nodes as heard ([`Inbox`]) and the zenoh [`Link`].
pub(super) struct WorldHost<'a> {
    pub(super) opts: &'a WorldOptions,
    pub(super) scenario: &'a Scenario,
    pub(super) world: Stepper,
    /// The scenario's events with a world part (file order).
    pub(super) events: Vec<ResolvedEvent>,
    pub(super) next_event: usize,
    pub(super) has_network: bool,
    /// Ticks to run.
    pub(super) total: u64,
    pub(super) dt: f64,
    pub(super) inbox: Inbox,
    pub(super) link: Link,
    pub(super) tick: u64,
    pub(super) overruns: u64,
    pub(super) interrupted: bool,
    pub(super) loop_start: Instant,
}

impl<'a> WorldHost<'a> {
    /// Build the world (the hulls of `loaded`, as the simulator's) and open the zenoh side.
    pub(super) fn start(
        loaded: &'a LoadedScenario,
        opts: &'a WorldOptions,
    ) -> Result<Self, DistError> {
        // the world's side only: the hulls, no stack (each node builds its own)
        let r = resolve(loaded)?;
        let hulls = build_world(&r)?;
        let s = &loaded.scenario;
        let dt = s.dt_s.get();
        let names = r.formation.names.clone();
        let n = names.len();
        let events: Vec<_> = r
            .events
            .into_iter()
            .filter(|e| e.action.touches_hull())
            .collect();
        let duration = opts
            .duration_s
            .unwrap_or(s.duration_s.get())
            .min(s.duration_s.get());
        let total = (duration / dt).round() as u64;
        let modes: Vec<String> = r
            .library
            .specs()
            .iter()
            .map(|c| c.spec.name.clone())
            .collect();
        let specs = modes.len();
        let has_network = r.protocol.is_some();
        // what each hull's actuators accept
        let limits: Vec<ActuatorLimits> = hulls
            .iter()
            .map(|h| match h.thrusters() {
                Some(t) => {
                    ActuatorLimits::Thrusters(t.specs().iter().map(|x| x.max_thrust_n).collect())
                }
                None => ActuatorLimits::Force(s.controller.force_limit),
            })
            .collect();
        let world = Stepper::new(
            hulls,
            r.class.model,
            &r.formation,
            s,
            modes,
            total,
            has_network,
        )?;
        let link = Link::open(opts, &names)?;
        let now = Instant::now();
        let nodes = names.iter().map(|m| NodeState::new(m, n, now)).collect();
        let inbox = Inbox {
            fleet: opts.fleet.clone(),
            names,
            limits,
            specs,
            realtime: opts.realtime,
            dt,
            nodes,
            errors: Refusals::default(),
            traces: BTreeMap::new(),
            dead: Vec::new(),
            cmd_lat: Vec::with_capacity(total as usize * n),
            round_trip: Vec::with_capacity(total as usize * n),
        };
        Ok(Self {
            opts,
            scenario: s,
            world,
            events,
            next_event: 0,
            has_network,
            total,
            dt,
            inbox,
            link,
            tick: 0,
            overruns: 0,
            interrupted: false,
            loop_start: Instant::now(),
        })
    }

    /// `"lockstep"` or `"realtime"`.
    pub(super) fn mode(&self) -> &'static str {
        if self.opts.realtime {
            "realtime"
        } else {
            "lockstep"
        }
    }

    /// Start-up: every node ready and every measurement publisher matched.
    pub(super) fn wait_ready(&mut self, stop: &StopFlag) -> Result<(), DistError> {
        let start = Instant::now();
        loop {
            if stop.is_set() {
                return Err(DistError::Interrupted);
            }
            let mut unmatched = Vec::new();
            for (i, p) in self.link.meas_pubs.iter().enumerate() {
                if !self.inbox.nodes[i].ready || !p.matching_status().wait()?.matching() {
                    unmatched.push(self.inbox.names[i].clone());
                }
            }
            if unmatched.is_empty() {
                break;
            }
            if start.elapsed() > self.opts.startup_timeout {
                return Err(DistError::Startup(format!(
                    "nodes not ready: {}",
                    unmatched.join(", ")
                )));
            }
            if let Some(ev) = recv(&self.link.rx, Duration::from_millis(50)) {
                self.inbox.handle(ev, 0);
            }
        }
        eprintln!(
            "world: {} node(s) ready after {:.2} s; {} ticks {}",
            self.inbox.nodes.len(),
            start.elapsed().as_secs_f64(),
            self.total,
            if self.opts.realtime {
                "realtime"
            } else {
                "lock-step"
            }
        );
        Ok(())
    }

    /// Stop the nodes and collect their final reports and every trace message (at most 5 s),
    /// then close the session.
    pub(super) fn shutdown(&mut self) -> Result<(), DistError> {
        let stop_start = Instant::now();
        let mut last_stop = Instant::now() - Duration::from_secs(1);
        loop {
            let nodes = &self.inbox.nodes;
            let waiting: Vec<usize> = (0..nodes.len())
                .filter(|&i| {
                    nodes[i].alive
                        && nodes[i]
                            .final_report
                            .as_ref()
                            .is_none_or(|f| nodes[i].traces < f.trace_messages)
                })
                .collect();
            if waiting.is_empty() || stop_start.elapsed() > Duration::from_secs(5) {
                break;
            }
            if last_stop.elapsed() > Duration::from_millis(500) {
                for &i in &waiting {
                    if self.inbox.nodes[i].final_report.is_none() {
                        let stop = self.link.stop_bytes.clone();
                        self.link.meas_pubs[i].put(stop).wait()?;
                    }
                }
                last_stop = Instant::now();
            }
            if let Some(ev) = recv(&self.link.rx, Duration::from_millis(50)) {
                self.inbox.handle(ev, self.tick);
            }
        }
        let _ = self.link.session.close().wait();
        Ok(())
    }
}
