//! `curves.png`: evaluation ER, evaluation ECV and CTV against environment steps, three panels
//! side by side as in the paper's Figure 4; one run's ([`write_curves`]) or a grid's, a mean
//! line and a confidence band per algorithm ([`write_bands`]).

use crate::metrics::EpisodeRow;
use anyhow::{anyhow, Result};
use plotters::prelude::*;
use std::path::Path;

type Getter = fn(&EpisodeRow) -> f64;

/// The three panels of Figure 4, left to right: title, the metrics column, the single-run colour.
pub const PANELS: [(&str, Getter, RGBColor); 3] = [
    ("ER (evaluation return)", |r| r.eval_er, BLUE),
    ("ECV (evaluation violations)", |r| r.eval_ecv, RED),
    ("CTV (cumulative training violations)", |r| r.ctv, BLACK),
];

/// The y range of a panel: the values' span padded by 5 % (a unit range when empty or flat).
/// An axis label for a step count: `0`, `950`, `20k`, `1.5M` (a third panel's full numbers
/// would run into each other).
fn steps_label(x: &f64) -> String {
    let a = x.abs();
    if a >= 1e6 {
        format!("{}M", trim(x / 1e6))
    } else if a >= 1e4 {
        format!("{}k", trim(x / 1e3))
    } else {
        format!("{}", x.round())
    }
}

/// At most one decimal, none when it is 0.
fn trim(v: f64) -> String {
    let r = (v * 10.0).round() / 10.0;
    if r.fract() == 0.0 {
        format!("{r:.0}")
    } else {
        format!("{r:.1}")
    }
}

fn padded_range(ys: impl IntoIterator<Item = f64>) -> std::ops::Range<f64> {
    let (mut lo, mut hi) = ys
        .into_iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| {
            (a.min(y), b.max(y))
        });
    if !lo.is_finite() || !hi.is_finite() {
        (lo, hi) = (0.0, 1.0);
    }
    if hi - lo < 1e-9 {
        hi = lo + 1.0;
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad)..(hi + pad)
}

/// A white PNG canvas of `size` at `path` with `title` on top; the area below the title.
fn canvas<'a>(
    path: &'a Path,
    size: (u32, u32),
    title: &str,
) -> Result<DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>> {
    tasks::font::register();
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE)
        .map_err(|e| anyhow!("plot {}: {e}", path.display()))?;
    let root = root
        .titled(title, (tasks::font::FAMILY, 22))
        .map_err(|e| anyhow!("plot {}: {e}", path.display()))?;
    Ok(root)
}

/// Draw the three curves of `rows` into a PNG at `path` (`title` above the panels).
pub fn write_curves(path: &Path, title: &str, rows: &[EpisodeRow]) -> Result<()> {
    let root = canvas(path, (1500, 450), title)?;
    let areas = root.split_evenly((1, 3));
    let x_max = rows.iter().map(|r| r.env_steps).max().unwrap_or(1).max(1) as f64;
    for (area, (name, get, color)) in areas.iter().zip(PANELS) {
        let y_range = padded_range(rows.iter().map(get));
        let mut chart = ChartBuilder::on(area)
            .caption(name, (tasks::font::FAMILY, 18))
            .margin(12)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..x_max, y_range)
            .map_err(|e| anyhow!("plot {}: {e}", path.display()))?;
        chart
            .configure_mesh()
            .x_desc("environment steps")
            .x_labels(6)
            .x_label_formatter(&steps_label)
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

/// One algorithm's curves over seeds: per point, `(mean, lower, upper)` of each of the
/// [`PANELS`] (the interval's ends; `lower = upper = mean` where there is no interval).
#[derive(Clone, Debug, PartialEq)]
pub struct MeanBand {
    /// Legend text.
    pub label: String,
    /// Environment steps of each point.
    pub steps: Vec<f64>,
    /// ER, ECV and CTV, one `(mean, lower, upper)` per point.
    pub series: [Vec<(f64, f64, f64)>; 3],
}

/// Colours of the grid figure's algorithms, in table order (then repeated): one per algorithm of
/// the largest grid (the eight algorithms and four ablations).
const BAND_COLORS: [RGBColor; 12] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
    RGBColor(188, 189, 34),
    RGBColor(127, 127, 127),
    RGBColor(0, 0, 128),
    RGBColor(128, 0, 0),
];

/// The grid figure (the paper's Figure 4 over seeds): the three [`PANELS`] side by side, in each
/// a mean line and a shaded confidence band per algorithm, the legend in the ER panel.
pub fn write_bands(path: &Path, title: &str, bands: &[MeanBand]) -> Result<()> {
    let err = |e: &dyn std::fmt::Display| anyhow!("plot {}: {e}", path.display());
    // Many algorithms: taller panels, fainter bands, so the lines stay readable.
    let many = bands.len() > 4;
    let root = canvas(path, (1500, if many { 620 } else { 480 }), title)?;
    let band_alpha = if many { 0.08 } else { 0.2 };
    let areas = root.split_evenly((1, 3));
    let x_max = bands
        .iter()
        .flat_map(|b| b.steps.iter().copied())
        .fold(1.0f64, f64::max);
    for (k, (area, (name, _, _))) in areas.iter().zip(PANELS).enumerate() {
        // With many algorithms the widest band (three seeds: t = 4.3) would set the scale and
        // squash every mean line; the means set it then, and the bands are clipped at the frame.
        let y_range = if many {
            padded_range(bands.iter().flat_map(|b| b.series[k].iter().map(|p| p.0)))
        } else {
            padded_range(
                bands
                    .iter()
                    .flat_map(|b| b.series[k].iter().flat_map(|&(_, lo, hi)| [lo, hi])),
            )
        };
        let mut chart = ChartBuilder::on(area)
            .caption(name, (tasks::font::FAMILY, 18))
            .margin(12)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..x_max, y_range)
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc("environment steps")
            .x_labels(6)
            .x_label_formatter(&steps_label)
            .draw()
            .map_err(|e| err(&e))?;
        for (i, b) in bands.iter().enumerate() {
            let color = BAND_COLORS[i % BAND_COLORS.len()];
            let pts = &b.series[k];
            let mut outline: Vec<(f64, f64)> =
                b.steps.iter().zip(pts).map(|(&x, p)| (x, p.2)).collect();
            outline.extend(b.steps.iter().zip(pts).rev().map(|(&x, p)| (x, p.1)));
            if pts.len() > 1 && pts.iter().any(|p| p.2 > p.1) {
                chart
                    .draw_series(std::iter::once(Polygon::new(
                        outline,
                        color.mix(band_alpha).filled(),
                    )))
                    .map_err(|e| err(&e))?;
            }
            let line = chart
                .draw_series(LineSeries::new(
                    b.steps.iter().zip(pts).map(|(&x, p)| (x, p.0)),
                    color.stroke_width(2),
                ))
                .map_err(|e| err(&e))?;
            if k == 0 {
                line.label(b.label.as_str()).legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 20, y)], color.stroke_width(2))
                });
            }
            if pts.len() == 1 {
                chart
                    .draw_series(std::iter::once(Circle::new(
                        (b.steps[0], pts[0].0),
                        3,
                        color.filled(),
                    )))
                    .map_err(|e| err(&e))?;
            }
        }
        if k == 0 && !bands.is_empty() {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperLeft)
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font((tasks::font::FAMILY, if many { 12 } else { 14 }))
                .draw()
                .map_err(|e| err(&e))?;
        }
    }
    root.present().map_err(|e| err(&e))?;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_labels_are_short() {
        let l = |x: f64| steps_label(&x);
        assert_eq!(
            [
                l(0.0),
                l(950.0),
                l(20_000.0),
                l(25_000.0),
                l(100_000.0),
                l(1_500_000.0)
            ],
            ["0", "950", "20k", "25k", "100k", "1.5M"]
        );
        assert_eq!(l(12_345.0), "12.3k");
    }
}
