//! The end of a run ([`WorldHost::report`]): the output, as the simulator's, and the
//! distributed figures.

use super::host::WorldHost;
use super::inbox::Inbox;
use super::node_state::NodeState;
use super::{DistStats, NodeFigures, WorldReport};
use crate::distributed::wire::Latency;
use crate::network::NetworkStats;
use crate::protocol::trace::TraceEntry;
use crate::sim::ModuleSummary;
use crate::sim::runner::{ModuleSwitch, RunOutput};
use crate::sim::stepper::RunFigures;

impl WorldHost<'_> {
    /// The output, as the simulator's, and the distributed figures; `wall_s`: the tick loop's.
    pub(super) fn report(self, wall_s: f64) -> WorldReport {
        let mode = self.mode();
        let WorldHost {
            scenario,
            world,
            mut inbox,
            tick,
            overruns,
            interrupted,
            has_network,
            dt,
            ..
        } = self;
        let t = tick as f64 * dt;
        let mut network = NetworkStats::default();
        for f in inbox.nodes.iter().filter_map(|x| x.final_report.as_ref()) {
            network.sent += f.sent;
            network.dropped += f.dropped;
            network.duplicated += f.duplicated;
            network.delivered += f.delivered;
        }
        let run = RunFigures {
            scenario: scenario.name.clone(),
            duration_s: t,
            steps: tick,
            wall_s,
            network: has_network.then_some(network),
        };
        let (summary, log) = world.finish(run, |i, sum| node_summary(&mut inbox.nodes[i], sum));
        let names = &inbox.names;
        let mut switches: Vec<ModuleSwitch> = inbox
            .nodes
            .iter()
            .enumerate()
            .flat_map(|(i, node)| {
                node.switches.iter().map(move |sw| ModuleSwitch {
                    module: names[i].clone(),
                    switch: sw.clone(),
                })
            })
            .collect();
        switches.sort_by(|x, y| x.switch.t_s.total_cmp(&y.switch.t_s));
        let protocol_trace: Vec<TraceEntry> = std::mem::take(&mut inbox.traces)
            .into_values()
            .flatten()
            .collect();
        let stats = dist_stats(mode, tick, t, wall_s, overruns, interrupted, inbox);
        WorldReport {
            output: RunOutput {
                summary,
                log,
                switches,
                protocol_trace,
            },
            stats,
        }
    }
}

/// What node `node` reported into its module's summary (and its figures).
fn node_summary(node: &mut NodeState, sum: &mut ModuleSummary) {
    sum.manoeuvre_switches = node.switches.len();
    match &node.final_report {
        Some(f) => {
            sum.final_manoeuvre = f.final_manoeuvre.clone();
            sum.protocol_state = f.protocol_state.clone();
            sum.refusals = f.refusals.clone();
            node.fig.wire_errors = f.wire_errors;
            node.fig.refused = f.refused.clone();
            node.fig.late_messages = f.late_messages;
            node.fig.peer_latency = f.peer_latency;
            node.fig.lost_peers = f.lost_peers;
            node.fig.barrier_timeouts = f.barrier_timeouts;
            node.fig.stale_measurements = f.stale_measurements;
            node.fig.reported = true;
        }
        None => {
            sum.final_manoeuvre = node
                .switches
                .last()
                .map_or_else(|| "?".to_string(), |sw| sw.to.clone());
            sum.protocol_state = None;
        }
    }
}

/// The distributed figures of a run of `ticks` ticks (`t` simulated seconds, `wall_s` wall).
fn dist_stats(
    mode: &str,
    ticks: u64,
    t: f64,
    wall_s: f64,
    overruns: u64,
    interrupted: bool,
    mut inbox: Inbox,
) -> DistStats {
    let figs: Vec<NodeFigures> = inbox.nodes.iter().map(|x| x.fig.clone()).collect();
    let errors = &inbox.errors;
    DistStats {
        mode: mode.to_string(),
        ticks,
        wall_s,
        sim_s_per_wall_s: if wall_s > 0.0 { t / wall_s } else { 0.0 },
        missed_deadlines: figs.iter().map(|f| f.missed_deadlines).sum(),
        overruns,
        wire_errors: errors.total(),
        wire_errors_total: errors.total() + figs.iter().map(|f| f.wire_errors).sum::<u64>(),
        refused: errors.counts().clone(),
        refused_total: {
            let mut all = errors.counts().clone();
            for f in &figs {
                for (r, c) in &f.refused {
                    *all.entry(*r).or_default() += c;
                }
            }
            all
        },
        dead_nodes: std::mem::take(&mut inbox.dead),
        cmd_latency: Latency::of(&mut inbox.cmd_lat),
        round_trip: Latency::of(&mut inbox.round_trip),
        nodes: figs,
        interrupted,
    }
}
