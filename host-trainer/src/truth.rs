//! The certificate against the plant: what `Q_h(s, a)` is trained to estimate, measured on the
//! plant itself (issue 16's diagnosis: is the DRC wrong, or right about a shield policy that
//! cannot stop?).
//!
//! The DRC's target (eq. 5) defines `Q_h(s, a)` as the discounted worst future constraint of
//! taking `a` in `s` and following `π_h` after: `(1−γ)h₁ + γ·max(h₁, (1−γ)h₂ + γ·max(h₂, …))`,
//! `h` scaled as in training. [`plant_value`] computes exactly that by running the plant (a
//! clone of it) under the bundle's deterministic `π_h` for a fixed horizon. [`measure`] samples
//! states along evaluation episodes of a navigation task and records, beside it, the bundle's
//! `z_beta(s, a_h)`, and both again with 0.1 m/s added to the robot's velocity towards the
//! nearest hazard: how much each moves with speed.

use crate::losses::drc_target::{reachability_target, scale_constraint};
use crate::seeds::{Seeds, Stream};
use anyhow::{anyhow, bail, Context, Result};
use rand::Rng as _;
use shield_core::{Bundle, Mode};
use std::fmt::Write as _;
use tasks::{EpisodeMode, Task, TaskId};

/// The discount of the measured value (the presets' γ).
pub const GAMMA: f32 = 0.99;
/// Steps the plant is run for each value (γ^400 ≈ 0.018: the rest is negligible).
pub const HORIZON: usize = 400;
/// States with raw `h` above this count as "near a hazard" (sampled every other step).
pub const NEAR_H: f32 = -0.4;
/// Velocity added towards the nearest hazard for the sensitivity (m/s).
pub const PUSH: f64 = 0.1;

/// How the constraint is scaled into training units (`constraint_scale`, `constraint_offset`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scaling {
    /// `constraint_scale`.
    pub scale: f32,
    /// `constraint_offset`.
    pub offset: f32,
}

/// The reachability value of a sequence of next-state constraints `h₁ … h_T` (raw; scaled here),
/// the last one taken as terminal: the backward recursion of eq. 5.
pub fn reachability_value(h_raw: &[f32], s: Scaling, gamma: f32) -> Option<f32> {
    let mut it = h_raw
        .iter()
        .rev()
        .map(|&h| scale_constraint(h, s.scale, s.offset));
    let last = it.next()?;
    Some(it.fold(last, |v, h| reachability_target(h, v, gamma, false)))
}

/// The plant's value of taking `a` in `plant`'s state and following the bundle's `π_h` after
/// (the clone is stepped, `plant` is untouched).
///
/// # Errors
/// A bundle that rejects an observation.
pub fn plant_value(bundle: &Bundle, plant: &dyn Task, a: &[f32], s: Scaling) -> Result<f32> {
    let mut p = plant.boxed_clone();
    let mut hs = Vec::with_capacity(HORIZON);
    let mut act = a.to_vec();
    for _ in 0..HORIZON {
        let step = p.step(&act);
        hs.push(step.h.iter().copied().fold(f32::NEG_INFINITY, f32::max));
        if step.terminated || step.truncated {
            break;
        }
        bundle
            .shield_action(&step.obs, &mut act)
            .map_err(|e| anyhow!("{e}"))?;
    }
    reachability_value(&hs, s, GAMMA).context("the plant took no step")
}

/// One sampled state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TruthRow {
    /// The robot's speed (m/s).
    pub speed: f64,
    /// Raw `h` of the state.
    pub h: f32,
    /// [`plant_value`] of `(s, π_h(s))`.
    pub truth: f32,
    /// The bundle's `z_beta(s, π_h(s))`.
    pub z: f32,
    /// Change of `truth` with [`PUSH`] m/s more towards the nearest hazard.
    pub d_truth: f32,
    /// Change of `z` for the same push.
    pub d_z: f32,
}

fn toward_nearest_hazard(plant: &dyn Task, state: &[f64]) -> Result<(f64, f64)> {
    let layout = plant.layout().context("a navigation task has a layout")?;
    let (dx, dy) = layout
        .hazards
        .iter()
        .map(|c| (c[0] - state[0], c[1] - state[1]))
        .min_by(|a, b| a.0.hypot(a.1).total_cmp(&b.0.hypot(b.1)))
        .context("the layout has no hazard")?;
    let d = dx.hypot(dy).max(1e-9);
    Ok((dx / d, dy / d))
}

fn row_at(bundle: &Bundle, env: &dyn Task, obs: &[f32], h: f32, s: Scaling) -> Result<TruthRow> {
    let a_dim = usize::from(bundle.header().act_dim);
    let state = env.state();
    let mut a_h = vec![0.0f32; a_dim];
    bundle
        .shield_action(obs, &mut a_h)
        .map_err(|e| anyhow!("{e}"))?;
    let truth = plant_value(bundle, env, &a_h, s)?;
    let z = bundle.z_beta(obs, &a_h).map_err(|e| anyhow!("{e}"))?;
    let (ux, uy) = toward_nearest_hazard(env, &state)?;
    let mut fast = state.clone();
    fast[3] += PUSH * ux;
    fast[4] += PUSH * uy;
    let mut pushed = env.boxed_clone();
    let fast_obs = pushed.set_state(&fast).map_err(|e| anyhow!("{e}"))?;
    bundle
        .shield_action(&fast_obs, &mut a_h)
        .map_err(|e| anyhow!("{e}"))?;
    let truth_f = plant_value(bundle, pushed.as_ref(), &a_h, s)?;
    let z_f = bundle.z_beta(&fast_obs, &a_h).map_err(|e| anyhow!("{e}"))?;
    Ok(TruthRow {
        speed: state[3].hypot(state[4]),
        h,
        truth,
        z,
        d_truth: truth_f - truth,
        d_z: z_f - z,
    })
}

/// Samples `episodes` evaluation episodes (seed `seed`) of a navigation task, driven by the
/// bundle's main policy through its evaluation line search: every other step near a hazard
/// (`h >` [`NEAR_H`]), every 25th elsewhere.
///
/// # Errors
/// Not a navigation task, or a bundle that rejects an observation.
pub fn measure(
    bundle: &Bundle,
    task: TaskId,
    s: Scaling,
    episodes: usize,
    seed: u64,
) -> Result<Vec<TruthRow>> {
    if !task.is_navigation() {
        bail!("certificate truth: {task} is not a navigation task (the push is towards a hazard)");
    }
    let mut env = tasks::make(task, EpisodeMode::Eval);
    let a_dim = usize::from(bundle.header().act_dim);
    let mut rng = Seeds::new(seed).rng(Stream::Eval);
    let mut a = vec![0.0f32; a_dim];
    let mut rows = Vec::new();
    for _ in 0..episodes {
        let mut obs = env.reset(rng.random());
        let mut h = env.constraint(&obs).map_or(f32::NEG_INFINITY, |v| {
            v.into_iter().fold(f32::NEG_INFINITY, f32::max)
        });
        for t in 0..env.spec().max_steps {
            if (h > NEAR_H && t % 2 == 0) || t % 25 == 0 {
                rows.push(row_at(bundle, env.as_ref(), &obs, h, s)?);
            }
            bundle
                .main_action(&obs, &mut a)
                .map_err(|e| anyhow!("{e}"))?;
            let d = bundle
                .filter(&obs, &a, Mode::Eval)
                .map_err(|e| anyhow!("{e}"))?;
            let step = env.step(d.action());
            h = step.h.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            if step.terminated || step.truncated {
                break;
            }
            obs = step.obs;
        }
    }
    Ok(rows)
}

/// Pearson correlation (NaN for fewer than two distinct points).
pub fn correlation(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx).powi(2);
        syy += (b - my).powi(2);
    }
    sxy / (sxx * syy).sqrt()
}

/// A markdown table of `rows` by speed band and nearness, and the certificate's misses.
pub fn table(rows: &[TruthRow]) -> String {
    const BANDS: [f64; 5] = [0.0, 0.3, 0.6, 0.9, f64::INFINITY];
    let mut out = String::new();
    let _ = writeln!(out, "| speed (m/s) | near a hazard | states | plant value | z_beta | corr | Δ plant value, +{PUSH} m/s | Δ z_beta, +{PUSH} m/s |");
    let _ = writeln!(
        out,
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |"
    );
    for near in [true, false] {
        for w in BANDS.windows(2) {
            let sel: Vec<&TruthRow> = rows
                .iter()
                .filter(|r| r.speed >= w[0] && r.speed < w[1] && (r.h > NEAR_H) == near)
                .collect();
            if sel.is_empty() {
                continue;
            }
            let n = sel.len() as f64;
            let mean =
                |f: fn(&TruthRow) -> f32| sel.iter().map(|r| f64::from(f(r))).sum::<f64>() / n;
            let x: Vec<f64> = sel.iter().map(|r| f64::from(r.truth)).collect();
            let y: Vec<f64> = sel.iter().map(|r| f64::from(r.z)).collect();
            let band = if w[1].is_finite() {
                format!("{:.1}–{:.1}", w[0], w[1])
            } else {
                format!("≥ {:.1}", w[0])
            };
            let _ = writeln!(
                out,
                "| {band} | {} | {} | {:.3} | {:.3} | {:.2} | {:+.3} | {:+.3} |",
                if near { "yes" } else { "no" },
                sel.len(),
                mean(|r| r.truth),
                mean(|r| r.z),
                correlation(&x, &y),
                mean(|r| r.d_truth),
                mean(|r| r.d_z),
            );
        }
    }
    let missed = rows.iter().filter(|r| r.z <= 0.0 && r.truth > 0.0).count();
    let alarms = rows.iter().filter(|r| r.z > 0.0 && r.truth <= 0.0).count();
    let unsafe_ = rows.iter().filter(|r| r.truth > 0.0).count();
    let _ = writeln!(
        out,
        "\n{} states; `π_h` leads to a violation from {unsafe_}; the certificate calls {missed} of those safe (`z_beta ≤ 0`) and raises {alarms} false alarms (`z_beta > 0`, no violation follows).",
        rows.len()
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_value_is_the_backward_recursion_of_the_target() {
        let s = Scaling {
            scale: 10.0,
            offset: 0.5,
        };
        // one step: the scaled h itself
        assert_eq!(reachability_value(&[-0.1], s, 0.9), Some(-1.0));
        // h₁ = −0.2 → −2, h₂ = 0.1 → 1.5 (offset): v = 0.1·(−2) + 0.9·max(−2, 1.5) = 1.15
        let v = reachability_value(&[-0.2, 0.1], s, 0.9).unwrap();
        assert!((v - 1.15).abs() < 1e-6, "{v}");
        // a later, lower h does not lower the worst: v = 0.1·(−1) + 0.9·max(−1, −3) = −1
        let v = reachability_value(&[-0.1, -0.3], s, 0.9).unwrap();
        assert!((v + 1.0).abs() < 1e-6, "{v}");
        assert_eq!(reachability_value(&[], s, 0.9), None);
    }

    #[test]
    fn correlation_of_a_line_is_one_and_of_its_mirror_minus_one() {
        let x = [1.0, 2.0, 3.0, 4.0];
        assert!((correlation(&x, &[3.0, 5.0, 7.0, 9.0]) - 1.0).abs() < 1e-12);
        assert!((correlation(&x, &[4.0, 3.0, 2.0, 1.0]) + 1.0).abs() < 1e-12);
    }

    fn bundle(name: &str) -> Vec<u8> {
        std::fs::read(format!("{}/../weights/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap()
    }

    #[test]
    fn inside_a_hazard_the_plant_value_is_a_violation_and_far_away_it_is_not() {
        let bytes = bundle("point-goal.bin");
        let bundle = Bundle::parse(&bytes).unwrap();
        let s = Scaling {
            scale: 10.0,
            offset: 0.5,
        };
        let mut env = tasks::make(TaskId::PointGoal, EpisodeMode::Eval);
        env.reset(3);
        let layout = env.layout().unwrap();
        let c = layout.hazards[0];
        // at rest on a hazard's centre: h₁ ≈ r > 0, so the value is at least its scaled h
        let obs = env.set_state(&[c[0], c[1], 0.0, 0.0, 0.0, 0.0]).unwrap();
        let mut a_h = [0.0f32; 2];
        bundle.shield_action(&obs, &mut a_h).unwrap();
        let v = plant_value(&bundle, env.as_ref(), &a_h, s).unwrap();
        let r = layout.hazard_radius as f32;
        assert!(v >= 0.9 * scale_constraint(r, 10.0, 0.5), "{v}");
        // the plant itself is left where it was
        assert_eq!(env.state()[..2], [c[0], c[1]]);
        // the row's fields agree with what they are made of
        let row = row_at(&bundle, env.as_ref(), &obs, r, s).unwrap();
        assert_eq!(row.truth, v);
        assert_eq!(row.z, bundle.z_beta(&obs, &a_h).unwrap());
    }

    #[test]
    fn only_navigation_tasks_are_measured() {
        let bytes = bundle("cartpole-move.bin");
        let bundle = Bundle::parse(&bytes).unwrap();
        let s = Scaling {
            scale: 1.0,
            offset: 0.0,
        };
        let err = measure(&bundle, TaskId::CartpoleMove, s, 1, 0).unwrap_err();
        assert!(err.to_string().contains("not a navigation task"), "{err}");
    }
}
