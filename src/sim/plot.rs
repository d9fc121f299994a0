//! SVG plots in the style of the paper's figures (plotters, SVG backend).

use super::log::Log;
use plotters::prelude::*;
use std::path::Path;

/// A plot could not be drawn or written.
#[derive(Debug, thiserror::Error)]
#[error("plot {path}: {message}")]
pub struct PlotError {
    /// Output file.
    pub path: String,
    /// What failed.
    pub message: String,
}

fn perr<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> PlotError + '_ {
    move |e| PlotError {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// Largest |value| a plot axis accepts; beyond it the plot is refused (plotters' mesh would
/// take forever, or overflow, on spans near f64::MAX).
pub const MAX_PLOT_VALUE: f64 = 1e9;

/// Axis range of the finite values, padded; refused when a value is beyond
/// [`MAX_PLOT_VALUE`] or not finite.
fn range(vals: impl Iterator<Item = f64>, path: &Path) -> Result<(f64, f64), PlotError> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals {
        if !(v.abs() <= MAX_PLOT_VALUE) {
            return Err(PlotError {
                path: path.display().to_string(),
                message: format!("value {v} is beyond the plot range ±{MAX_PLOT_VALUE:e}"),
            });
        }
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return Ok((0.0, 1.0));
    }
    let pad = ((hi - lo) * 0.08).max(1e-3);
    Ok((lo - pad, hi + pad))
}

/// Time axis end: the last row's time, at least 1 ms, refused beyond [`MAX_PLOT_VALUE`].
fn t_end(t: Option<f64>, path: &Path) -> Result<f64, PlotError> {
    let t = t.unwrap_or(1.0).max(1e-3);
    if !(t <= MAX_PLOT_VALUE) {
        return Err(PlotError {
            path: path.display().to_string(),
            message: format!("time {t} is beyond the plot range {MAX_PLOT_VALUE:e}"),
        });
    }
    Ok(t)
}

/// Fig. 4/5 style: x, y (m) and ψ (deg) of one module vs time, each with its reference.
pub fn pose_vs_time(log: &Log, module: u32, path: &Path, title: &str) -> Result<(), PlotError> {
    let rows: Vec<_> = log.module_rows(module).collect();
    let root = SVGBackend::new(path, (900, 780)).into_drawing_area();
    root.fill(&WHITE).map_err(perr(path))?;
    let root = root.titled(title, ("sans-serif", 22)).map_err(perr(path))?;
    let panels = root.split_evenly((3, 1));
    let t_end = t_end(rows.last().map(|r| r.t), path)?;
    type Getter = fn(&super::log::LogRow) -> (f64, f64);
    let series: [(&str, Getter); 3] = [
        ("surge x (m)", |r| (r.eta.x, r.eta_d.x)),
        ("sway y (m)", |r| (r.eta.y, r.eta_d.y)),
        ("yaw ψ (deg)", |r| {
            (r.eta.z.to_degrees(), r.eta_d.z.to_degrees())
        }),
    ];
    for (panel, (label, get)) in panels.iter().zip(series.iter()) {
        let (lo, hi) = range(
            rows.iter().flat_map(|r| {
                let (a, b) = get(r);
                [a, b]
            }),
            path,
        )?;
        let mut chart = ChartBuilder::on(panel)
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t_end, lo..hi)
            .map_err(perr(path))?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc(*label)
            .draw()
            .map_err(perr(path))?;
        // (value index in `get`, legend, colour): reference first, the module over it
        for (k, name, colour) in [(1usize, "reference", RED), (0, "module", BLUE)] {
            let value = |r: &&super::log::LogRow| {
                let (a, b) = get(r);
                if k == 0 { a } else { b }
            };
            chart
                .draw_series(LineSeries::new(
                    rows.iter().map(|r| (r.t, value(r))),
                    ShapeStyle::from(&colour).stroke_width(1),
                ))
                .map_err(perr(path))?
                .label(name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(perr(path))?;
    }
    root.present().map_err(perr(path))?;
    Ok(())
}

/// Fig. 9 style: surge position x (m) of every logged module vs time, with its reference.
pub fn surge_all(log: &Log, path: &Path, title: &str) -> Result<(), PlotError> {
    let root = SVGBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(perr(path))?;
    let (lo, hi) = range(log.rows.iter().flat_map(|r| [r.eta.x, r.eta_d.x]), path)?;
    let t_end = t_end(log.rows.last().map(|r| r.t), path)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_end, lo..hi)
        .map_err(perr(path))?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc("surge x (m)")
        .draw()
        .map_err(perr(path))?;
    let n = log.rows.iter().map(|r| r.module + 1).max().unwrap_or(0);
    for m in 0..n {
        let color = Palette99::pick(m as usize).to_rgba();
        let name = log.modules[m as usize].clone();
        chart
            .draw_series(LineSeries::new(
                log.module_rows(m).map(|r| (r.t, r.eta.x)),
                ShapeStyle::from(&color).stroke_width(2),
            ))
            .map_err(perr(path))?
            .label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        chart
            .draw_series(LineSeries::new(
                log.module_rows(m).map(|r| (r.t, r.eta_d.x)),
                ShapeStyle::from(&color.mix(0.5)).stroke_width(1),
            ))
            .map_err(perr(path))?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(perr(path))?;
    root.present().map_err(perr(path))?;
    Ok(())
}
