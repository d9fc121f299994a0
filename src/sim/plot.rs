//! SVG plots in the style of the paper's figures (plotters, SVG backend), for a control
//! engineer to read at a glance: the Okabe–Ito colour-blind-safe palette, every reference drawn
//! (dashed, on top of its module's line) and named in a legend that sits beside the data, never
//! over it; tick labels without "-0.0".
//!
//! - [`surge_all`]: Fig. 9 style, surge position x of every module with its reference;
//! - [`pose_vs_time`]: Figs 4/5 style, x, y, ψ of one module with references;
//! - [`forces_vs_time`]: the applied force and moment τ of one module against the controller's
//!   saturation limits, with the time spent saturated.

use super::log::{Log, LogRow};
use plotters::coord::Shift;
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

/// The Okabe–Ito palette (colour-blind safe), black and yellow last.
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(0x00, 0x72, 0xB2), // blue
    RGBColor(0xD5, 0x5E, 0x00), // vermillion
    RGBColor(0x00, 0x9E, 0x73), // bluish green
    RGBColor(0xCC, 0x79, 0xA7), // reddish purple
    RGBColor(0xE6, 0x9F, 0x00), // orange
    RGBColor(0x56, 0xB4, 0xE9), // sky blue
    RGBColor(0x00, 0x00, 0x00), // black
    RGBColor(0xF0, 0xE4, 0x42), // yellow
];

/// Colour of series `i`.
pub fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// Largest |value| an axis range takes into account (issue 12: a span near f64::MAX made
/// plotters' mesh hang); the load limits and the diverged-state bound keep real runs far below.
pub const MAX_PLOT_VALUE: f64 = 1e9;

fn range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.filter(|v| v.is_finite() && v.abs() <= MAX_PLOT_VALUE) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.08).max(1e-3);
    (lo - pad, hi + pad)
}

/// A tick label: two significant decimals at most, never "-0" or "-0.0".
pub fn tick(v: f64) -> String {
    let s = if v.abs() >= 100.0 {
        format!("{v:.0}")
    } else if v.abs() >= 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    };
    let s = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    };
    if s == "-0" { "0".to_string() } else { s }
}

/// A tick label on an axis spanning `span`: as [`tick`], with as many more decimals as the
/// span needs for neighbouring ticks (about a tenth of it apart) to read differently (issue
/// 24: "12.4, 12.4, 12.3" on a 0.1 m span).
pub fn tick_in(v: f64, span: f64) -> String {
    let base = if v.abs() >= 100.0 {
        0
    } else if v.abs() >= 10.0 {
        1
    } else {
        2
    };
    let step = span / 10.0;
    let need = if step.is_finite() && step > 0.0 {
        (-step.log10()).ceil().clamp(0.0, 9.0) as usize
    } else {
        0
    };
    let s = format!("{v:.*}", base.max(need));
    let s = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    };
    if s.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        "0".to_string()
    } else {
        s
    }
}

/// (label, colour, dashed)
type LegendItem = (String, RGBColor, bool);

/// Draw a legend in its own area (beside the chart, not over the data).
fn legend(
    area: &DrawingArea<SVGBackend, Shift>,
    items: &[LegendItem],
    path: &Path,
) -> Result<(), PlotError> {
    for (k, (label, c, dashed)) in items.iter().enumerate() {
        let y = 30 + 20 * k as i32;
        if *dashed {
            for s in 0..3 {
                let x0 = 6 + 9 * s;
                area.draw(&PathElement::new(
                    vec![(x0, y), (x0 + 5, y)],
                    ShapeStyle::from(c).stroke_width(2),
                ))
                .map_err(perr(path))?;
            }
        } else {
            area.draw(&PathElement::new(
                vec![(6, y), (30, y)],
                ShapeStyle::from(c).stroke_width(2),
            ))
            .map_err(perr(path))?;
        }
        area.draw(&Text::new(
            label.clone(),
            (36, y - 7),
            ("sans-serif", 14).into_font().color(&BLACK),
        ))
        .map_err(perr(path))?;
    }
    Ok(())
}

/// Dashed polyline as separate segments (plotters' SVG backend has no dash style).
fn dashed(points: &[(f64, f64)], x_span: f64, n_dashes: usize) -> Vec<Vec<(f64, f64)>> {
    if points.len() < 2 {
        return vec![];
    }
    let period = (x_span / n_dashes as f64).max(1e-9);
    let mut out: Vec<Vec<(f64, f64)>> = vec![];
    let mut cur: Vec<(f64, f64)> = vec![];
    for &(x, y) in points {
        let on = ((x / period).rem_euclid(1.0)) < 0.6;
        if on {
            cur.push((x, y));
        } else if !cur.is_empty() {
            cur.push((x, y));
            out.push(std::mem::take(&mut cur));
        }
    }
    if cur.len() > 1 {
        out.push(cur);
    }
    out
}

type Getter = fn(&LogRow) -> (f64, f64);

#[allow(clippy::too_many_arguments)]
fn panel(
    area: &DrawingArea<SVGBackend, Shift>,
    rows: &[&LogRow],
    series: &[(usize, String, Getter)],
    y_desc: &str,
    t_end: f64,
    caption: Option<&str>,
    path: &Path,
    limits: Option<f64>,
) -> Result<(), PlotError> {
    let (chart_area, legend_area) = area.split_horizontally(area.dim_in_pixel().0 as i32 - 150);
    let (mut lo, mut hi) = range(rows.iter().flat_map(|r| {
        series.iter().flat_map(move |(_, _, g)| {
            let (a, b) = g(r);
            [a, b]
        })
    }));
    if let Some(l) = limits {
        lo = lo.min(-l * 1.08);
        hi = hi.max(l * 1.08);
    }
    let mut b = ChartBuilder::on(&chart_area);
    b.margin(8).x_label_area_size(36).y_label_area_size(64);
    if let Some(c) = caption {
        b.caption(c, ("sans-serif", 20));
    }
    let mut chart = b
        .build_cartesian_2d(0.0..t_end, lo..hi)
        .map_err(perr(path))?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc(y_desc)
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick_in(*v, hi - lo))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(perr(path))?;
    let mut items: Vec<LegendItem> = vec![];
    if let Some(l) = limits {
        let grey = RGBColor(60, 60, 60);
        for s in [l, -l] {
            let pts: Vec<(f64, f64)> = (0..=600).map(|j| (t_end * j as f64 / 600.0, s)).collect();
            for seg in dashed(&pts, t_end, 60) {
                chart
                    .draw_series(LineSeries::new(
                        seg,
                        ShapeStyle::from(&grey).stroke_width(2),
                    ))
                    .map_err(perr(path))?;
            }
        }
        items.push(("± saturation".into(), grey, true));
    }
    for (k, name, get) in series {
        let c = colour(*k);
        chart
            .draw_series(LineSeries::new(
                rows.iter().map(|r| (r.t, get(r).0)),
                ShapeStyle::from(&c).stroke_width(2),
            ))
            .map_err(perr(path))?;
        items.push((name.clone(), c, false));
    }
    // references on top, dashed, in the module's colour
    for (k, name, get) in series {
        if limits.is_some() {
            continue;
        }
        let pts: Vec<(f64, f64)> = rows.iter().map(|r| (r.t, get(r).1)).collect();
        for seg in dashed(&pts, t_end, 90) {
            chart
                .draw_series(LineSeries::new(
                    seg,
                    ShapeStyle::from(&BLACK.mix(0.85)).stroke_width(1),
                ))
                .map_err(perr(path))?;
        }
        let _ = k;
        items.push((format!("{name} ref"), BLACK, true));
    }
    legend(&legend_area, &items, path)
}

/// Figs 4/5 style: x, y (m) and ψ (deg) of one module vs time, each with its reference
/// (dashed black over the module's line).
pub fn pose_vs_time(log: &Log, module: u32, path: &Path, title: &str) -> Result<(), PlotError> {
    let rows: Vec<&LogRow> = log.module_rows(module).collect();
    let root = SVGBackend::new(path, (900, 780)).into_drawing_area();
    root.fill(&WHITE).map_err(perr(path))?;
    let root = root.titled(title, ("sans-serif", 22)).map_err(perr(path))?;
    let panels = root.split_evenly((3, 1));
    let t_end = rows.last().map(|r| r.t).unwrap_or(1.0).max(1e-3);
    let k = module as usize;
    let specs: [(&str, &str, Getter); 3] = [
        ("x (m)", "x", |r| (r.eta.x, r.eta_d.x)),
        ("y (m)", "y", |r| (r.eta.y, r.eta_d.y)),
        ("ψ (deg)", "ψ", |r| {
            (r.eta.z.to_degrees(), r.eta_d.z.to_degrees())
        }),
    ];
    for (area, (desc, name, get)) in panels.iter().zip(specs) {
        panel(
            area,
            &rows,
            &[(k, name.to_string(), get)],
            desc,
            t_end,
            None,
            path,
            None,
        )?;
    }
    root.present().map_err(perr(path))?;
    Ok(())
}

/// Fig. 9 style: surge position x (m) of every logged module vs time, each with its reference
/// (dashed, in the legend as "`<module>` ref").
pub fn surge_all(log: &Log, path: &Path, title: &str) -> Result<(), PlotError> {
    let root = SVGBackend::new(path, (960, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(perr(path))?;
    let (chart_area, legend_area) = root.split_horizontally(800);
    let (lo, hi) = range(log.rows.iter().flat_map(|r| [r.eta.x, r.eta_d.x]));
    let t_end = log.rows.last().map(|r| r.t).unwrap_or(1.0).max(1e-3);
    let mut chart = ChartBuilder::on(&chart_area)
        .caption(title, ("sans-serif", 22))
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(64)
        .build_cartesian_2d(0.0..t_end, lo..hi)
        .map_err(perr(path))?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc("x (m)")
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick_in(*v, hi - lo))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(perr(path))?;
    let n = log.rows.iter().map(|r| r.module + 1).max().unwrap_or(0);
    let mut items: Vec<LegendItem> = vec![];
    for m in 0..n {
        let c = colour(m as usize);
        chart
            .draw_series(LineSeries::new(
                log.module_rows(m).map(|r| (r.t, r.eta.x)),
                ShapeStyle::from(&c).stroke_width(2),
            ))
            .map_err(perr(path))?;
        items.push((log.modules[m as usize].clone(), c, false));
    }
    // references after every module line, so none is hidden under a module's line
    for m in 0..n {
        let c = colour(m as usize);
        let pts: Vec<(f64, f64)> = log.module_rows(m).map(|r| (r.t, r.eta_d.x)).collect();
        for seg in dashed(&pts, t_end, 120) {
            chart
                .draw_series(LineSeries::new(
                    seg,
                    ShapeStyle::from(&c.mix(0.95)).stroke_width(1),
                ))
                .map_err(perr(path))?;
        }
        for seg in dashed(&pts, t_end, 120) {
            // a thin black core keeps the dashes visible where they lie on the module's line
            chart
                .draw_series(LineSeries::new(
                    seg,
                    ShapeStyle::from(&BLACK.mix(0.6)).stroke_width(1),
                ))
                .map_err(perr(path))?;
        }
        items.push((format!("{} ref", log.modules[m as usize]), c, true));
    }
    legend(&legend_area, &items, path)?;
    root.present().map_err(perr(path))?;
    Ok(())
}

/// The applied force and moment τ = (X, Y, N) of one module vs time against the controller's
/// saturation limits `limit` (grey lines at ±limit); the title gives the share of the run each
/// component spent saturated (|τ| ≥ 99.9 % of its limit).
pub fn forces_vs_time(
    log: &Log,
    module: u32,
    limit: [f64; 3],
    path: &Path,
    title: &str,
) -> Result<(), PlotError> {
    let rows: Vec<&LogRow> = log.module_rows(module).collect();
    let sat = |k: usize| {
        let n = rows
            .iter()
            .filter(|r| r.tau[k].abs() >= 0.999 * limit[k])
            .count();
        100.0 * n as f64 / rows.len().max(1) as f64
    };
    let title = format!(
        "{title}: saturated {:.1} % (X), {:.1} % (Y), {:.1} % (N) of the time",
        sat(0),
        sat(1),
        sat(2)
    );
    let root = SVGBackend::new(path, (900, 780)).into_drawing_area();
    root.fill(&WHITE).map_err(perr(path))?;
    let root = root
        .titled(&title, ("sans-serif", 18))
        .map_err(perr(path))?;
    let panels = root.split_evenly((3, 1));
    let t_end = rows.last().map(|r| r.t).unwrap_or(1.0).max(1e-3);
    let k = module as usize;
    let specs: [(&str, &str, Getter, f64); 3] = [
        ("surge force X (N)", "X", |r| (r.tau.x, 0.0), limit[0]),
        ("sway force Y (N)", "Y", |r| (r.tau.y, 0.0), limit[1]),
        ("yaw moment N (N·m)", "N", |r| (r.tau.z, 0.0), limit[2]),
    ];
    for (area, (desc, name, get, l)) in panels.iter().zip(specs) {
        panel(
            area,
            &rows,
            &[(k, name.to_string(), get)],
            desc,
            t_end,
            None,
            path,
            Some(l),
        )?;
    }
    root.present().map_err(perr(path))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_never_show_negative_zero() {
        assert_eq!(tick(-0.0), "0");
        assert_eq!(tick(-0.0004), "0");
        assert_eq!(tick(-0.5), "-0.5");
        assert_eq!(tick(2.0), "2");
        assert_eq!(tick(12.3), "12.3");
        assert_eq!(tick(150.0), "150");
    }

    #[test]
    fn ticks_on_a_small_span_are_unique() {
        // plotters puts about ten ticks on an axis: every one of them must read differently
        for (lo, span) in [(12.3, 0.1), (2.14, 0.02), (-0.004, 0.008), (100.0, 0.5)] {
            let labels: Vec<String> = (0..=10)
                .map(|k| tick_in(lo + span * k as f64 / 10.0, span))
                .collect();
            let mut u = labels.clone();
            u.sort();
            u.dedup();
            assert_eq!(u.len(), labels.len(), "{labels:?}");
        }
        assert_eq!(tick_in(-0.0001, 1.0), "0");
        assert_eq!(tick_in(12.35, 0.1), "12.35");
    }
}
