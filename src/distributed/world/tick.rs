//! One tick of the world ([`WorldHost::tick`]): world events, sense and publish, gather the
//! commands, step the world.

use std::time::{Duration, Instant};

use zenoh::Wait;

use super::host::WorldHost;
use super::link::Pub;
use super::node_state::NodeState;
use crate::distributed::wire::{self, Body, MeasMsg, Sender};
use crate::distributed::{DistError, StopFlag, recv};

impl WorldHost<'_> {
    /// One tick: world events, sense and publish, gather the commands, step the world.
    /// `false`: interrupted by `stop` (the tick is not stepped).
    pub(super) fn tick(&mut self, stop: &StopFlag) -> Result<bool, DistError> {
        if stop.is_set() {
            return Ok(false);
        }
        let t = self.tick as f64 * self.dt;
        self.apply_events(t)?;
        let tick_start = self.loop_start + Duration::from_secs_f64(t);
        if self.opts.realtime {
            let now = Instant::now();
            if tick_start > now {
                std::thread::sleep(tick_start - now);
            }
        }
        let meas_all = self.publish_measurements(t)?;
        let deadline = tick_start + Duration::from_secs_f64(self.dt);
        if !self.gather_commands(&meas_all, deadline, stop)? {
            return Ok(false);
        }
        self.step_world(t)?;
        if self.opts.realtime && Instant::now() > deadline + Duration::from_secs_f64(self.dt) {
            self.overruns += 1;
        }
        self.tick += 1;
        Ok(true)
    }

    /// The scenario's world events due at `t` (disturbances, thruster and sensor faults).
    fn apply_events(&mut self, t: f64) -> Result<(), DistError> {
        while let Some(ev) = self.events.get(self.next_event)
            && ev.at_s <= t + 1e-9
        {
            let range = match ev.module {
                Some(i) => i.index()..i.index() + 1,
                None => 0..self.world.len(),
            };
            for i in range {
                self.world.apply_event(i, &ev.action, t)?;
            }
            self.next_event += 1;
        }
        Ok(())
    }

    /// Every hull senses; each live node is sent its measurement with the message counts it
    /// must wait for. Returns the sealed measurements (for resends).
    fn publish_measurements(&mut self, t: f64) -> Result<Vec<Vec<u8>>, DistError> {
        let n = self.world.len();
        let tick = self.tick;
        let fleet = self.opts.fleet.as_str();
        let meas_all: Vec<Vec<u8>> = (0..n)
            .map(|i| -> Result<Vec<u8>, DistError> {
                let hull = self.world.hull_mut(i);
                let m = hull.sense(t, self.dt);
                let m = m.map_err(|source| self.world.context().world_error(i, source))?;
                let fb = self.world.hull_mut(i).feedback();
                let expect = (0..n).map(|j| self.inbox.nodes[j].sent_to[i]).collect();
                Ok(wire::seal(
                    fleet,
                    Sender::World,
                    Body::Meas(MeasMsg {
                        tick,
                        measurement: m,
                        tau: fb.tau,
                        thrusters: fb.thrusters.to_vec(),
                        expect,
                    }),
                )?)
            })
            .collect::<Result<_, _>>()?;
        for (i, node) in self.inbox.nodes.iter_mut().enumerate() {
            node.cmd = None;
            if node.alive {
                node.meas_published = Some((tick, wire::wall_ns()));
                node.asked_at = Instant::now();
                self.link.meas_pubs[i].put(meas_all[i].clone()).wait()?;
            }
        }
        stop_the_dead(
            &mut self.inbox.nodes,
            &self.link.meas_pubs,
            &self.link.stop_bytes,
        )?;
        Ok(meas_all)
    }

    /// Every live node's command for this tick (lock-step: as soon as all are in; realtime:
    /// until `deadline`). `false`: interrupted by `stop`.
    fn gather_commands(
        &mut self,
        meas_all: &[Vec<u8>],
        deadline: Instant,
        stop: &StopFlag,
    ) -> Result<bool, DistError> {
        let realtime = self.opts.realtime;
        let mut last_resend = Instant::now();
        loop {
            let nodes = &self.inbox.nodes;
            let waiting: Vec<usize> = (0..nodes.len())
                .filter(|&i| nodes[i].alive && nodes[i].cmd.is_none())
                .collect();
            if waiting.is_empty() {
                return Ok(true);
            }
            let now = Instant::now();
            if realtime && now >= deadline {
                return Ok(true);
            }
            if stop.is_set() {
                return Ok(false);
            }
            self.inbox
                .time_out(&waiting, self.opts.node_timeout, self.tick);
            if !realtime && last_resend.elapsed() > Duration::from_millis(500) {
                // a measurement may have gone before the node's subscription: say it again
                for &i in &waiting {
                    if self.inbox.nodes[i].alive {
                        self.link.meas_pubs[i].put(meas_all[i].clone()).wait()?;
                    }
                }
                last_resend = Instant::now();
            }
            let wait = if realtime {
                deadline.saturating_duration_since(now)
            } else {
                Duration::from_millis(100)
            };
            if let Some(ev) = recv(&self.link.rx, wait) {
                self.inbox.handle(ev, self.tick);
            }
        }
    }

    /// In module order, each node's command applied to its hull ([`Stepper::step_module`]:
    /// actuate, statistics, log row, integrate); then the formation metrics.
    fn step_world(&mut self, t: f64) -> Result<(), DistError> {
        let n_log = self.world.log_modules_at(self.tick);
        for i in 0..self.world.len() {
            let node = &mut self.inbox.nodes[i];
            node.take_command(self.tick, &self.inbox.limits[i]);
            self.world.step_module(i, t, node.applied(), i < n_log)?;
        }
        self.world.end_step(t);
        Ok(())
    }
}

/// Send the stop to every node declared dead, once a second: a stalled process that resumes
/// ends (it sends its final report) instead of acting on a world that went on without it.
fn stop_the_dead(nodes: &mut [NodeState], pubs: &[Pub], stop: &[u8]) -> Result<(), DistError> {
    for (node, p) in nodes.iter_mut().zip(pubs) {
        if !node.alive
            && node.final_report.is_none()
            && node
                .last_stop
                .is_none_or(|t| t.elapsed() > Duration::from_secs(1))
        {
            p.put(stop.to_vec()).wait()?;
            node.last_stop = Some(Instant::now());
        }
    }
    Ok(())
}
