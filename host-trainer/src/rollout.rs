//! Model rollouts into the virtual buffer and the data the model is fitted on
//! (`shared/reference/drpo.md`, "Schedule", step 2).
//!
//! The ensemble predicts `[Δs, r]`, plus `h(s')` when the task's constraint is not known to the
//! agent (navigation). Rollouts start from `rollout_starts` real states, step the stochastic main
//! policy for `rollout_horizon` steps through a random elite per predicted row (the ensemble
//! draws it from our RNG), and stop a branch at its first violation (the transition is stored as
//! terminal, as a real training episode would end there).

use crate::agents::DrpoAgent;
use crate::buffer::ReplayBuffer;
use crate::model::{Ensemble, Prediction};
use crate::nn::Matrix;
use crate::seeds::Rng;
use rand::Rng as _;
use tasks::Task;

/// Inputs `[s, a]` and targets `[s' − s, r (, h)]` of every real transition, for a refit.
#[allow(clippy::needless_range_loop)] // indexes several parallel arrays
pub fn model_data(
    real: &ReplayBuffer,
    act_dim: usize,
    rows: usize,
    learn_h: bool,
) -> (Matrix, Matrix) {
    let b = real.all();
    let o = real.obs_dim();
    let out_dim = o + 1 + if learn_h { rows } else { 0 };
    let mut x = Matrix::zeros(b.n, o + act_dim);
    let mut y = Matrix::zeros(b.n, out_dim);
    for i in 0..b.n {
        let xr = x.row_mut(i);
        xr[..o].copy_from_slice(&b.obs[i * o..(i + 1) * o]);
        xr[o..].copy_from_slice(&b.act[i * act_dim..(i + 1) * act_dim]);
        let yr = y.row_mut(i);
        for j in 0..o {
            yr[j] = b.next_obs[i * o + j] - b.obs[i * o + j];
        }
        yr[o] = b.reward[i];
        if learn_h {
            yr[o + 1..].copy_from_slice(&b.h[i * rows..(i + 1) * rows]);
        }
    }
    (x, y)
}

/// Counters of one rollout call.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RolloutStats {
    /// Transitions added to the virtual buffer.
    pub transitions: usize,
    /// Branches stopped at a violation.
    pub violations: usize,
}

/// Run `starts × horizon` model rollouts from real states into `virt`.
///
/// `task` supplies the known constraint `h(obs)` when the task has one; otherwise `h` is read
/// from the model's prediction.
#[allow(clippy::too_many_arguments)]
#[allow(clippy::needless_range_loop)] // indexes several parallel arrays
pub fn model_rollout(
    agent: &DrpoAgent,
    model: &mut Ensemble,
    task: &dyn Task,
    real: &ReplayBuffer,
    virt: &mut ReplayBuffer,
    starts: usize,
    horizon: usize,
    rng: &mut Rng,
) -> RolloutStats {
    let mut stats = RolloutStats::default();
    if real.is_empty() || starts == 0 {
        return stats;
    }
    let o = real.obs_dim();
    let rows = agent.rows();
    let learn_h = !task.spec().constraint_known;
    let mut obs: Vec<Vec<f32>> = (0..starts)
        .map(|_| real.obs_at(rng.random_range(0..real.len())).to_vec())
        .collect();
    let mut pred = Prediction::default();
    for _ in 0..horizon {
        if obs.is_empty() {
            break;
        }
        let n = obs.len();
        let s = Matrix::from_rows(&obs);
        let a = agent.rollout_actions(&s, rng);
        let mut x = Matrix::default();
        x.hcat_into(&s, &a);
        model.predict(&x, rng, &mut pred);
        let mut next_branches = Vec::with_capacity(n);
        for b in 0..n {
            let p = pred.sample.row(b);
            let next: Vec<f32> = (0..o).map(|j| obs[b][j] + p[j]).collect();
            let reward = p[o];
            let h: Vec<f32> = if learn_h {
                p[o + 1..o + 1 + rows].to_vec()
            } else {
                task.constraint(&next).unwrap_or_else(|| vec![0.0; rows])
            };
            let violated = h.iter().any(|&v| v > 0.0);
            if !next.iter().all(|v| v.is_finite()) || !reward.is_finite() {
                continue; // a diverged prediction is dropped, never stored
            }
            virt.push(&obs[b], a.row(b), reward, &h, &next, violated);
            stats.transitions += 1;
            if violated {
                stats.violations += 1;
            } else {
                next_branches.push(next);
            }
        }
        obs = next_branches;
    }
    stats
}
