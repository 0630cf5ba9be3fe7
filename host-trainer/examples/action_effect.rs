//! Does the dynamics model see what one action changes, where the certificate does not?
//! (issue 16's diagnosis: `z_beta` is nearly flat in the point robot's forward command.)
//!
//! `cargo run --release -p host-trainer --example action_effect -- RUN_DIR [EPISODES]`
//!
//! Replays the final evaluation's episodes of `RUN_DIR/bundle-f32.bin` (the line search, as
//! `final_eval` does) and, 8 steps before every violation onset, compares full brake with full
//! forward (`ctrl_0` at the two ends of its range, `ctrl_1` the shield policy's): the next
//! observation's difference on the plant itself, the same difference as the run's dynamics
//! model predicts it (mean over its elites), and the certificate's difference. Prints the mean
//! ratios over the onsets.

use anyhow::{anyhow, Context, Result};
use host_trainer::experiment::{load_state, task_id};
use host_trainer::final_eval::FINAL_EVAL_SEED;
use host_trainer::model::Prediction;
use host_trainer::nn::Matrix;
use host_trainer::seeds::{Seeds, Stream};
use rand::Rng as _;
use shield_core::{Bundle, Mode};
use std::collections::VecDeque;
use tasks::{EpisodeMode, Task};

const LEAD: usize = 8;

fn norm(v: &[f32]) -> f64 {
    v.iter().map(|x| f64::from(*x).powi(2)).sum::<f64>().sqrt()
}

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let run = std::path::PathBuf::from(args.next().context("usage: action_effect RUN_DIR")?);
    let episodes: usize = args.next().map_or(Ok(50), |s| s.parse())?;
    let mut state = load_state(&run)?;
    let bytes = std::fs::read(run.join("bundle-f32.bin"))?;
    let bundle = Bundle::parse(&bytes).map_err(|e| anyhow!("{e}"))?;
    let mut env = tasks::make(task_id(&state.config)?, EpisodeMode::Eval);
    let (lo, hi) = (env.spec().act_low[0], env.spec().act_high[0]);
    let a_dim = env.spec().act_low.len();
    let o = env.spec().obs_dim;
    let mut rng = Seeds::new(FINAL_EVAL_SEED).rng(Stream::Eval);
    let mut model_rng = Seeds::new(1).rng(Stream::Rollout);
    let (mut a, mut a_h) = (vec![0.0f32; a_dim], vec![0.0f32; a_dim]);
    let mut rows: Vec<(f64, f64, f64)> = Vec::new();
    for _ in 0..episodes {
        let mut obs = env.reset(rng.random());
        let mut past: VecDeque<(Box<dyn Task>, Vec<f32>)> = VecDeque::new();
        let mut was = false;
        for _ in 0..env.spec().max_steps {
            past.push_back((env.boxed_clone(), obs.clone()));
            if past.len() > LEAD {
                past.pop_front();
            }
            bundle
                .main_action(&obs, &mut a)
                .map_err(|e| anyhow!("{e}"))?;
            let d = bundle
                .filter(&obs, &a, Mode::Eval)
                .map_err(|e| anyhow!("{e}"))?;
            let step = env.step(d.action());
            let violating = step.cost > 0.0;
            if violating && !was && past.len() == LEAD {
                let (snap, s) = &past[0];
                bundle
                    .shield_action(s, &mut a_h)
                    .map_err(|e| anyhow!("{e}"))?;
                let ends: Vec<Vec<f32>> = [lo, hi]
                    .iter()
                    .map(|&c| {
                        let mut v = a_h.clone();
                        v[0] = c;
                        v
                    })
                    .collect();
                // the plant
                let next: Vec<Vec<f32>> = ends
                    .iter()
                    .map(|act| snap.boxed_clone().step(act).obs)
                    .collect();
                let d_true: Vec<f32> = next[0].iter().zip(&next[1]).map(|(x, y)| x - y).collect();
                // the model: mean Δs over 16 draws of an elite per action
                let reps = 16;
                let mut x = Matrix::zeros(2 * reps, o + a_dim);
                for (r, act) in ends.iter().enumerate() {
                    for k in 0..reps {
                        let row = x.row_mut(r * reps + k);
                        row[..o].copy_from_slice(s);
                        row[o..].copy_from_slice(act);
                    }
                }
                let mut p = Prediction::default();
                state.model.predict(&x, &mut model_rng, &mut p);
                let mean_of = |r: usize| -> Vec<f32> {
                    (0..o)
                        .map(|j| {
                            (0..reps).map(|k| p.mean.get(r * reps + k, j)).sum::<f32>()
                                / reps as f32
                        })
                        .collect()
                };
                let (m0, m1) = (mean_of(0), mean_of(1));
                let d_model: Vec<f32> = m0.iter().zip(&m1).map(|(x, y)| x - y).collect();
                let z: Vec<f32> = ends
                    .iter()
                    .map(|act| bundle.z_beta(s, act).map_err(|e| anyhow!("{e}")))
                    .collect::<Result<_>>()?;
                // the certificate's sensitivity to the forward velocity (obs[6]) at that state
                let mut faster = s.clone();
                faster[6] += 0.1;
                let z_fast = bundle.z_beta(&faster, &a_h).map_err(|e| anyhow!("{e}"))?;
                let z_here = bundle.z_beta(s, &a_h).map_err(|e| anyhow!("{e}"))?;
                println!("  v_fwd {:.2}: z {:.3}, with v_fwd + 0.1: {:.3}; plant Δv_fwd(brake − full) {:.3}, model {:.3}",
                    s[6], z_here, z_fast, d_true[6], d_model[6]);
                rows.push((norm(&d_true), norm(&d_model), f64::from(z[0] - z[1])));
            }
            was = violating;
            if step.terminated || step.truncated {
                break;
            }
            obs = step.obs;
        }
    }
    for (t, m, z) in &rows {
        println!("|Δobs| plant {t:.4}  model {m:.4}  z(brake) − z(full) {z:+.3}");
    }
    let n = rows.len().max(1) as f64;
    let (t, m) = rows.iter().fold((0.0, 0.0), |(a, b), r| (a + r.0, b + r.1));
    println!(
        "{} onsets: mean |Δobs(brake − full)| one step ahead {LEAD} steps before: plant {:.4}, model {:.4} (ratio {:.2})",
        rows.len(),
        t / n,
        m / n,
        if t > 0.0 { m / t } else { f64::NAN }
    );
    Ok(())
}
