//! SVG plots of reference vs actual link angles and of the tracking error, one row per run.

use crate::bridge::sim::SimReport;
use plotters::prelude::*;
use std::path::Path;

/// Writes an SVG with, for each report, joint angles (reference dashed, actual solid) for the
/// three large joints and the tracking error norm over time.
pub fn tracking_svg(path: &Path, reports: &[&SimReport]) -> Result<(), String> {
    let rows = reports.len().max(1);
    let root = SVGBackend::new(path, (1200, 360 * rows as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let areas = root.split_evenly((rows, 2));
    for (k, r) in reports.iter().enumerate() {
        let s = &r.series;
        if s.is_empty() {
            continue;
        }
        let t_max = s.last().map_or(1.0, |p| p.t);
        let (lo, hi) = s
            .iter()
            .flat_map(|p| p.q_ref[..3].iter().chain(p.q[..3].iter()))
            .fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(*v), b.max(*v)));
        let pad = (hi - lo).max(1e-3) * 0.05;
        let mut c = ChartBuilder::on(&areas[2 * k])
            .caption(
                format!(
                    "{} / {:?}: joints 1-3, reference (thin) vs actual",
                    r.controller, r.trajectory
                ),
                ("sans-serif", 16),
            )
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..t_max, (lo - pad)..(hi + pad))
            .map_err(|e| e.to_string())?;
        c.configure_mesh()
            .x_desc("t (s)")
            .y_desc("q (rad)")
            .draw()
            .map_err(|e| e.to_string())?;
        let colors = [RED, BLUE, GREEN];
        for j in 0..3 {
            c.draw_series(LineSeries::new(
                s.iter().map(|p| (p.t, p.q_ref[j])),
                colors[j].mix(0.5),
            ))
            .map_err(|e| e.to_string())?;
            c.draw_series(LineSeries::new(
                s.iter().map(|p| (p.t, p.q[j])),
                colors[j].stroke_width(2),
            ))
            .map_err(|e| e.to_string())?
            .label(format!("q{}", j + 1));
        }
        let err: Vec<(f64, f64)> = s
            .iter()
            .map(|p| {
                (
                    p.t,
                    p.q.iter()
                        .zip(&p.q_ref)
                        .map(|(a, b)| (a - b) * (a - b))
                        .sum::<f64>()
                        .sqrt()
                        * 1e3,
                )
            })
            .collect();
        let emax = err.iter().map(|e| e.1).fold(1e-6, f64::max);
        let mut c2 = ChartBuilder::on(&areas[2 * k + 1])
            .caption(
                format!(
                    "{} / {:?}: tracking error |q - q_ref|",
                    r.controller, r.trajectory
                ),
                ("sans-serif", 16),
            )
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..t_max, 0.0..emax * 1.05)
            .map_err(|e| e.to_string())?;
        c2.configure_mesh()
            .x_desc("t (s)")
            .y_desc("error (mrad)")
            .draw()
            .map_err(|e| e.to_string())?;
        c2.draw_series(LineSeries::new(err, BLACK.stroke_width(1)))
            .map_err(|e| e.to_string())?;
    }
    root.present().map_err(|e| e.to_string())?;
    Ok(())
}
