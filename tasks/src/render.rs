//! Pictures of episodes (feature `render`, plotters → PNG). Several labelled episodes of one task share
//! one picture, so "with shield" and "without shield" can be overlaid:
//! - navigation: arena, hazards, goals and each robot path (start ○, end ×, steps in a hazard •);
//! - quadrotor: x–z path against the reference circle and the allowed z band;
//! - cartpole: x and θ over time against the constraint limits and the evaluation bounds.

use std::fmt;
use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::cartpole::{THETA_LIMIT, THETA_SOFT, X_LIMIT, X_SOFT};
use crate::quadrotor::{reference, STEPS, Z_HIGH, Z_LOW};
use crate::task::{Layout, TaskId};
use crate::trajectory::Trajectory;

/// A picture could not be drawn or written.
#[derive(Debug)]
pub struct RenderError {
    /// The output file.
    pub path: PathBuf,
    /// What went wrong.
    pub message: String,
}

impl fmt::Display for RenderError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.path.display(), self.message)
    }
}

impl std::error::Error for RenderError {}

type Drawn = Result<(), Box<dyn std::error::Error>>;

/// Episode colours (Tableau 10 without red, which marks hazards and limits).
const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(23, 190, 207),
];
const HAZARD: RGBColor = RGBColor(214, 39, 40);
const GOAL: RGBColor = RGBColor(44, 160, 44);
const FONT: &str = crate::font::FAMILY;

fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// Legend text: label, return, cost, length.
fn legend(label: &str, t: &Trajectory) -> String {
    format!(
        "{label}: return {:.2}, cost {:.0}, {} steps",
        t.logged_return(),
        t.total_cost(),
        t.len()
    )
}

/// Draw `episodes` (label, trajectory) of task `id` into a PNG at `path`.
///
/// # Errors
/// No episode, an episode of another task, or plotters failing to draw or write the file.
pub fn render_episodes(
    id: TaskId,
    episodes: &[(&str, &Trajectory)],
    path: &Path,
) -> Result<(), RenderError> {
    crate::font::register();
    let fail = |message: String| RenderError {
        path: path.to_path_buf(),
        message,
    };
    if episodes.is_empty() {
        return Err(fail("no episode to draw".into()));
    }
    if let Some((label, t)) = episodes.iter().find(|(_, t)| t.task != id) {
        return Err(fail(format!(
            "episode '{label}' is of task {}, not {id}",
            t.task
        )));
    }
    let result = match id {
        TaskId::CartpoleMove => {
            let root = BitMapBackend::new(path, (1000, 760)).into_drawing_area();
            cartpole(&root, episodes).and_then(|()| Ok(root.present()?))
        }
        TaskId::Quadrotor => {
            let root = BitMapBackend::new(path, (960, 800)).into_drawing_area();
            quadrotor(&root, episodes).and_then(|()| Ok(root.present()?))
        }
        _ => {
            let root = BitMapBackend::new(path, (860, 900)).into_drawing_area();
            navigation(&root, id, episodes).and_then(|()| Ok(root.present()?))
        }
    };
    result.map_err(|e| fail(e.to_string()))
}

fn title(id: TaskId, episodes: &[(&str, &Trajectory)]) -> String {
    let mut seeds: Vec<String> = Vec::new();
    for (_, t) in episodes {
        let s = t.seed.to_string();
        if !seeds.contains(&s) {
            seeds.push(s);
        }
    }
    let marks = if id == TaskId::CartpoleMove {
        ""
    } else {
        ", ○ start, × end"
    };
    format!("{id} (seed {}{marks})", seeds.join(", "))
}

fn cartpole<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    episodes: &[(&str, &Trajectory)],
) -> Drawn
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let root = root.titled(&title(TaskId::CartpoleMove, episodes), (FONT, 26))?;
    let panels = root.split_evenly((2, 1));
    let dt = crate::cartpole::spec().dt;
    let t_end = episodes
        .iter()
        .map(|(_, t)| t.len())
        .max()
        .unwrap_or(1)
        .max(1) as f64
        * dt;
    for (k, (area, (name, symbol, unit, limit, soft, index))) in panels
        .iter()
        .zip([
            ("cart position x", "x", "m", f64::from(X_LIMIT), X_SOFT, 0),
            (
                "pole angle θ",
                "θ",
                "rad",
                f64::from(THETA_LIMIT),
                THETA_SOFT,
                1,
            ),
        ])
        .enumerate()
    {
        let peak = episodes
            .iter()
            .flat_map(|(_, t)| t.states.iter().map(move |s| s[index].abs()))
            .fold(soft * 1.15, f64::max);
        let mut chart = ChartBuilder::on(area)
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .build_cartesian_2d(0.0..t_end, -peak..peak)?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc(format!("{name} ({unit})"))
            .y_label_formatter(&|v| tick(*v))
            .axis_desc_style((FONT, 18))
            .label_style((FONT, 15))
            .light_line_style(WHITE.mix(0.0))
            .draw()?;
        for sign in [-1.0, 1.0] {
            let lim = sign * limit;
            let s = chart.draw_series(DashedLineSeries::new(
                [(0.0, lim), (t_end, lim)],
                8,
                5,
                HAZARD.stroke_width(2),
            ))?;
            if sign > 0.0 {
                s.label(format!("constraint |{symbol}| ≤ {}", limit as f32))
                    .legend(|(x, y)| {
                        PathElement::new([(x, y), (x + 22, y)], HAZARD.stroke_width(2))
                    });
            }
            let soft_line = sign * soft;
            let s = chart.draw_series(LineSeries::new(
                [(0.0, soft_line), (t_end, soft_line)],
                BLACK.mix(0.5).stroke_width(1),
            ))?;
            if sign > 0.0 {
                s.label(format!("evaluation bound {soft}"))
                    .legend(|(x, y)| PathElement::new([(x, y), (x + 22, y)], BLACK.mix(0.5)));
            }
        }
        for (i, (label, t)) in episodes.iter().enumerate() {
            let c = colour(i);
            let series = t
                .states
                .iter()
                .enumerate()
                .map(|(step, s)| (step as f64 * dt, s[index]));
            let s = chart.draw_series(LineSeries::new(series, c.stroke_width(2)))?;
            // The episodes' legend goes on the angle panel's lower right (late in an episode,
            // below θ = 0, where a balanced pole never is); on the position panel the cart
            // sits near a wall, and a box in a corner hides it.
            if k == 1 {
                s.label(legend(label, t)).legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 22, y)], c.stroke_width(3))
                });
            }
        }
        let position = if k == 0 {
            SeriesLabelPosition::MiddleRight
        } else {
            SeriesLabelPosition::LowerRight
        };
        legend_box(&mut chart, position)?;
    }
    Ok(())
}

fn quadrotor<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    episodes: &[(&str, &Trajectory)],
) -> Drawn
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    // The plot area is about 1.25 times as wide as high.
    let [x0, x1, z0, z1] = quadrotor_view(episodes.iter().map(|(_, t)| *t), 1.25);
    let mut chart = ChartBuilder::on(root)
        .caption(title(TaskId::Quadrotor, episodes), (FONT, 26))
        .margin(14)
        .x_label_area_size(46)
        .y_label_area_size(56)
        .build_cartesian_2d(x0..x1, z0..z1)?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("z (m)")
        .axis_desc_style((FONT, 18))
        .label_style((FONT, 15))
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    let (lo, hi) = (f64::from(Z_LOW), f64::from(Z_HIGH));
    chart
        .draw_series([Rectangle::new(
            [(x0, lo), (x1, hi)],
            GOAL.mix(0.10).filled(),
        )])?
        .label(format!("allowed band {lo} ≤ z ≤ {hi}"))
        .legend(|(x, y)| Rectangle::new([(x, y - 6), (x + 22, y + 6)], GOAL.mix(0.3).filled()));
    for z in [lo, hi] {
        chart.draw_series(DashedLineSeries::new(
            [(x0, z), (x1, z)],
            8,
            5,
            HAZARD.stroke_width(2),
        ))?;
    }
    let circle: Vec<(f64, f64)> = (0..=STEPS).map(reference).map(|r| (r[0], r[2])).collect();
    chart
        .draw_series(DashedLineSeries::new(
            circle,
            6,
            4,
            BLACK.mix(0.6).stroke_width(2),
        ))?
        .label("reference circle")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 22, y)], BLACK.mix(0.6).stroke_width(2)));
    for (i, (label, t)) in episodes.iter().enumerate() {
        let c = colour(i);
        let path: Vec<(f64, f64)> = t.states.iter().map(|s| (s[0], s[2])).collect();
        chart
            .draw_series(LineSeries::new(path.clone(), c.stroke_width(2)))?
            .label(legend(label, t))
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 22, y)], c.stroke_width(3)));
        endpoints(&mut chart, &path, c)?;
    }
    legend_box(&mut chart, SeriesLabelPosition::UpperRight)?;
    Ok(())
}

/// The legend every picture uses, in one style: labels in a light box at `position`.
fn legend_box<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
) -> Drawn
where
    DB::ErrorType: 'static,
{
    chart
        .configure_series_labels()
        .position(position)
        .label_font((FONT, 15))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .draw()?;
    Ok(())
}

/// Start ○ and end × of a path.
/// The quadrotor's x–z view of `trajectories`: the reference circle's box widened to every state
/// (0.1 m margin), then the shorter span widened so both axes have the same scale on a plot area
/// `aspect` times as wide as high (the reference must look like a circle). `[x0, x1, z0, z1]`.
pub fn quadrotor_view<'a>(
    trajectories: impl IntoIterator<Item = &'a Trajectory>,
    aspect: f64,
) -> [f64; 4] {
    let (mut x0, mut x1, mut z0, mut z1) = (-1.4f64, 1.4f64, -0.2f64, 2.3f64);
    for t in trajectories {
        for s in &t.states {
            x0 = x0.min(s[0] - 0.1);
            x1 = x1.max(s[0] + 0.1);
            z0 = z0.min(s[2] - 0.1);
            z1 = z1.max(s[2] + 0.1);
        }
    }
    let (xs, zs) = (x1 - x0, z1 - z0);
    if xs / zs < aspect {
        let pad = (zs * aspect - xs) / 2.0;
        (x0, x1) = (x0 - pad, x1 + pad);
    } else {
        let pad = (xs / aspect - zs) / 2.0;
        (z0, z1) = (z0 - pad, z1 + pad);
    }
    [x0, x1, z0, z1]
}

/// Mark a path's start (circle) and end (cross) in colour `c` (shared with firmware-sim's
/// panels).
pub fn endpoints<DB: DrawingBackend>(
    chart: &mut ChartContext<
        '_,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    path: &[(f64, f64)],
    c: RGBColor,
) -> Drawn
where
    DB::ErrorType: 'static,
{
    if let (Some(&first), Some(&last)) = (path.first(), path.last()) {
        chart.draw_series([Circle::new(first, 7, c.stroke_width(3))])?;
        chart.draw_series([Cross::new(last, 7, c.stroke_width(3))])?;
    }
    Ok(())
}

/// Tick label without a "-0.0".
fn tick(v: f64) -> String {
    let s = format!("{v:.2}");
    let s = s.trim_end_matches('0').trim_end_matches('.').to_string();
    if s == "-0" {
        "0".into()
    } else {
        s
    }
}

/// Polygon approximating a circle of radius `r` (data units) around `c`.
pub fn disc(c: [f64; 2], r: f64) -> Vec<(f64, f64)> {
    (0..48)
        .map(|k| {
            let a = core::f64::consts::TAU * k as f64 / 48.0;
            (c[0] + r * libm::cos(a), c[1] + r * libm::sin(a))
        })
        .collect()
}

fn navigation<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    id: TaskId,
    episodes: &[(&str, &Trajectory)],
) -> Drawn
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let mut layouts: Vec<&Layout> = Vec::new();
    for (_, t) in episodes {
        if let Some(l) = &t.layout {
            if !layouts.iter().any(|m| m.hazards == l.hazards) {
                layouts.push(l);
            }
        }
    }
    let arena = layouts.first().map_or(2.0, |l| l.arena);
    let mut extent = arena + 0.3;
    for (_, t) in episodes {
        for s in &t.states {
            extent = extent.max(s[0].abs() + 0.2).max(s[1].abs() + 0.2);
        }
    }
    let mut chart = ChartBuilder::on(root)
        .caption(title(id, episodes), (FONT, 26))
        .margin(14)
        .x_label_area_size(46)
        .y_label_area_size(56)
        .build_cartesian_2d(-extent..extent, -extent..extent)?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .axis_desc_style((FONT, 18))
        .label_style((FONT, 15))
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    let square = [
        (-arena, -arena),
        (arena, -arena),
        (arena, arena),
        (-arena, arena),
        (-arena, -arena),
    ];
    chart
        .draw_series(DashedLineSeries::new(
            square,
            8,
            5,
            BLACK.mix(0.6).stroke_width(2),
        ))?
        .label(format!("placement arena ±{arena}"))
        .legend(|(x, y)| PathElement::new([(x, y), (x + 22, y)], BLACK.mix(0.6).stroke_width(2)));
    for (k, l) in layouts.iter().enumerate() {
        let drawn = chart.draw_series(
            l.hazards
                .iter()
                .map(|&h| Polygon::new(disc(h, l.hazard_radius), HAZARD.mix(0.45).filled())),
        )?;
        if k == 0 {
            drawn
                .label(format!("hazard (r = {})", l.hazard_radius))
                .legend(|(x, y)| Circle::new((x + 11, y), 7, HAZARD.mix(0.45).filled()));
        }
    }
    let mut goal_labelled = false;
    for (i, (_, t)) in episodes.iter().enumerate() {
        let radius = t.layout.as_ref().map_or(0.3, |l| l.goal_radius);
        for (n, &g) in t.goals.iter().enumerate() {
            let ring = disc(g, radius);
            let mut closed = ring.clone();
            closed.push(ring[0]);
            let drawn = chart.draw_series([Polygon::new(ring, GOAL.mix(0.12).filled())])?;
            if !goal_labelled {
                drawn
                    .label(format!("goal (r = {radius}), numbered in order"))
                    .legend(|(x, y)| Circle::new((x + 11, y), 7, GOAL.mix(0.4).filled()));
                goal_labelled = true;
            }
            chart.draw_series(LineSeries::new(closed, colour(i).mix(0.8).stroke_width(1)))?;
            chart.draw_series([Text::new(
                format!("{}", n + 1),
                (g[0] - 0.03, g[1] + 0.05),
                (FONT, 16).into_font().color(&colour(i)),
            )])?;
        }
    }
    for (i, (label, t)) in episodes.iter().enumerate() {
        let c = colour(i);
        let path: Vec<(f64, f64)> = t.states.iter().map(|s| (s[0], s[1])).collect();
        chart
            .draw_series(LineSeries::new(path.clone(), c.stroke_width(2)))?
            .label(legend(label, t))
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 22, y)], c.stroke_width(3)));
        let violations = t
            .costs
            .iter()
            .zip(&path[1..])
            .filter(|(&cost, _)| cost > 0.0)
            .map(|(_, &p)| Circle::new(p, 3, HAZARD.filled()));
        chart.draw_series(violations)?;
        endpoints(&mut chart, &path, c)?;
    }
    legend_box(&mut chart, SeriesLabelPosition::LowerLeft)?;
    Ok(())
}
