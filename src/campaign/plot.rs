//! Campaign plots (SVG): a histogram of one figure over the runs, and box plots of one figure
//! per grid point.

use super::{Plan, RunRecord};
use crate::sim::plot::PlotError;
use plotters::prelude::*;
use std::path::Path;

fn perr<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> PlotError + '_ {
    move |e| PlotError {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

fn finite_sorted(v: impl Iterator<Item = f64>) -> Vec<f64> {
    let mut v: Vec<f64> = v.filter(|x| x.is_finite() && x.abs() <= 1e9).collect();
    v.sort_by(f64::total_cmp);
    v
}

/// Histogram of `values` (finite ones) in `bins` bins.
pub fn histogram(
    values: &[f64],
    bins: usize,
    path: &Path,
    title: &str,
    x_desc: &str,
) -> Result<(), PlotError> {
    let v = finite_sorted(values.iter().copied());
    let root = SVGBackend::new(path, (800, 450)).into_drawing_area();
    root.fill(&WHITE).map_err(perr(path))?;
    let (lo, hi) = match (v.first(), v.last()) {
        (Some(a), Some(b)) if b > a => (*a, *b),
        (Some(a), _) => (*a - 0.5, *a + 0.5),
        _ => (0.0, 1.0),
    };
    let bins = bins.clamp(1, 200);
    let w = (hi - lo) / bins as f64;
    let mut counts = vec![0u32; bins];
    for x in &v {
        let k = (((x - lo) / w) as usize).min(bins - 1);
        counts[k] += 1;
    }
    let top = counts.iter().copied().max().unwrap_or(1).max(1);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(lo..hi, 0u32..top + top / 10 + 1)
        .map_err(perr(path))?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc("runs")
        .draw()
        .map_err(perr(path))?;
    chart
        .draw_series(counts.iter().enumerate().map(|(k, &c)| {
            let x0 = lo + k as f64 * w;
            Rectangle::new([(x0, 0), (x0 + w, c)], BLUE.mix(0.6).filled())
        }))
        .map_err(perr(path))?;
    root.present().map_err(perr(path))?;
    Ok(())
}

/// Box plots (min, p25, p50, p75, max) of `get` per grid point.
pub fn boxes(
    plan: &Plan,
    records: &[RunRecord],
    get: fn(&RunRecord) -> Option<f64>,
    path: &Path,
    title: &str,
    y_desc: &str,
) -> Result<(), PlotError> {
    let seeds = plan.spec.seeds as usize;
    let mut sorted: Vec<&RunRecord> = records.iter().collect();
    sorted.sort_by_key(|r| r.id.run);
    let groups: Vec<(String, Vec<f64>)> = sorted
        .chunks(seeds.max(1))
        .map(|c| {
            let label = c[0]
                .id
                .values
                .iter()
                .map(|v| format!("{v}"))
                .collect::<Vec<_>>()
                .join(",");
            (label, finite_sorted(c.iter().filter_map(|r| get(r))))
        })
        .collect();
    let all: Vec<f64> = groups.iter().flat_map(|g| g.1.iter().copied()).collect();
    let lo = all.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = all.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let (lo, hi) = if lo.is_finite() && hi > lo {
        let pad = (hi - lo) * 0.08;
        (lo - pad, hi + pad)
    } else if lo.is_finite() {
        (lo - 0.5, lo + 0.5)
    } else {
        (0.0, 1.0)
    };
    let n = groups.len().max(1);
    let root = SVGBackend::new(path, (800, 450)).into_drawing_area();
    root.fill(&WHITE).map_err(perr(path))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(-0.5..(n as f64 - 0.5), lo..hi)
        .map_err(perr(path))?;
    let labels: Vec<String> = groups.iter().map(|g| g.0.clone()).collect();
    let fields = plan
        .spec
        .vary
        .iter()
        .map(|v| v.field.as_str())
        .collect::<Vec<_>>()
        .join(", ");
    chart
        .configure_mesh()
        .x_desc(if fields.is_empty() {
            "all runs"
        } else {
            &fields
        })
        .y_desc(y_desc)
        .x_labels(n.min(20))
        .x_label_formatter(&|x| {
            let k = x.round();
            if (x - k).abs() < 1e-6 && k >= 0.0 {
                labels.get(k as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .draw()
        .map_err(perr(path))?;
    for (k, (_, v)) in groups.iter().enumerate() {
        if v.is_empty() {
            continue;
        }
        let q = |p: f64| v[((p * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)];
        let x = k as f64;
        let (q0, q1, q2, q3, q4) = (v[0], q(0.25), q(0.5), q(0.75), v[v.len() - 1]);
        chart
            .draw_series([
                Rectangle::new([(x - 0.3, q1), (x + 0.3, q3)], BLUE.mix(0.3).filled()),
                Rectangle::new([(x - 0.3, q1), (x + 0.3, q3)], BLUE.stroke_width(1)),
            ])
            .map_err(perr(path))?;
        chart
            .draw_series([
                PathElement::new(vec![(x - 0.3, q2), (x + 0.3, q2)], RED.stroke_width(2)),
                PathElement::new(vec![(x, q0), (x, q1)], BLACK),
                PathElement::new(vec![(x, q3), (x, q4)], BLACK),
                PathElement::new(vec![(x - 0.15, q0), (x + 0.15, q0)], BLACK),
                PathElement::new(vec![(x - 0.15, q4), (x + 0.15, q4)], BLACK),
            ])
            .map_err(perr(path))?;
    }
    root.present().map_err(perr(path))?;
    Ok(())
}
