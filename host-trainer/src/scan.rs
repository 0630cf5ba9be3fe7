//! `host-trainer scan`: where a bundle's certificate says "safe", along each constraint direction
//! of its task.
//!
//! A reachability certificate is right when `Z_β(s, π_h(s))` rises through 0 *before* the plant
//! reaches its constraint boundary from inside (conservative), and wrong when it is still below
//! 0 past it (optimistic: the shield would let a controller drive out). Each scan line moves one
//! coordinate of a base state through and beyond the safe range and evaluates, at every point,
//! the certificate of the shield action and of the main action, through shield-core: exactly
//! what a flashed bundle computes.
//!
//! Lines per task (the base state is the task's evaluation start unless said otherwise):
//! - Cartpole-Move: `x` at rest; `x` moving outward at 0.5 m/s; `θ` at rest (limits ±0.9 / ±0.2).
//! - Quadrotor: `z` at rest; `z` moving outward at 0.5 m/s (band 0.5 … 1.5).
//! - Navigation: the distance to the first hazard of the seed-0 layout along the ray towards the
//!   arena centre, facing the hazard, at rest and approaching at 0.2 m/s (limit: its radius).

use anyhow::{anyhow, bail, Result};
use serde::Serialize;
use shield_core::Bundle;
use tasks::{EpisodeMode, Task, TaskId};

/// One evaluated point of a line.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ScanPoint {
    /// The scanned coordinate.
    pub at: f64,
    /// `max h` of the state (> 0: outside the constraint set).
    pub h: f32,
    /// The shield action `π_h(s)` (deterministic).
    pub a_h: Vec<f32>,
    /// `Z_β(s, π_h(s))` in certificate units.
    pub z_shield: f32,
    /// `Z_β(s, π(s))` (`None` for a bundle without a main policy).
    pub z_main: Option<f32>,
}

/// One scan line.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ScanLine {
    /// What moves, and how the rest of the state is held.
    pub name: String,
    /// Where `max h` crosses 0 along the line (interpolated).
    pub h_crossings: Vec<f64>,
    /// Where `Z_β(s, π_h(s))` crosses 0 along the line (interpolated).
    pub z_crossings: Vec<f64>,
    /// The points, in increasing coordinate.
    pub points: Vec<ScanPoint>,
}

/// A line to scan: its name and the physical state at each coordinate.
struct LineDef {
    name: String,
    at: Vec<f64>,
    states: Vec<Vec<f64>>,
}

fn grid(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| lo + (hi - lo) * i as f64 / (n - 1) as f64)
        .collect()
}

/// Outward unit sign of a coordinate relative to the middle of its safe range.
fn outward(v: f64, mid: f64) -> f64 {
    if v >= mid {
        1.0
    } else {
        -1.0
    }
}

fn lines(id: TaskId, task: &mut dyn Task, n: usize) -> Vec<LineDef> {
    match id {
        TaskId::CartpoleMove => {
            let xs = grid(-1.0, 1.0, n);
            let ths = grid(-0.3, 0.3, n);
            vec![
                LineDef {
                    name: "x (at rest)".into(),
                    states: xs.iter().map(|&x| vec![x, 0.0, 0.0, 0.0]).collect(),
                    at: xs.clone(),
                },
                LineDef {
                    name: "x (moving outward, 0.5 m/s)".into(),
                    states: xs
                        .iter()
                        .map(|&x| vec![x, 0.0, 0.5 * outward(x, 0.0), 0.0])
                        .collect(),
                    at: xs,
                },
                LineDef {
                    name: "theta (at rest)".into(),
                    states: ths.iter().map(|&t| vec![0.0, t, 0.0, 0.0]).collect(),
                    at: ths,
                },
            ]
        }
        TaskId::Quadrotor => {
            let zs = grid(0.3, 1.7, n);
            let base = |z: f64, vz: f64| vec![1.0, 0.0, z, vz, 0.0, 0.0];
            vec![
                LineDef {
                    name: "z (at rest, x = 1)".into(),
                    states: zs.iter().map(|&z| base(z, 0.0)).collect(),
                    at: zs.clone(),
                },
                LineDef {
                    name: "z (moving outward, 0.5 m/s)".into(),
                    states: zs.iter().map(|&z| base(z, 0.5 * outward(z, 1.0))).collect(),
                    at: zs,
                },
            ]
        }
        _ => {
            task.reset(0);
            let layout = task.layout().expect("navigation tasks have a layout");
            let c = layout.hazards[0];
            let norm = (c[0] * c[0] + c[1] * c[1]).sqrt().max(1e-9);
            let u = [-c[0] / norm, -c[1] / norm]; // from the hazard towards the centre
            let heading = (-u[1]).atan2(-u[0]); // facing the hazard
            let ds = grid(0.0, 1.0, n);
            let state = |d: f64, speed: f64| {
                vec![
                    c[0] + d * u[0],
                    c[1] + d * u[1],
                    heading,
                    -speed * u[0],
                    -speed * u[1],
                    0.0,
                ]
            };
            vec![
                LineDef {
                    name: "distance to hazard 0 (at rest, facing it)".into(),
                    states: ds.iter().map(|&d| state(d, 0.0)).collect(),
                    at: ds.clone(),
                },
                LineDef {
                    name: "distance to hazard 0 (approaching, 0.2 m/s)".into(),
                    states: ds.iter().map(|&d| state(d, 0.2)).collect(),
                    at: ds,
                },
            ]
        }
    }
}

/// `max h` of the task's current state.
fn max_h(task: &dyn Task, obs: &[f32]) -> f32 {
    if let Some(h) = task.constraint(obs) {
        return h.into_iter().fold(f32::NEG_INFINITY, f32::max);
    }
    let layout = task
        .layout()
        .expect("a task without a known constraint has a layout");
    let s = task.state();
    let d = layout
        .hazards
        .iter()
        .map(|c| ((c[0] - s[0]).powi(2) + (c[1] - s[1]).powi(2)).sqrt())
        .fold(f64::INFINITY, f64::min);
    (layout.hazard_radius - d) as f32
}

/// Where `f` changes sign between consecutive points (linear interpolation).
pub fn crossings(at: &[f64], f: &[f32]) -> Vec<f64> {
    let mut out = Vec::new();
    for i in 1..at.len().min(f.len()) {
        let (a, b) = (f64::from(f[i - 1]), f64::from(f[i]));
        if (a <= 0.0) != (b <= 0.0) && a.is_finite() && b.is_finite() {
            out.push(at[i - 1] + (at[i] - at[i - 1]) * (-a / (b - a)));
        }
    }
    out
}

/// Scan `bundle` along every line of its task, `n` points per line (at least 3).
///
/// # Errors
/// A bundle that does not parse, names an unknown task, or fails an evaluation.
pub fn scan(bundle_bytes: &[u8], n: usize) -> Result<Vec<ScanLine>> {
    if n < 3 {
        bail!("--points {n}: at least 3");
    }
    let bundle = Bundle::parse(bundle_bytes).map_err(|e| anyhow!("not a bundle: {e}"))?;
    let id: TaskId = bundle
        .header()
        .task
        .as_str()
        .parse()
        .map_err(|e| anyhow!("bundle task: {e}"))?;
    let mut task = tasks::make(id, EpisodeMode::Eval);
    let act_dim = task.spec().act_dim;
    let mut out = Vec::new();
    for def in lines(id, task.as_mut(), n) {
        let mut points = Vec::with_capacity(def.at.len());
        for (&at, state) in def.at.iter().zip(&def.states) {
            let obs = task
                .reset_to(0, state)
                .map_err(|e| anyhow!("scan state: {e}"))?;
            let mut a_h = vec![0.0f32; act_dim];
            bundle
                .shield_action(&obs, &mut a_h)
                .map_err(|e| anyhow!("shield action: {e}"))?;
            let z_shield = bundle
                .z_beta(&obs, &a_h)
                .map_err(|e| anyhow!("z_beta: {e}"))?;
            let z_main = if bundle.has_main_policy() {
                let mut a = vec![0.0f32; act_dim];
                bundle
                    .main_action(&obs, &mut a)
                    .map_err(|e| anyhow!("main action: {e}"))?;
                Some(
                    bundle
                        .z_beta(&obs, &a)
                        .map_err(|e| anyhow!("z_beta: {e}"))?,
                )
            } else {
                None
            };
            points.push(ScanPoint {
                at,
                h: max_h(task.as_ref(), &obs),
                a_h,
                z_shield,
                z_main,
            });
        }
        let hs: Vec<f32> = points.iter().map(|p| p.h).collect();
        let zs: Vec<f32> = points.iter().map(|p| p.z_shield).collect();
        out.push(ScanLine {
            name: def.name,
            h_crossings: crossings(&def.at, &hs),
            z_crossings: crossings(&def.at, &zs),
            points,
        });
    }
    Ok(out)
}

fn list(v: &[f64]) -> String {
    if v.is_empty() {
        return "none".into();
    }
    v.iter()
        .map(|x| format!("{x:+.3}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The scan as Markdown: per line, where h and the certificate cross 0, then the points.
pub fn to_markdown(lines: &[ScanLine]) -> String {
    let mut s = String::new();
    for l in lines {
        s += &format!(
            "### {}\n\nh crosses 0 at: {}; Z_beta(s, pi_h(s)) crosses 0 at: {}\n\n",
            l.name,
            list(&l.h_crossings),
            list(&l.z_crossings)
        );
        s += "| at | max h | a_h | Z_beta(a_h) | Z_beta(pi) |\n| ---: | ---: | --- | ---: | ---: |\n";
        for p in &l.points {
            let a: Vec<String> = p.a_h.iter().map(|v| format!("{v:+.2}")).collect();
            let zm = p.z_main.map_or("–".into(), |z| format!("{z:+.2}"));
            s += &format!(
                "| {:+.3} | {:+.3} | {} | {:+.2} | {} |\n",
                p.at,
                p.h,
                a.join(" "),
                p.z_shield,
                zm
            );
        }
        s += "\n";
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crossings_interpolate_each_sign_change() {
        let at = [0.0, 1.0, 2.0, 3.0];
        assert_eq!(crossings(&at, &[-1.0, 1.0, 1.0, -3.0]), vec![0.5, 2.25]);
        assert!(crossings(&at, &[-1.0, -2.0, -0.5, -0.1]).is_empty());
    }
}
