//! The soft Bellman target of the twin Q critics (SAC: Haarnoja et al. 2018, "Soft
//! Actor-Critic Algorithms and Applications", eq. 3, with the minimum of two target critics of
//! Fujimoto et al. 2018): `y = r + γ·(1 − d)·(min_k Q'_k(s', a') − α·log π(a'|s'))`,
//! `a' ~ π(s')`. The reward is the one the critics learn (`TrainConfig::training_reward`, and for
//! SMBPO its penalised version).

/// One element of the soft target.
pub fn soft_q_target_element(
    reward: f32,
    terminal: f32,
    q1_next: f32,
    q2_next: f32,
    log_prob_next: f32,
    alpha: f32,
    gamma: f32,
) -> f32 {
    let soft = q1_next.min(q2_next) - alpha * log_prob_next;
    reward + gamma * (1.0 - terminal) * soft
}

/// The soft target of a batch: `reward`, `terminal` (1.0 or 0.0), both target critics' values
/// at `(s', a')` and `log π(a'|s')`, one entry per sample.
pub fn soft_q_target(
    reward: &[f32],
    terminal: &[f32],
    q1_next: &[f32],
    q2_next: &[f32],
    log_prob_next: &[f32],
    alpha: f32,
    gamma: f32,
) -> Vec<f32> {
    (0..reward.len())
        .map(|b| {
            soft_q_target_element(
                reward[b],
                terminal[b],
                q1_next[b],
                q2_next[b],
                log_prob_next[b],
                alpha,
                gamma,
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn soft_target_on_hand_examples() {
        // y = 1 + 0.9·(min(2, 3) − 0.5·(−1)) = 1 + 0.9·2.5 = 3.25
        assert_eq!(
            soft_q_target_element(1.0, 0.0, 2.0, 3.0, -1.0, 0.5, 0.9),
            3.25
        );
        // a terminal next state keeps the reward only
        assert_eq!(
            soft_q_target_element(1.0, 1.0, 2.0, 3.0, -1.0, 0.5, 0.9),
            1.0
        );
        // the smaller critic wins, whichever it is
        assert_eq!(
            soft_q_target(
                &[0.0, 0.0],
                &[0.0; 2],
                &[4.0, 1.0],
                &[1.0, 4.0],
                &[0.0; 2],
                1.0,
                0.5
            ),
            vec![0.5, 0.5]
        );
    }
}
