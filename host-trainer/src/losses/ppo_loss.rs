//! PPO's clipped surrogate (Schulman et al. 2017, "Proximal Policy Optimization Algorithms",
//! eq. 7), to be minimised: `L = −mean_t min(ρ_t·Â_t, clip(ρ_t, 1 − ε, 1 + ε)·Â_t)`,
//! `ρ_t = exp(log π(a_t|s_t) − log π_old(a_t|s_t))`. PPO-Lagrangian (Ray et al. 2019, "Benchmarking
//! Safe Exploration in Deep Reinforcement Learning", section 5) feeds it the penalised advantage
//! `(Â_r − λ·Â_c)/(1 + λ)`.

/// The penalised advantage of PPO-Lagrangian.
pub fn lagrangian_advantage(adv_reward: f32, adv_cost: f32, lambda: f32) -> f32 {
    (adv_reward - lambda * adv_cost) / (1.0 + lambda)
}

/// The clipped surrogate of a batch and `∂L/∂log π(a_t|s_t)` per sample.
pub fn ppo_clip_loss(
    log_prob: &[f32],
    log_prob_old: &[f32],
    adv: &[f32],
    clip: f32,
) -> (f64, Vec<f32>) {
    let n = adv.len();
    let inv_n = 1.0 / n as f32;
    let mut total = 0.0f64;
    let mut d = Vec::with_capacity(n);
    for t in 0..n {
        let ratio = (log_prob[t] - log_prob_old[t]).exp();
        let unclipped = ratio * adv[t];
        let clipped = ratio.clamp(1.0 - clip, 1.0 + clip) * adv[t];
        // the minimum's gradient flows only through the unclipped branch when it is the smaller
        if unclipped <= clipped {
            total -= f64::from(unclipped);
            d.push(-adv[t] * ratio * inv_n);
        } else {
            total -= f64::from(clipped);
            d.push(0.0);
        }
    }
    (total / n as f64, d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::losses::central_difference;

    #[test]
    fn clipped_surrogate_on_hand_examples_and_against_finite_differences() {
        // ρ = 1: L = −mean(A) = −(2 − 1)/2
        let (l, d) = ppo_clip_loss(&[0.0, 0.0], &[0.0, 0.0], &[2.0, -1.0], 0.2);
        assert_eq!(l, -0.5);
        assert_eq!(d, vec![-1.0, 0.5]);
        // ρ = e^0.5 > 1.2 with A > 0: clipped, no gradient; with A < 0 the unclipped wins
        let (_, d) = ppo_clip_loss(&[0.5, 0.5], &[0.0, 0.0], &[1.0, -1.0], 0.2);
        assert_eq!(d[0], 0.0);
        assert!(d[1] > 0.0);
        let (lp_old, adv) = ([0.1f32, -0.3, 0.0], [1.5f32, -0.5, 0.7]);
        let x = [0.15f64, -0.28, -0.05]; // inside the clip range, so the loss is smooth there
        let f = |x: &[f64]| {
            let lp: Vec<f32> = x.iter().map(|&v| v as f32).collect();
            ppo_clip_loss(&lp, &lp_old, &adv, 0.2).0
        };
        let lp: Vec<f32> = x.iter().map(|&v| v as f32).collect();
        let (_, d) = ppo_clip_loss(&lp, &lp_old, &adv, 0.2);
        for (i, &di) in d.iter().enumerate() {
            let fd = central_difference(f, &x, i, 1e-3);
            assert!(
                (fd - f64::from(di)).abs() < 1e-3,
                "sample {i}: {fd} vs {di}"
            );
        }
        assert_eq!(lagrangian_advantage(1.0, 2.0, 1.0), -0.5);
    }
}
