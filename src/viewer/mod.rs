//! The replay viewer: one self-contained `replay.html` per run (and per model-checking
//! counterexample). Everything is embedded (data as JSON, script and style inline): no network,
//! works from `file://`.
//!
//! The page shows a top view of the basin (hulls to scale with heading, set points, trails,
//! berth offsets; play/pause, speed, time slider), per-module lanes of manoeuvre and protocol
//! state, a message sequence chart (send → delivery, lost ✕, duplicated, ignored; hover for the
//! payload, click to jump the replay there) and the Fig-9-style surge plot with every module's
//! reference.
//!
//! Size limit: the pose series are decimated to at most [`MAX_SAMPLES`] samples in all (frames ×
//! logged modules) and the message chart keeps the first [`MAX_MESSAGES`] messages, which keeps
//! `replay.html` under about 8 MB whatever the run (`chain_1000` with every module
//! logged: 7.1 MB); the page states when it was decimated.
//! Output is deterministic: the same run gives a byte-identical page.
//!
//! A run's page data is built in `run.rs` ([`ReplayData::from_run`]), a check's in `check.rs`
//! ([`ReplayData::from_check`], [`ReplayData::from_counterexample`]); `bounds.rs` re-applies
//! the page bound to a `replay.json` read back.

use crate::verify::CheckReport;
use serde::{Deserialize, Serialize};

mod bounds;
mod check;
mod run;
pub use bounds::{MAX_REPLAY_JSON_BYTES, MAX_VIEW_MODULES};

/// At most this many pose samples (frames × modules) go into a page.
pub const MAX_SAMPLES: usize = 160_000;
/// At most this many protocol messages go into the message sequence chart.
pub const MAX_MESSAGES: usize = 20_000;

/// A module shown in the replay.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModuleInfo {
    /// Module name.
    pub name: String,
    /// Hull length (m).
    pub length_m: f64,
    /// Hull beam (m).
    pub beam_m: f64,
}

/// A state interval of one lane (manoeuvre or protocol state).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Span {
    /// Start (s).
    pub t0: f64,
    /// End (s).
    pub t1: f64,
    /// State name.
    pub state: String,
}

/// What became of one protocol message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum MessageFate {
    /// Delivered and acted on (a transition fired).
    Delivered,
    /// Delivered, but no transition matched (ignored).
    Ignored,
    /// Lost by the network (✕).
    Lost,
    /// Not (yet) delivered when the run ended.
    InFlight,
}

/// One message of the sequence chart.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Message {
    /// Send time (s).
    pub t_send: f64,
    /// Delivery time (s), when delivered.
    pub t_recv: Option<f64>,
    /// Sender module (index into the page's modules).
    pub from: usize,
    /// Receiver module.
    pub to: usize,
    /// Message name.
    pub name: String,
    /// Payload.
    pub payload: i8,
    /// What became of it.
    pub fate: MessageFate,
    /// A second copy delivered by a duplicating network.
    pub duplicate: bool,
    /// The receiver's state after it (or the state it was ignored in).
    pub state_after: Option<String>,
}

/// One module's series: per frame x, y (m), ψ (rad), x_d, y_d, ψ_d, τ_x, τ_y (N).
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Series {
    /// Per frame: [x, y, ψ, x_d, y_d, ψ_d, τ_x, τ_y].
    pub frames: Vec<[f64; 8]>,
}

/// Everything a replay page shows.
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReplayData {
    /// Page title.
    pub title: String,
    /// `run` (closed loop) or `check` (counterexample; no poses).
    pub kind: String,
    /// Modules, in the order lanes and chart columns are drawn.
    pub modules: Vec<ModuleInfo>,
    /// Frame times (s).
    pub t: Vec<f64>,
    /// Per module (same order as `modules`, for the logged ones).
    pub series: Vec<Series>,
    /// Berth offsets the protocol binds: (mover, station, [x, y, ψ] in the station's frame).
    pub berths: Vec<(usize, usize, [f64; 3])>,
    /// Manoeuvre lanes, per module.
    pub manoeuvres: Vec<Vec<Span>>,
    /// Protocol-state lanes, per module (empty without protocol).
    pub protocol: Vec<Vec<Span>>,
    /// Protocol messages.
    pub messages: Vec<Message>,
    /// Total time (s) (or steps, for a counterexample).
    pub t_end: f64,
    /// A note shown under the title (decimation, truncation, property).
    pub note: String,
    /// Manoeuvres that ran past their duration contract: (module, time raised (s),
    /// manoeuvre), drawn as marks on the manoeuvre lanes.
    #[serde(default)]
    pub contracts_exceeded: Vec<(usize, f64, String)>,
    /// Commands the supervisors refused, marked on the manoeuvre lanes (issue 24).
    #[serde(default)]
    pub refusals: Vec<RefusalMark>,
}

/// A refused command on a manoeuvre lane.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RefusalMark {
    /// Module (index into the page's modules).
    pub module: usize,
    /// Time (s).
    pub t: f64,
    /// The manoeuvre commanded.
    pub manoeuvre: String,
    /// Why (the failing pre-condition, or the transition table).
    pub why: String,
}

/// Module `n`'s index among the page's modules `names`.
fn index_of(names: &[String], n: &str) -> Option<usize> {
    names.iter().position(|x| x == n)
}

fn r3(x: f64) -> f64 {
    if x.is_finite() {
        let v = (x * 1000.0).round() / 1000.0;
        if v == 0.0 { 0.0 } else { v }
    } else {
        0.0
    }
}

/// Per-module hull size and berth offsets for [`ReplayData::from_run`].
#[derive(Clone, Debug, Default)]
pub struct RunExtras {
    /// Hull (length, beam) in metres, for every module.
    pub hull_m: (f64, f64),
    /// Berth offsets: (mover, its station, [x, y, ψ] in the station's frame).
    pub berths: Vec<(String, String, [f64; 3])>,
}

impl RunExtras {
    /// Hull size and berth offsets of a simulation about to run.
    pub fn of(sim: &crate::sim::Simulation) -> RunExtras {
        Self::of_scenario(&sim.loaded)
    }

    /// Hull size and berth offsets of a scenario (what [`RunExtras::of`] gives for its
    /// simulation, without building one: the zenoh world builds no stack).
    pub fn of_scenario(loaded: &crate::sim::LoadedScenario) -> RunExtras {
        let mut berths = vec![];
        if let Some(p) = &loaded.scenario.protocol {
            for i in &p.instances {
                if let Some(st) = i.peers.values().next() {
                    for o in i.offsets.values() {
                        berths.push((i.module.clone(), st.clone(), *o));
                    }
                }
            }
        }
        RunExtras {
            hull_m: (loaded.vessel.length_m, loaded.vessel.beam_m),
            berths,
        }
    }
}

const STYLE: &str = include_str!("replay.css");
const SCRIPT: &str = include_str!("replay.js");

/// The self-contained page for `data`.
pub fn html(data: &ReplayData) -> String {
    // `<`, `>` and `&` only occur inside JSON strings: as \u escapes nothing in a name (an
    // HTML comment `<!--`, a `<script>` or `</script>`) can end or bend the data block
    // (issue 24: `<!--<script>` in a module name blanked the page)
    let json = serde_json::to_string(data)
        .unwrap_or_else(|_| "{}".into())
        .replace('<', "\\u003c")
        .replace('>', "\\u003e")
        .replace('&', "\\u0026");
    let title = escape(&data.title);
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <title>{title} — flotilla replay</title>\n<style>\n{STYLE}</style>\n</head>\n<body>\n\
         <header><h1 id=\"title\">{title}</h1><p id=\"note\"></p></header>\n\
         <section id=\"controls\"><button id=\"play\">▶ play</button>\
         <label>speed <select id=\"speed\"><option>1</option><option>2</option>\
         <option selected>5</option><option>10</option><option>20</option><option>50</option>\
         </select>×</label>\
         <input id=\"slider\" type=\"range\" min=\"0\" max=\"1000\" value=\"0\" step=\"1\">\
         <span id=\"clock\">t = 0.0 s</span>\
         <label>plot <select id=\"plotq\"><option value=\"x\">x</option>\
         <option value=\"y\">y</option><option value=\"yaw\">heading</option></select></label>\
         </section>\n\
         <main><div id=\"left\"><canvas id=\"top\" width=\"720\" height=\"420\"></canvas>\
         <canvas id=\"surge\" width=\"720\" height=\"260\"></canvas></div>\
         <div id=\"right\"><canvas id=\"lanes\" width=\"720\" height=\"200\"></canvas>\
         <div id=\"mscwrap\"><svg id=\"msc\" xmlns=\"http://www.w3.org/2000/svg\"></svg></div>\
         </div></main>\n<div id=\"tip\"></div>\n\
         <script>window.addEventListener('error', function (e) {{ var b = document.body; \
         b.dataset.errors = (b.dataset.errors || '') + e.message + ';'; }});</script>\n\
         <script type=\"application/json\" id=\"data\">{json}</script>\n\
         <script>\n{SCRIPT}</script>\n</body>\n</html>\n"
    )
}

/// The page of a model-checking report (see [`ReplayData::from_check`]).
pub fn check_html(report: &CheckReport) -> String {
    html(&ReplayData::from_check(report))
}

/// The message sequence chart of a timed check's first counterexample (`flotilla check
/// --timed --html`), drawn at the steps' concrete times.
pub fn timed_check_html(report: &crate::verify::timed::TimedReport) -> String {
    let failing = report
        .properties
        .iter()
        .find(|p| !p.holds && p.trace.is_some());
    let data = match failing.and_then(|p| p.trace.as_ref().map(|t| (p, t))) {
        None => ReplayData {
            title: "timed check".into(),
            kind: "check".into(),
            note: format!(
                "every property holds ({} symbolic states); no counterexample",
                report.zones
            ),
            ..ReplayData::default()
        },
        Some((p, t)) => {
            let times: Vec<f64> = t
                .steps
                .iter()
                .map(|s| s.at_s.unwrap_or(s.earliest_s))
                .collect();
            let note = format!("{} ({:?}): {}", p.name, p.kind, p.message);
            ReplayData::from_counterexample(
                &report.instances,
                &p.name,
                &note,
                &t.counterexample(),
                Some(&times),
            )
        }
    };
    html(&data)
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_json_cannot_close_the_script() {
        let d = ReplayData {
            title: "</script><b>".into(),
            ..ReplayData::default()
        };
        let h = html(&d);
        assert!(!h.contains("</script><b>"));
        // the error hook, the data and the viewer script
        assert_eq!(h.matches("</script>").count(), 3);
        let d = ReplayData {
            modules: vec![ModuleInfo {
                name: "<!--<script>&".into(),
                length_m: 1.0,
                beam_m: 0.5,
            }],
            ..ReplayData::default()
        };
        let h = html(&d);
        assert!(!h.contains("<!--"), "an HTML comment opener in the page");
        assert_eq!(h.matches("<script").count(), 3);
        let start = h.find("id=\"data\">").unwrap() + 10;
        let end = start + h[start..].find("</script>").unwrap();
        let back: ReplayData = serde_json::from_str(&h[start..end]).unwrap();
        assert_eq!(back.modules[0].name, "<!--<script>&");
    }
}
