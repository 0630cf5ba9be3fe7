//! SMBPO's target at an unsafe transition (Thomas et al. 2021, "Safe Reinforcement Learning by
//! Imagining the Near Future", section 4): an unsafe state is absorbing with reward `−C` for
//! ever, so its Q target is `−C/(1 − γ)`, with `C = (r_max − r_min)/γ^H − r_max` from the reward
//! range seen so far and the model horizon `H` (their Lemma: any safe `H`-step future then
//! returns more than any unsafe one; the authors' `update_r_bounds`, `violation_value`).

/// The penalty `C = (r_max − r_min)/γ^H − r_max`, never below 0.
pub fn violation_penalty(r_min: f32, r_max: f32, gamma: f32, horizon: usize) -> f32 {
    ((r_max - r_min) / gamma.powi(horizon as i32) - r_max).max(0.0)
}

/// Replace the soft target `y[b]` by `−C/(1 − γ)` where sample `b`'s next state violates
/// (`h_next`: `batch × rows`, any row > 0).
pub fn absorb_violations(y: &mut [f32], h_next: &[f32], rows: usize, penalty: f32, gamma: f32) {
    let value = -penalty / (1.0 - gamma);
    for (b, y) in y.iter_mut().enumerate() {
        if h_next[b * rows..(b + 1) * rows].iter().any(|&h| h > 0.0) {
            *y = value;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn penalty_and_absorbing_target_on_hand_examples() {
        // r in [0, 1], γ = 0.5, H = 2: C = 1/0.25 − 1 = 3; target −3/0.5 = −6
        assert_eq!(violation_penalty(0.0, 1.0, 0.5, 2), 3.0);
        // a constant reward needs no penalty beyond it: C = −r_max → clipped at 0
        assert_eq!(violation_penalty(1.0, 1.0, 0.5, 2), 0.0);
        let mut y = vec![1.0, 2.0];
        absorb_violations(&mut y, &[-1.0, 0.2, -1.0, -0.5], 2, 3.0, 0.5);
        assert_eq!(y, vec![-6.0, 2.0]);
    }
}
