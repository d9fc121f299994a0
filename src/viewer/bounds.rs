//! The page bound, re-applied to a `replay.json` read back by `flotilla view` (issue 24: the
//! folder may hold anything: 2 000 000 frames gave an 87 MB page, a hull of 10^12 m a grid
//! loop that never ends). The limits are those [`ReplayData::from_run`] writes within.

use super::{MAX_MESSAGES, MAX_SAMPLES, ReplayData};

/// The largest `replay.json` `flotilla view` reads (bytes); a page of the run is about 8 MB.
pub const MAX_REPLAY_JSON_BYTES: u64 = 32 << 20;
/// Most modules a page names (a fleet holds at most 20 000).
pub const MAX_VIEW_MODULES: usize = 20_000;
/// Largest hull dimension drawn (m), as the vessel files allow.
const MAX_HULL_M: f64 = crate::plant::vessel::MAX_HULL_M;
/// Largest |coordinate| drawn (m): the fleet's slot bound with room for the run.
const MAX_COORD_M: f64 = 1e7;
/// Most lane spans in all.
const MAX_SPANS: usize = 200_000;

impl ReplayData {
    /// Check the data against the page's limits, decimating the pose series to
    /// [`MAX_SAMPLES`] samples and keeping the first [`MAX_MESSAGES`] messages (and
    /// refusals); anything no run writes (a hull beyond 500 m, a coordinate beyond 10^7 m, a
    /// module index out of range, a non-finite time) is an error naming it.
    pub fn bounded(mut self) -> Result<ReplayData, String> {
        let n = self.modules.len();
        if n > MAX_VIEW_MODULES {
            return Err(format!("{n} modules, at most {MAX_VIEW_MODULES}"));
        }
        for m in &self.modules {
            for (what, v) in [("length_m", m.length_m), ("beam_m", m.beam_m)] {
                if !(v.is_finite() && (0.0..=MAX_HULL_M).contains(&v)) {
                    return Err(format!(
                        "module {:?}: {what} = {v} m, outside [0, {MAX_HULL_M}] m",
                        m.name
                    ));
                }
            }
        }
        if !(self.t_end.is_finite() && self.t_end >= 0.0) {
            return Err(format!("t_end = {} is not a time", self.t_end));
        }
        if let Some(t) = self.t.iter().find(|t| !t.is_finite()) {
            return Err(format!("frame time {t} is not finite"));
        }
        if self.series.len() > n {
            return Err(format!("{} pose series for {n} modules", self.series.len()));
        }
        for (i, s) in self.series.iter().enumerate() {
            if s.frames.len() > self.t.len() {
                return Err(format!(
                    "series {i} has {} frames for {} frame times",
                    s.frames.len(),
                    self.t.len()
                ));
            }
            if let Some(f) = s
                .frames
                .iter()
                .find(|f| f.iter().any(|v| !(v.abs() <= MAX_COORD_M)))
            {
                return Err(format!(
                    "series {i}: a value of {f:?} is beyond {MAX_COORD_M:e}"
                ));
            }
        }
        let samples = self.t.len().saturating_mul(self.series.len().max(1));
        if samples > MAX_SAMPLES {
            let stride = samples.div_ceil(MAX_SAMPLES);
            self.t = self.t.iter().step_by(stride).copied().collect();
            for s in &mut self.series {
                s.frames = s.frames.iter().step_by(stride).copied().collect();
            }
            let note = format!(
                "decimated again when viewed: one frame in {stride} (limit {MAX_SAMPLES} samples)"
            );
            self.note = if self.note.is_empty() {
                note
            } else {
                format!("{}; {note}", self.note)
            };
        }
        self.messages.truncate(MAX_MESSAGES);
        self.refusals.truncate(MAX_MESSAGES);
        if let Some(m) = self.messages.iter().find(|m| m.from >= n || m.to >= n) {
            return Err(format!(
                "message {:?} names module {} or {}, of {n}",
                m.name, m.from, m.to
            ));
        }
        if let Some(r) = self.refusals.iter().find(|r| r.module >= n) {
            return Err(format!("a refusal names module {}, of {n}", r.module));
        }
        if let Some(b) = self.berths.iter().find(|b| b.0 >= n || b.1 >= n) {
            return Err(format!("a berth names module {} or {}, of {n}", b.0, b.1));
        }
        if self.manoeuvres.len() > n || self.protocol.len() > n {
            return Err(format!("more lanes than the {n} modules"));
        }
        let spans: usize = self
            .manoeuvres
            .iter()
            .chain(&self.protocol)
            .map(Vec::len)
            .sum();
        if spans > MAX_SPANS {
            return Err(format!("{spans} lane spans, at most {MAX_SPANS}"));
        }
        Ok(self)
    }
}

#[cfg(test)]
mod tests {
    use super::super::{ModuleInfo, Series};
    use super::*;

    fn one(length_m: f64, frames: usize) -> ReplayData {
        ReplayData {
            modules: vec![ModuleInfo {
                name: "m1".into(),
                length_m,
                beam_m: 0.5,
            }],
            t: (0..frames).map(|k| k as f64).collect(),
            series: vec![Series {
                frames: vec![[0.0; 8]; frames],
            }],
            t_end: frames as f64,
            ..ReplayData::default()
        }
    }

    #[test]
    fn huge_hulls_are_refused_and_long_runs_decimated() {
        assert!(one(1e12, 10).bounded().unwrap_err().contains("length_m"));
        assert!(one(f64::NAN, 10).bounded().is_err());
        let d = one(2.0, 2_000_000).bounded().unwrap();
        assert!(d.t.len() <= MAX_SAMPLES && d.series[0].frames.len() == d.t.len());
        assert!(d.note.contains("decimated again"));
        let mut bad = one(2.0, 3);
        bad.series[0].frames[1][0] = 1e300;
        assert!(bad.bounded().is_err());
    }
}
