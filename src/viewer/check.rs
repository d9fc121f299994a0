//! A model-checking report's page data: the first counterexample (or witness) as a message
//! sequence chart ([`ReplayData::from_check`], [`ReplayData::from_counterexample`]).

use super::{Message, MessageFate, ModuleInfo, ReplayData, Span, index_of};
use crate::protocol::trace::TriggerRecord;
use crate::verify::model::Fate;
use crate::verify::{CexStep, CheckReport};

impl ReplayData {
    /// The page data of a model-checking report: the first counterexample (or witness) as a
    /// message sequence chart over steps 0, 1, 2, … with the states reached.
    pub fn from_check(report: &CheckReport) -> ReplayData {
        let failing = report
            .properties
            .iter()
            .find(|p| !p.holds && p.counterexample.is_some());
        let Some(p) = failing else {
            return ReplayData {
                title: "model check".into(),
                kind: "check".into(),
                note: format!(
                    "every property holds ({} states); no counterexample",
                    report.states
                ),
                ..ReplayData::default()
            };
        };
        let cex = p.counterexample.as_ref().expect("filtered above");
        let note = format!("{} ({}): {}", p.name, p.kind, p.message);
        Self::from_counterexample(&report.instances, &p.name, &note, cex, None)
    }

    /// A counterexample's chart: `instances` as `module: automaton`; `times` the time of
    /// each step (a timed counterexample, `flotilla check --timed`), else steps 0, 1, 2, …
    pub fn from_counterexample(
        instances: &[String],
        name: &str,
        note: &str,
        cex: &crate::verify::Counterexample,
        times: Option<&[f64]>,
    ) -> ReplayData {
        let names: Vec<String> = instances
            .iter()
            .map(|s| s.split(':').next().unwrap_or(s).trim().to_string())
            .collect();
        let idx = |n: &str| names.iter().position(|x| x == n);
        let n = names.len();
        let mut protocol: Vec<Vec<Span>> = vec![vec![]; n];
        let mut messages: Vec<Message> = vec![];
        let at = |k: usize| match times {
            Some(t) => t.get(k).copied().unwrap_or(k as f64) - 0.5,
            None => k as f64,
        };
        let steps = match times {
            Some(t) => t.last().copied().unwrap_or(0.0) + 1.0,
            None => cex.steps.len() as f64,
        };
        for (k, s) in cex.steps.iter().enumerate() {
            let Some(i) = idx(&s.module) else { continue };
            chart_step(&mut protocol[i], &mut messages, &names, i, s, at(k), steps);
        }
        ReplayData {
            title: format!("counterexample: {name}"),
            kind: "check".into(),
            modules: names
                .iter()
                .map(|n| ModuleInfo {
                    name: n.clone(),
                    length_m: 0.0,
                    beam_m: 0.0,
                })
                .collect(),
            protocol,
            messages,
            t_end: steps,
            note: format!("{note}. Last state: {}", cex.last_state.join("; ")),
            manoeuvres: vec![vec![]; n],
            ..ReplayData::default()
        }
    }
}

/// Step `s` of a counterexample, of module `i`, at chart time `t`: its lane (`steps` long),
/// the message it received or discarded, the messages it sent.
fn chart_step(
    lane: &mut Vec<Span>,
    messages: &mut Vec<Message>,
    names: &[String],
    i: usize,
    s: &CexStep,
    t: f64,
    steps: f64,
) {
    if lane.is_empty() {
        lane.push(Span {
            t0: 0.0,
            t1: steps,
            state: s.from.clone(),
        });
    }
    if s.fired && s.from != s.to {
        if let Some(l) = lane.last_mut() {
            l.t1 = t + 0.5;
        }
        lane.push(Span {
            t0: t + 0.5,
            t1: steps,
            state: s.to.clone(),
        });
    }
    if s.discarded_duplicate {
        // The duplicate filter discarded the head of the link: its oldest message in
        // flight, a second copy (the chart's links are the checker's FIFO channels).
        if let TriggerRecord::Receive { from, .. } = &s.trigger
            && let Some(j) = index_of(names, from)
            && let Some(m) = messages
                .iter_mut()
                .find(|m| m.from == j && m.to == i && m.fate == MessageFate::InFlight)
        {
            m.t_recv = Some(t + 0.5);
            m.fate = MessageFate::Ignored;
            m.state_after = Some(s.to.clone());
        }
    } else if let TriggerRecord::Receive {
        message,
        from,
        payload,
    } = &s.trigger
        && let Some(j) = index_of(names, from)
        && let Some(m) = messages.iter_mut().find(|m| {
            m.from == j
                && m.to == i
                && &m.name == message
                && m.payload == *payload
                && (m.t_recv.is_none() || m.fate == MessageFate::InFlight)
                && m.fate != MessageFate::Lost
        })
    {
        m.t_recv = Some(t + 0.5);
        m.fate = if s.fired {
            MessageFate::Delivered
        } else {
            MessageFate::Ignored
        };
        m.state_after = Some(s.to.clone());
    }
    for out in &s.sent {
        let Some(j) = index_of(names, &out.to) else {
            continue;
        };
        let copies = if out.fate == Fate::Duplicated { 2 } else { 1 };
        for c in 0..copies {
            messages.push(Message {
                t_send: t + 0.5,
                t_recv: None,
                from: i,
                to: j,
                name: out.message.clone(),
                payload: out.payload,
                fate: match out.fate {
                    Fate::Queued | Fate::Duplicated => MessageFate::InFlight,
                    _ => MessageFate::Lost,
                },
                duplicate: c == 1,
                state_after: None,
            });
        }
    }
}
