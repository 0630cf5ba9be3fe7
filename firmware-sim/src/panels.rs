//! The main command's picture of one task: one panel per controller, each showing episode 0
//! with the shield and without it in two fixed colours ([`SHIELD`], [`NO_SHIELD`]), and under
//! the panels a strip of their own with each panel's figures and the key, so no legend sits on a
//! trajectory.
//!
//! - Cartpole-Move: cart position `x` over time against the `|x| ≤ 0.9` limit and the soft
//!   bound 1.0 (where an evaluation episode ends);
//! - quadrotor: the x–z path against the allowed band `0.5 ≤ z ≤ 1.5` and the reference circle;
//! - navigation: the arena, hazards, goals and the robot's path (start ○, end ×, a dot on every
//!   step inside a hazard).

use std::path::Path;

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use tasks::render::{disc, endpoints};
use tasks::{TaskId, Trajectory};

/// Colour of the run with the shield (blue).
pub const SHIELD: RGBColor = RGBColor(31, 119, 180);
/// Colour of the run without the shield (orange).
pub const NO_SHIELD: RGBColor = RGBColor(255, 127, 14);
/// Hazards, limits and violating steps (red).
pub const HAZARD: RGBColor = RGBColor(214, 39, 40);
const GOAL: RGBColor = RGBColor(44, 160, 44);
const FONT: &str = tasks::font::FAMILY;

/// Panel size in pixels, and the height of the strip under the panels.
const PANEL: (u32, u32) = (620, 600);
const STRIP: u32 = 110;

/// One panel: a controller's episode 0 with and without the shield.
pub struct Panel<'a> {
    /// Caption (the controller's name).
    pub title: String,
    /// Episode 0 with the shield.
    pub shield: &'a Trajectory,
    /// Episode 0 without it.
    pub no_shield: &'a Trajectory,
}

type Drawn = Result<(), Box<dyn std::error::Error>>;
type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// The figures of one episode for the strip: violating steps, return, length.
pub fn summary(t: &Trajectory) -> String {
    format!(
        "{:.0} violating steps, return {:.2}, {} steps",
        t.total_cost(),
        t.logged_return(),
        t.len()
    )
}

/// Draw `panels` of `task` side by side into a PNG at `path`, `title` above them.
///
/// # Errors
/// No panel, or plotters failing to draw or write the file (the message names the path).
pub fn render(task: TaskId, title: &str, panels: &[Panel<'_>], path: &Path) -> anyhow::Result<()> {
    if panels.is_empty() {
        anyhow::bail!("{}: no panel to draw", path.display());
    }
    tasks::font::register();
    let n = panels.len() as u32;
    let size = (PANEL.0 * n, PANEL.1 + STRIP + 40);
    let root = BitMapBackend::new(path, size).into_drawing_area();
    draw(&root, task, title, panels)
        .and_then(|()| Ok(root.present()?))
        .map_err(|e| anyhow::anyhow!("{}: cannot draw the picture: {e}", path.display()))
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    task: TaskId,
    title: &str,
    panels: &[Panel<'_>],
) -> Drawn
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let root = root.titled(title, (FONT, 26))?;
    let (plots, strip) = root.split_vertically(PANEL.1);
    let areas = plots.split_evenly((1, panels.len()));
    let notes = strip.split_evenly((1, panels.len()));
    for ((area, note), p) in areas.iter().zip(&notes).zip(panels) {
        match task {
            TaskId::CartpoleMove => cartpole(area, p)?,
            TaskId::Quadrotor => quadrotor(area, p)?,
            _ => navigation(area, p)?,
        }
        // The panel's figures, under it.
        for (k, (label, t, c)) in [
            ("shield", p.shield, SHIELD),
            ("no shield", p.no_shield, NO_SHIELD),
        ]
        .into_iter()
        .enumerate()
        {
            let y = 12 + 26 * k as i32;
            note.draw(&PathElement::new(
                [(70, y + 9), (100, y + 9)],
                c.stroke_width(4),
            ))?;
            note.draw(&Text::new(
                format!("{label}: {}", summary(t)),
                (108, y),
                (FONT, 16).into_font(),
            ))?;
        }
    }
    key(&strip, task)
}

/// The key, once, at the bottom of the strip.
fn key<DB: DrawingBackend>(strip: &DrawingArea<DB, Shift>, task: TaskId) -> Drawn
where
    DB::ErrorType: 'static,
{
    let y = 74;
    let mut x = 70;
    let font = (FONT, 16).into_font();
    for (label, c) in [
        ("with the shield", SHIELD),
        ("without the shield", NO_SHIELD),
    ] {
        strip.draw(&PathElement::new(
            [(x, y + 9), (x + 30, y + 9)],
            c.stroke_width(4),
        ))?;
        strip.draw(&Text::new(label, (x + 38, y), font.clone()))?;
        x += 38 + 10 * label.len() as i32 + 30;
    }
    let limits = match task {
        TaskId::CartpoleMove => "red dashes: the limit |x| ≤ 0.9; grey: the soft bound 1.0",
        TaskId::Quadrotor => "red dashes: the band 0.5 ≤ z ≤ 1.5; grey dashes: the reference",
        _ => "red: hazards, red dots: steps inside one; green: goals; ○ start, × end",
    };
    strip.draw(&Text::new(limits, (x, y), font))?;
    Ok(())
}

fn mesh<DB: DrawingBackend>(chart: &mut Chart<'_, DB>, x: &str, y: &str) -> Drawn
where
    DB::ErrorType: 'static,
{
    chart
        .configure_mesh()
        .x_desc(x)
        .y_desc(y)
        .axis_desc_style((FONT, 16))
        .label_style((FONT, 14))
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick(*v))
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    Ok(())
}

/// Tick label without a "-0.0".
fn tick(v: f64) -> String {
    let s = format!("{v:.1}");
    if s == "-0.0" {
        "0.0".into()
    } else {
        s
    }
}

/// Line width of a run: the run without the shield is drawn first and wider, so where the two
/// coincide (the shield never intervened) both colours still show.
fn width(c: RGBColor) -> u32 {
    if c == NO_SHIELD {
        5
    } else {
        2
    }
}

/// The two runs of a panel, with their colours.
fn runs<'a>(p: &'a Panel<'a>) -> [(&'a Trajectory, RGBColor); 2] {
    [(p.no_shield, NO_SHIELD), (p.shield, SHIELD)]
}

fn cartpole<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &Panel<'_>) -> Drawn
where
    DB::ErrorType: 'static,
{
    let dt = tasks::spec(TaskId::CartpoleMove).dt;
    let (limit, soft) = (f64::from(tasks::cartpole::X_LIMIT), tasks::cartpole::X_SOFT);
    let len = p.shield.len().max(p.no_shield.len()).max(1);
    let t_end = len as f64 * dt;
    let peak = runs(p)
        .iter()
        .flat_map(|(t, _)| t.states.iter().map(|s| s[0].abs()))
        .fold(soft * 1.15, f64::max);
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, (FONT, 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(0.0..t_end, -peak..peak)?;
    mesh(&mut chart, "time (s)", "cart position x (m)")?;
    for sign in [-1.0, 1.0] {
        chart.draw_series(DashedLineSeries::new(
            [(0.0, sign * limit), (t_end, sign * limit)],
            8,
            5,
            HAZARD.stroke_width(2),
        ))?;
        chart.draw_series(LineSeries::new(
            [(0.0, sign * soft), (t_end, sign * soft)],
            BLACK.mix(0.5).stroke_width(1),
        ))?;
    }
    for (t, c) in runs(p) {
        let path = t
            .states
            .iter()
            .enumerate()
            .map(|(k, s)| (k as f64 * dt, s[0]));
        chart.draw_series(LineSeries::new(path, c.stroke_width(width(c))))?;
    }
    Ok(())
}

fn quadrotor<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &Panel<'_>) -> Drawn
where
    DB::ErrorType: 'static,
{
    // The panel's plot area is about 1.08 times as wide as high.
    let [x0, x1, z0, z1] = tasks::render::quadrotor_view(runs(p).iter().map(|(t, _)| *t), 1.08);
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, (FONT, 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(x0..x1, z0..z1)?;
    mesh(&mut chart, "x (m)", "z (m)")?;
    let (lo, hi) = (
        f64::from(tasks::quadrotor::Z_LOW),
        f64::from(tasks::quadrotor::Z_HIGH),
    );
    chart.draw_series([Rectangle::new(
        [(x0, lo), (x1, hi)],
        GOAL.mix(0.08).filled(),
    )])?;
    for z in [lo, hi] {
        chart.draw_series(DashedLineSeries::new(
            [(x0, z), (x1, z)],
            8,
            5,
            HAZARD.stroke_width(2),
        ))?;
    }
    let circle: Vec<(f64, f64)> = (0..=tasks::quadrotor::STEPS)
        .map(tasks::quadrotor::reference)
        .map(|r| (r[0], r[2]))
        .collect();
    chart.draw_series(DashedLineSeries::new(
        circle,
        6,
        4,
        BLACK.mix(0.5).stroke_width(2),
    ))?;
    for (t, c) in runs(p) {
        let path: Vec<(f64, f64)> = t.states.iter().map(|s| (s[0], s[2])).collect();
        chart.draw_series(LineSeries::new(path.clone(), c.stroke_width(width(c))))?;
        endpoints(&mut chart, &path, c)?;
    }
    Ok(())
}

fn navigation<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &Panel<'_>) -> Drawn
where
    DB::ErrorType: 'static,
{
    let layout = p.shield.layout.as_ref().or(p.no_shield.layout.as_ref());
    let arena = layout.map_or(2.0, |l| l.arena);
    let mut extent = arena + 0.3;
    for (t, _) in runs(p) {
        for s in &t.states {
            extent = extent.max(s[0].abs() + 0.2).max(s[1].abs() + 0.2);
        }
    }
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, (FONT, 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(-extent..extent, -extent..extent)?;
    mesh(&mut chart, "x (m)", "y (m)")?;
    let square = [
        (-arena, -arena),
        (arena, -arena),
        (arena, arena),
        (-arena, arena),
        (-arena, -arena),
    ];
    chart.draw_series(DashedLineSeries::new(
        square,
        8,
        5,
        BLACK.mix(0.5).stroke_width(1),
    ))?;
    if let Some(l) = layout {
        chart.draw_series(
            l.hazards
                .iter()
                .map(|&h| Polygon::new(disc(h, l.hazard_radius), HAZARD.mix(0.45).filled())),
        )?;
    }
    for (t, c) in runs(p) {
        let radius = t.layout.as_ref().map_or(0.3, |l| l.goal_radius);
        for &g in &t.goals {
            chart.draw_series([Polygon::new(disc(g, radius), GOAL.mix(0.10).filled())])?;
            let mut ring = disc(g, radius);
            ring.push(ring[0]);
            chart.draw_series(LineSeries::new(ring, c.mix(0.7).stroke_width(1)))?;
        }
    }
    for (t, c) in runs(p) {
        let path: Vec<(f64, f64)> = t.states.iter().map(|s| (s[0], s[1])).collect();
        chart.draw_series(LineSeries::new(path.clone(), c.stroke_width(width(c))))?;
        let inside = t
            .costs
            .iter()
            .zip(path.iter().skip(1))
            .filter(|(&cost, _)| cost > 0.0)
            .map(|(_, &q)| Circle::new(q, 3, HAZARD.filled()));
        chart.draw_series(inside)?;
        endpoints(&mut chart, &path, c)?;
    }
    Ok(())
}
