//! Multiplier losses: DRPO's state-wise λ(s) (the paper's eq. 19 ascended in λ, in the authors'
//! two-part form) and the scalar Lagrange multiplier of SAC-Lagrangian and PPO-Lagrangian.
//!
//! State-wise (DRPO, and RAC with `Z_h` its own policy's certificate), per sample:
//! - feasible (`Z_h ≤ threshold`): dual ascent `−½·λ·sg(clamp(Z_π − threshold, lb, ub))`: λ grows
//!   where the main policy's certificate is above the threshold and shrinks where it is below;
//! - infeasible (`Z_h > threshold`, not even the shield can keep s safe): regress λ to `λ_max − 1`.

use serde::{Deserialize, Serialize};

/// Settings of the state-wise multiplier loss.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MultiplierLossConfig {
    /// λ_max.
    pub lambda_max: f32,
    /// Lower clamp of `Z_β(s, a∼π)` in the ascent term.
    pub clamp_low: f32,
    /// Upper clamp of `Z_β(s, a∼π)` in the ascent term.
    pub clamp_high: f32,
    /// The constraint `Z_β ≤ threshold` λ enforces (paper 0): the feasibility mask is
    /// `Z_h ≤ threshold` and the ascent is on `Z_π − threshold`.
    pub threshold: f32,
}

/// Per-sample state-wise multiplier loss and `∂L/∂λ` (before the 1/n batch mean).
pub fn multiplier_loss_element(
    lambda: f32,
    z_shield: f32,
    z_pi: f32,
    cfg: &MultiplierLossConfig,
) -> (f32, f32) {
    if z_shield <= cfg.threshold {
        // feasible: ascent on λ·(Z_π − threshold) (sg: Z_π is a constant here)
        let z = (z_pi - cfg.threshold).clamp(cfg.clamp_low, cfg.clamp_high);
        (-0.5 * lambda * z, -0.5 * z)
    } else {
        // infeasible: λ → λ_max − 1
        let e = lambda - (cfg.lambda_max - 1.0);
        (e * e, 2.0 * e)
    }
}

/// The state-wise loss over a batch: the mean, and per sample `∂ℓ_b/∂λ_b` WITHOUT the `1/n`
/// (the network applies it after `∂λ/∂o`, the order its gradients were always computed in).
pub fn multiplier_loss(
    lambda: &[f32],
    z_shield: &[f32],
    z_pi: &[f32],
    cfg: &MultiplierLossConfig,
) -> (f64, Vec<f32>) {
    let n = lambda.len();
    let mut total = 0.0f64;
    let mut d = Vec::with_capacity(n);
    for b in 0..n {
        let (l, dl) = multiplier_loss_element(lambda[b], z_shield[b], z_pi[b], cfg);
        total += f64::from(l);
        d.push(dl);
    }
    (total / n as f64, d)
}

/// The scalar Lagrange multiplier's loss (SAC-Lagrangian, Ha et al. 2020, eq. 9; PPO-Lagrangian,
/// Ray et al. 2019), ascent on the constraint's violation: `L(λ) = −λ·sg(J_c − d)`, `J_c` the
/// batch's (or episode's) expected cost and `d` the cost limit. λ = softplus(ρ) keeps it ≥ 0;
/// returns the value and `∂L/∂ρ`.
pub fn lagrange_loss(rho: f32, cost: f32, limit: f32) -> (f32, f32) {
    let lambda = crate::nn::softplus(rho);
    let gap = cost - limit;
    (-lambda * gap, -gap * crate::nn::sigmoid(rho))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::losses::central_difference;

    fn paper() -> MultiplierLossConfig {
        MultiplierLossConfig {
            lambda_max: 50.0,
            clamp_low: -5.0,
            clamp_high: 100.0,
            threshold: 0.0,
        }
    }

    #[test]
    fn loss_parts_on_hand_examples() {
        let cfg = paper();
        // feasible, π violates (Z_π = 2): loss −λ, gradient −1 → λ increases under descent
        assert_eq!(multiplier_loss_element(2.0, -1.0, 2.0, &cfg), (-2.0, -1.0));
        // feasible, π very safe (Z_π = −40 clamped to −5): gradient +2.5 → λ decreases
        assert_eq!(multiplier_loss_element(2.0, 0.0, -40.0, &cfg), (5.0, 2.5));
        // infeasible: (λ − 49)²
        assert_eq!(multiplier_loss_element(45.0, 0.1, -3.0, &cfg), (16.0, -8.0));
        // constraint Z ≤ −5 (the switch's margin): Z_h = −6 is feasible and Z_π = −3 violates
        // it by 2, so λ grows (gradient −1) where the paper's Z ≤ 0 would shrink it (+1.5)
        let margin = MultiplierLossConfig {
            threshold: -5.0,
            ..cfg
        };
        assert_eq!(
            multiplier_loss_element(2.0, -6.0, -3.0, &margin),
            (-2.0, -1.0)
        );
        assert_eq!(multiplier_loss_element(2.0, -6.0, -3.0, &cfg), (3.0, 1.5));
        // Z_h = −4 is infeasible under the margin: regress to λ_max − 1
        assert_eq!(
            multiplier_loss_element(45.0, -4.0, -3.0, &margin),
            (16.0, -8.0)
        );
    }

    #[test]
    fn batch_gradient_matches_finite_differences_in_lambda() {
        let cfg = paper();
        let (z_h, z_pi) = ([-0.5f32, 0.3, -2.0, 1.0], [1.0f32, -1.0, -8.0, 2.0]);
        let lam = [3.0f64, 40.0, 1.5, 10.0];
        let f = |x: &[f64]| {
            let l: Vec<f32> = x.iter().map(|&v| v as f32).collect();
            multiplier_loss(&l, &z_h, &z_pi, &cfg).0
        };
        let l32: Vec<f32> = lam.iter().map(|&v| v as f32).collect();
        let (_, d) = multiplier_loss(&l32, &z_h, &z_pi, &cfg);
        for (i, &di) in d.iter().enumerate() {
            let fd = central_difference(f, &lam, i, 1e-2);
            // the batch mean's derivative is the per-sample one over n
            assert!(
                (fd - f64::from(di) / 4.0).abs() < 1e-3 * (1.0 + fd.abs()),
                "sample {i}: {fd} vs {di}"
            );
        }
    }

    #[test]
    fn lagrange_loss_ascends_on_violation_and_matches_finite_differences() {
        // cost above the limit: ∂L/∂ρ < 0, so descent raises λ; below: λ falls
        assert!(lagrange_loss(0.0, 3.0, 1.0).1 < 0.0);
        assert!(lagrange_loss(0.0, 0.5, 1.0).1 > 0.0);
        // ρ = 0: λ = ln 2, value −ln 2·2
        let (v, _) = lagrange_loss(0.0, 3.0, 1.0);
        assert!((v + 2.0 * std::f32::consts::LN_2).abs() < 1e-6);
        for rho in [-2.0, 0.3, 4.0] {
            let f = |x: &[f64]| f64::from(lagrange_loss(x[0] as f32, 3.0, 1.0).0);
            let fd = central_difference(f, &[rho], 0, 1e-3);
            let an = f64::from(lagrange_loss(rho as f32, 3.0, 1.0).1);
            assert!((fd - an).abs() < 1e-3, "ρ {rho}: {fd} vs {an}");
        }
    }
}
