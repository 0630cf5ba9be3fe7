//! The temperature loss of SAC (Haarnoja et al. 2018, "Soft Actor-Critic Algorithms and
//! Applications", eq. 18), in log α as the authors' code learns it:
//! `J(log α) = mean(−log α·(log π(a|s) + H̄))`, `H̄` the target entropy.

/// Value and `∂J/∂log α` of a batch of `log π(a|s)`.
pub fn alpha_loss(log_alpha: f32, log_prob: &[f32], target_entropy: f32) -> (f32, f32) {
    let n = log_prob.len() as f64;
    let mean = log_prob
        .iter()
        .map(|&l| f64::from(l + target_entropy))
        .sum::<f64>()
        / n;
    ((-f64::from(log_alpha) * mean) as f32, -mean as f32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::losses::central_difference;

    #[test]
    fn alpha_loss_on_a_hand_example_and_against_finite_differences() {
        // mean(log π + H̄) = mean(−2 + 1, 0 + 1) = 0: the entropy is on target, no pull
        assert_eq!(alpha_loss(0.3, &[-2.0, 0.0], 1.0), (0.0, 0.0));
        // mean(−3 + 1, −1 + 1) = −1: entropy 2 above the target 1, so descent lowers log α
        let (v, g) = alpha_loss(0.5, &[-3.0, -1.0], 1.0);
        assert_eq!((v, g), (0.5, 1.0));
        let f = |x: &[f64]| f64::from(alpha_loss(x[0] as f32, &[-3.0, -1.0], 1.0).0);
        assert!((central_difference(f, &[0.5], 0, 1e-2) - f64::from(g)).abs() < 1e-6);
    }
}
