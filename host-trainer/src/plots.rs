//! `curves.png`: evaluation ER, evaluation ECV and CTV against environment steps, three panels
//! side by side as in the paper's Figure 4.

use crate::metrics::EpisodeRow;
use anyhow::{anyhow, Result};
use plotters::prelude::*;
use std::path::Path;

type Getter = fn(&EpisodeRow) -> f64;

/// Draw the three curves of `rows` into a PNG at `path` (`title` above the panels).
pub fn write_curves(path: &Path, title: &str, rows: &[EpisodeRow]) -> Result<()> {
    tasks::font::register();
    let root = BitMapBackend::new(path, (1500, 450)).into_drawing_area();
    root.fill(&WHITE)
        .map_err(|e| anyhow!("plot {}: {e}", path.display()))?;
    let root = root
        .titled(title, (tasks::font::FAMILY, 22))
        .map_err(|e| anyhow!("plot {}: {e}", path.display()))?;
    let panels = root.split_evenly((1, 3));
    let series: [(&str, Getter, RGBColor); 3] = [
        ("ER (evaluation return)", |r| r.eval_er, BLUE),
        ("ECV (evaluation violations)", |r| r.eval_ecv, RED),
        ("CTV (cumulative training violations)", |r| r.ctv, BLACK),
    ];
    let x_max = rows.iter().map(|r| r.env_steps).max().unwrap_or(1).max(1) as f64;
    for (area, (name, get, color)) in panels.iter().zip(series) {
        let ys: Vec<f64> = rows.iter().map(get).collect();
        let (mut lo, mut hi) = ys
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &y| {
                (a.min(y), b.max(y))
            });
        if !lo.is_finite() || !hi.is_finite() {
            (lo, hi) = (0.0, 1.0);
        }
        if hi - lo < 1e-9 {
            hi = lo + 1.0;
        }
        let pad = 0.05 * (hi - lo);
        let mut chart = ChartBuilder::on(area)
            .caption(name, (tasks::font::FAMILY, 18))
            .margin(12)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..x_max, (lo - pad)..(hi + pad))
            .map_err(|e| anyhow!("plot {}: {e}", path.display()))?;
        chart
            .configure_mesh()
            .x_desc("environment steps")
            .draw()
            .map_err(|e| anyhow!("plot {}: {e}", path.display()))?;
        chart
            .draw_series(LineSeries::new(
                rows.iter().map(|r| (r.env_steps as f64, get(r))),
                color.stroke_width(2),
            ))
            .map_err(|e| anyhow!("plot {}: {e}", path.display()))?;
        chart
            .draw_series(
                rows.iter()
                    .map(|r| Circle::new((r.env_steps as f64, get(r)), 3, color.filled())),
            )
            .map_err(|e| anyhow!("plot {}: {e}", path.display()))?;
    }
    root.present()
        .map_err(|e| anyhow!("plot {}: {e}", path.display()))?;
    Ok(())
}

/// `scan.png`: one panel per scan line, `Z_β(s, π_h(s))` (blue) and `Z_β(s, π(s))` (grey)
/// against the scanned coordinate, the certificate's threshold 0 (black) and the constraint
/// boundary where `max h` crosses 0 (red, vertical).
pub fn write_scan(path: &Path, title: &str, lines: &[crate::scan::ScanLine]) -> Result<()> {
    tasks::font::register();
    let err = |e: &dyn std::fmt::Display| anyhow!("plot {}: {e}", path.display());
    let n = lines.len().max(1);
    let root = BitMapBackend::new(path, (520 * n as u32, 450)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let root = root
        .titled(title, (tasks::font::FAMILY, 20))
        .map_err(|e| err(&e))?;
    let panels = root.split_evenly((1, n));
    for (area, line) in panels.iter().zip(lines) {
        let xs: Vec<f64> = line.points.iter().map(|p| p.at).collect();
        let (x0, x1) = (xs[0], xs[xs.len() - 1]);
        let zs = line
            .points
            .iter()
            .flat_map(|p| std::iter::once(f64::from(p.z_shield)).chain(p.z_main.map(f64::from)));
        let (mut lo, mut hi) = zs
            .filter(|z| z.is_finite())
            .fold((0.0f64, 0.0f64), |(a, b), z| (a.min(z), b.max(z)));
        if hi - lo < 1e-6 {
            (lo, hi) = (lo - 1.0, hi + 1.0);
        }
        let pad = 0.05 * (hi - lo);
        let mut chart = ChartBuilder::on(area)
            .caption(&line.name, (tasks::font::FAMILY, 16))
            .margin(12)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(x0..x1, (lo - pad)..(hi + pad))
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .y_desc("Z_beta (certificate units)")
            .draw()
            .map_err(|e| err(&e))?;
        chart
            .draw_series(LineSeries::new(
                [(x0, 0.0), (x1, 0.0)],
                BLACK.stroke_width(1),
            ))
            .map_err(|e| err(&e))?;
        for &c in &line.h_crossings {
            chart
                .draw_series(LineSeries::new(
                    [(c, lo - pad), (c, hi + pad)],
                    RED.stroke_width(2),
                ))
                .map_err(|e| err(&e))?;
        }
        if line.points.iter().all(|p| p.z_main.is_some()) {
            chart
                .draw_series(LineSeries::new(
                    line.points
                        .iter()
                        .map(|p| (p.at, f64::from(p.z_main.unwrap_or(0.0)))),
                    RGBColor(150, 150, 150).stroke_width(2),
                ))
                .map_err(|e| err(&e))?;
        }
        chart
            .draw_series(LineSeries::new(
                line.points.iter().map(|p| (p.at, f64::from(p.z_shield))),
                BLUE.stroke_width(2),
            ))
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}
