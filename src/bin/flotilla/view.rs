//! `flotilla view OUT_DIR` and `flotilla run --html`: the self-contained replay page.

use flotilla::sim::RunOutput;
use flotilla::viewer::{ReplayData, RunExtras};
use std::path::Path;
use std::process::ExitCode;

use super::AnyResult;

/// Write `replay.json` (the viewer's data, decimated) into the run's folder.
pub fn write_replay_json(o: &RunOutput, extras: &RunExtras, out: &Path) -> AnyResult<ReplayData> {
    let data = ReplayData::from_run(o, extras);
    flotilla::sim::output::write(out, "replay.json", serde_json::to_string(&data)?.as_bytes())?;
    Ok(data)
}

/// Write `replay.html`; returns its size in bytes.
pub fn write_html(data: &ReplayData, out: &Path) -> AnyResult<usize> {
    let page = flotilla::viewer::html(data);
    flotilla::sim::output::write(out, "replay.html", page.as_bytes())?;
    Ok(page.len())
}

/// `flotilla view OUT_DIR`: `replay.html` from the folder's `replay.json`.
pub fn view(out: &Path) -> AnyResult<ExitCode> {
    let f = out.join("replay.json");
    // only a regular file, bounded (issue 24: a link to /dev/zero, a FIFO)
    let text = flotilla::sim::output::read_bounded(&f, flotilla::viewer::MAX_REPLAY_JSON_BYTES)
        .map_err(|e| {
            format!(
                "{}: {e} (run `flotilla run SCENARIO --out {}` first)",
                f.display(),
                out.display()
            )
        })?;
    let data: ReplayData =
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", f.display()))?;
    // the page bound again: a replay.json from elsewhere may hold anything
    let data = data
        .bounded()
        .map_err(|e| format!("{}: {e}", f.display()))?;
    let size = write_html(&data, out)?;
    println!(
        "wrote {} ({:.2} MB)",
        out.join("replay.html").display(),
        size as f64 / 1e6
    );
    Ok(ExitCode::SUCCESS)
}
