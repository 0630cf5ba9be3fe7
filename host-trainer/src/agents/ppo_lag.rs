//! PPO-Lagrangian (Ray et al. 2019, "Benchmarking Safe Exploration in Deep Reinforcement
//! Learning", section 5): PPO's clipped surrogate (Schulman et al. 2017, eq. 7) on the
//! penalised advantage `(Â_r − λ·Â_c)/(1 + λ)` (`crate::losses::ppo_loss`), GAE advantages of
//! reward and cost (`crate::losses::gae`), and one scalar λ = softplus(ρ) ascending on the
//! batch's mean discounted cost-to-go minus `cost_limit` (the same units as SAC-Lagrangian's
//! `Q_c`; Ray et al. use the episode cost). Model-free and on-policy: one update at the end of
//! every training episode on its steps (`on_policy`), `ppo_epochs` passes of `ppo_minibatch`
//! minibatches. No entropy bonus (the squashed Gaussian's log σ is bounded instead).

use crate::agents::on_policy::{OnPolicy, OnPolicyStats};
use crate::agents::DrpoAgent;
use crate::config::TrainConfig;
use crate::losses::ppo_loss::{lagrangian_advantage, ppo_clip_loss};
use crate::seeds::Rng;

/// `host-trainer algos`' line.
pub const SUMMARY: &str =
    "PPO-Lagrangian (Ray et al. 2019): on-policy PPO on the penalised advantage, GAE of reward and cost, one scalar Lagrange multiplier";

/// PPO-Lagrangian's settings: model-free, no constraint critic of the off-policy agent, no
/// shield; the on-policy loop.
pub fn configure(cfg: &mut TrainConfig) {
    cfg.model_based = false;
    cfg.certificate = false;
    cfg.shield = false;
    cfg.on_policy = true;
}

/// The update on the collected trajectory (emptied afterwards).
pub fn update(
    on: &mut OnPolicy,
    agent: &mut DrpoAgent,
    cfg: &TrainConfig,
    rng: &mut Rng,
) -> OnPolicyStats {
    if on.steps.is_empty() {
        return OnPolicyStats {
            lambda: f64::from(on.lambda()),
            ..Default::default()
        };
    }
    let (adv_r, ret_r, adv_c, ret_c) = on.advantages(cfg);
    let lambda = on.lambda();
    let mut adv: Vec<f32> = adv_r
        .iter()
        .zip(&adv_c)
        .map(|(&r, &c)| lagrangian_advantage(r, c, lambda))
        .collect();
    normalise(&mut adv);
    let lp_old: Vec<f32> = on.steps.iter().map(|s| s.log_prob).collect();
    let (mut p, mut v, mut k) = (0.0, 0.0, 0usize);
    for _ in 0..cfg.ppo_epochs {
        for idx in on.minibatches(cfg.ppo_minibatch, rng) {
            let (a, o): (Vec<f32>, Vec<f32>) = idx.iter().map(|&i| (adv[i], lp_old[i])).unzip();
            p += on.policy_step(agent, cfg, &idx, &|lp| {
                ppo_clip_loss(lp, &o, &a, cfg.ppo_clip)
            });
            v += on.value_step(cfg, &idx, (&ret_r, &ret_c));
            k += 1;
        }
    }
    let cost = ret_c.iter().map(|&c| f64::from(c)).sum::<f64>() / ret_c.len() as f64;
    let m = on.multiplier_step(cost as f32, cfg.cost_limit);
    on.steps.clear();
    let k = k.max(1) as f64;
    OnPolicyStats {
        policy_loss: p / k,
        value_loss: v / k,
        multiplier_loss: m,
        lambda: f64::from(on.lambda()),
    }
}

/// Zero mean, unit standard deviation (PPO's advantage normalisation; unchanged when constant).
pub fn normalise(x: &mut [f32]) {
    let n = x.len() as f64;
    let mean = x.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    let var = x
        .iter()
        .map(|&v| (f64::from(v) - mean).powi(2))
        .sum::<f64>()
        / n;
    let sd = var.sqrt().max(1e-8);
    for v in x {
        *v = ((f64::from(*v) - mean) / sd) as f32;
    }
}
