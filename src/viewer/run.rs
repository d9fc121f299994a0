//! A run's page data ([`ReplayData::from_run`]): the modules shown, the decimated pose series,
//! the manoeuvre lanes, the protocol lanes and message chart from the protocol trace, the
//! refusals and contract marks.

use super::{
    MAX_MESSAGES, MAX_SAMPLES, Message, MessageFate, ModuleInfo, RefusalMark, ReplayData,
    RunExtras, Series, Span, index_of, r3,
};
use crate::protocol::trace::{SentRecord, TraceEntry, TraceEvent, TriggerRecord};
use crate::sim::log::Log;
use crate::sim::runner::ModuleSwitch;
use crate::sim::{ModuleSummary, RunOutput};

impl ReplayData {
    /// The page data of a run.
    pub fn from_run(o: &RunOutput, extras: &RunExtras) -> ReplayData {
        let (names, n_logged) = shown_modules(o);
        let idx = |n: &str| index_of(&names, n);
        let (keep, series, mut note) = pose_series(&o.log, n_logged);
        let t_end = o.summary.duration_s;
        let manoeuvres = manoeuvre_lanes(&o.switches, &names, t_end);
        let (protocol, messages) = protocol_lanes(&o.protocol_trace, &names, t_end);
        if messages.len() >= MAX_MESSAGES {
            if !note.is_empty() {
                note.push_str("; ");
            }
            note.push_str(&format!("message chart: first {MAX_MESSAGES} messages"));
        }
        let refusals = refusal_marks(&o.summary.modules, &names);
        let berths = extras
            .berths
            .iter()
            .filter_map(|(m, st, b)| Some((idx(m)?, idx(st)?, [r3(b[0]), r3(b[1]), r3(b[2])])))
            .collect();
        ReplayData {
            title: o.summary.scenario.clone(),
            kind: "run".into(),
            modules: names
                .iter()
                .map(|n| ModuleInfo {
                    name: n.clone(),
                    length_m: extras.hull_m.0,
                    beam_m: extras.hull_m.1,
                })
                .collect(),
            t: keep.iter().map(|&t| r3(t)).collect(),
            series,
            berths,
            manoeuvres,
            protocol,
            messages,
            t_end,
            note,
            contracts_exceeded: o
                .summary
                .modules
                .iter()
                .flat_map(|m| {
                    let i = idx(&m.id);
                    m.contracts_exceeded
                        .iter()
                        .filter_map(move |c| Some((i?, r3(c.t_s), c.manoeuvre.clone())))
                })
                .collect(),
            refusals,
        }
    }
}

/// The modules shown: the logged ones, then any other module the protocol trace names (and
/// the switch log, up to 24 in all); and how many are logged.
fn shown_modules(o: &RunOutput) -> (Vec<String>, usize) {
    let log = &o.log;
    let n_logged = log.rows.iter().map(|r| r.module + 1).max().unwrap_or(0) as usize;
    let mut names: Vec<String> = log.modules.iter().take(n_logged).cloned().collect();
    for e in &o.protocol_trace {
        if !names.contains(&e.module) {
            names.push(e.module.clone());
        }
    }
    for s in &o.switches {
        if !names.contains(&s.module) && names.len() < 24 {
            names.push(s.module.clone());
        }
    }
    (names, n_logged)
}

/// Frames: the log's distinct row times, decimated to at most [`MAX_SAMPLES`] samples, and
/// each logged module's series over them; the note says when it was decimated.
fn pose_series(log: &Log, n_logged: usize) -> (Vec<f64>, Vec<Series>, String) {
    let mut times: Vec<f64> = vec![];
    for r in &log.rows {
        if times.last() != Some(&r.t) {
            times.push(r.t);
        }
    }
    let stride = if n_logged == 0 {
        1
    } else {
        (times.len() * n_logged).div_ceil(MAX_SAMPLES).max(1)
    };
    let mut note = String::new();
    if stride > 1 {
        note = format!(
            "decimated: one logged sample in {stride} ({} frames × {n_logged} modules; \
             limit {MAX_SAMPLES} samples)",
            times.len().div_ceil(stride)
        );
    }
    let keep: Vec<f64> = times.iter().step_by(stride).copied().collect();
    let mut series = vec![Series::default(); n_logged];
    let mut ti = 0usize;
    let mut last_t = f64::NAN;
    for r in &log.rows {
        if r.t != last_t {
            if !last_t.is_nan() {
                ti += 1;
            }
            last_t = r.t;
        }
        if !ti.is_multiple_of(stride) {
            continue;
        }
        let frame = ti / stride;
        let s = &mut series[r.module as usize];
        if s.frames.len() == frame {
            s.frames.push([
                r3(r.eta.x),
                r3(r.eta.y),
                r3(r.eta.z),
                r3(r.eta_d.x),
                r3(r.eta_d.y),
                r3(r.eta_d.z),
                r3(r.tau.x),
                r3(r.tau.y),
            ]);
        }
    }
    (keep, series, note)
}

/// Manoeuvre lanes from the switch log.
fn manoeuvre_lanes(switches: &[ModuleSwitch], names: &[String], t_end: f64) -> Vec<Vec<Span>> {
    let mut manoeuvres = vec![vec![]; names.len()];
    for s in switches {
        if let Some(i) = index_of(names, &s.module) {
            let lane: &mut Vec<Span> = &mut manoeuvres[i];
            if let Some(last) = lane.last_mut() {
                last.t1 = s.switch.t_s;
            } else {
                lane.push(Span {
                    t0: 0.0,
                    t1: s.switch.t_s,
                    state: s.switch.from.clone(),
                });
            }
            lane.push(Span {
                t0: s.switch.t_s,
                t1: t_end,
                state: s.switch.to.clone(),
            });
        }
    }
    manoeuvres
}

/// The supervisors' refusals (the first [`MAX_MESSAGES`]), by time then module.
fn refusal_marks(modules: &[ModuleSummary], names: &[String]) -> Vec<RefusalMark> {
    let mut refusals = vec![];
    for m in modules {
        let Some(i) = index_of(names, &m.id) else {
            continue;
        };
        for r in &m.refusals {
            if refusals.len() < MAX_MESSAGES {
                refusals.push(RefusalMark {
                    module: i,
                    t: r3(r.t_s),
                    manoeuvre: r.manoeuvre.clone(),
                    why: r.condition.clone(),
                });
            }
        }
    }
    refusals.sort_by(|a, b| a.t.total_cmp(&b.t).then(a.module.cmp(&b.module)));
    refusals
}

/// Protocol-state lanes and the message list from a run's protocol trace. Sends are matched to
/// deliveries in FIFO order per (sender, receiver, message, payload).
fn protocol_lanes(
    trace: &[TraceEntry],
    names: &[String],
    t_end: f64,
) -> (Vec<Vec<Span>>, Vec<Message>) {
    let mut chart = Chart {
        names,
        t_end,
        lanes: vec![vec![]; names.len()],
        msgs: vec![],
        delivered_once: vec![],
    };
    for e in trace {
        let Some(i) = index_of(names, &e.module) else {
            continue;
        };
        match &e.event {
            TraceEvent::Transition {
                from,
                to,
                trigger,
                sent,
                ..
            } => chart.transition(e, i, from, to, trigger, sent),
            TraceEvent::Ignored { state, trigger } => chart.deliver(e, i, trigger, state, false),
            TraceEvent::Dropped {
                to,
                message,
                payload,
                ..
            } => chart.dropped(i, to, message, *payload),
            TraceEvent::Duplicated { .. } => {}
            TraceEvent::DuplicateDiscarded {
                from,
                message,
                payload,
            } => {
                // the copy arrived and the duplicate filter dropped it: drawn as ignored
                let trigger = TriggerRecord::Receive {
                    message: message.clone(),
                    from: from.clone(),
                    payload: *payload,
                };
                chart.deliver(e, i, &trigger, "duplicate discarded", false);
            }
        }
    }
    (chart.lanes, chart.msgs)
}

/// The protocol lanes and message chart being drawn from a trace.
struct Chart<'a> {
    names: &'a [String],
    t_end: f64,
    lanes: Vec<Vec<Span>>,
    msgs: Vec<Message>,
    delivered_once: Vec<bool>,
}

impl Chart<'_> {
    /// Module `i`'s transition `from` → `to` at entry `e`: its lane, the message that
    /// triggered it (delivered) and the messages it sent (in flight).
    fn transition(
        &mut self,
        e: &TraceEntry,
        i: usize,
        from: &str,
        to: &str,
        trigger: &TriggerRecord,
        sent: &[SentRecord],
    ) {
        let lane = &mut self.lanes[i];
        if lane.is_empty() {
            lane.push(Span {
                t0: 0.0,
                t1: self.t_end,
                state: from.to_string(),
            });
        }
        if from != to {
            if let Some(l) = lane.last_mut() {
                l.t1 = e.t_s;
            }
            lane.push(Span {
                t0: e.t_s,
                t1: self.t_end,
                state: to.to_string(),
            });
        }
        self.deliver(e, i, trigger, to, true);
        for s in sent {
            if self.msgs.len() >= MAX_MESSAGES {
                break;
            }
            if let Some(j) = index_of(self.names, &s.to) {
                self.msgs.push(Message {
                    t_send: e.t_s,
                    t_recv: None,
                    from: i,
                    to: j,
                    name: s.message.clone(),
                    payload: s.payload,
                    fate: MessageFate::InFlight,
                    duplicate: false,
                    state_after: None,
                });
                self.delivered_once.push(false);
            }
        }
    }

    /// The network lost module `i`'s last `message` in flight to `to`.
    fn dropped(&mut self, i: usize, to: &str, message: &str, payload: i8) {
        if let Some(j) = index_of(self.names, to)
            && let Some(k) = self.msgs.iter().rposition(|m| {
                m.from == i
                    && m.to == j
                    && m.name == message
                    && m.payload == payload
                    && m.fate == MessageFate::InFlight
            })
        {
            self.msgs[k].fate = MessageFate::Lost;
        }
    }

    /// Module `i` received the message of `trigger` at entry `e` (acted on if `fired`, else
    /// ignored) and is in `state` after it: the first matching message in flight, or else a
    /// duplicate of the last delivered one.
    fn deliver(
        &mut self,
        e: &TraceEntry,
        i: usize,
        trigger: &TriggerRecord,
        state: &str,
        fired: bool,
    ) {
        let TriggerRecord::Receive {
            message,
            from,
            payload,
        } = trigger
        else {
            return;
        };
        let Some(j) = index_of(self.names, from) else {
            return;
        };
        let fate = if fired {
            MessageFate::Delivered
        } else {
            MessageFate::Ignored
        };
        let msgs = &mut self.msgs;
        let matches =
            |m: &Message| m.from == j && m.to == i && &m.name == message && m.payload == *payload;
        if let Some(k) = msgs
            .iter()
            .position(|m| matches(m) && m.fate == MessageFate::InFlight && m.t_send <= e.t_s)
        {
            msgs[k].t_recv = Some(e.t_s);
            msgs[k].fate = fate;
            msgs[k].state_after = Some(state.to_string());
            self.delivered_once[k] = true;
        } else if let Some(k) = msgs
            .iter()
            .rposition(|m| matches(m) && m.t_send <= e.t_s && m.t_recv.is_some())
        {
            // A second delivery of an already delivered message: the network duplicated it.
            if msgs.len() < MAX_MESSAGES {
                let mut d = msgs[k].clone();
                d.t_recv = Some(e.t_s);
                d.fate = fate;
                d.duplicate = true;
                d.state_after = Some(state.to_string());
                msgs.push(d);
                self.delivered_once.push(true);
            }
        }
    }
}
