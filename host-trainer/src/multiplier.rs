//! The state-wise multiplier λ(s) (the authors' code (host-trainer/README-trainer.md), "Multiplier λ(s)").
//!
//! Input `[s, Z_h]` with `Z_h = Z_β(s, π_h(s))`; 2 × hidden tanh; one linear output `o`, bounded by
//! `λ = (ub/2)·(1 + tanh(2·o/ub)) ∈ (0, ub)`, `ub = λ_max`.
//!
//! Loss over a batch (mean over samples, each contributing one of two parts):
//! - feasible (`Z_h ≤ 0`): dual ascent `−½·λ·sg(clamp(Z_β(s, a∼π), lb, ub_z))`: λ grows where
//!   the main policy's certificate is positive and shrinks where it is negative;
//! - infeasible (`Z_h > 0`, not even the shield can keep s safe): regress λ to `λ_max − 1`.

use crate::nn::{Activation, Matrix, Mlp, MlpCache, MlpGrads};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Bounded output `λ = (ub/2)·(1 + tanh(2·o/ub))` and `∂λ/∂o = 1 − tanh²(2·o/ub)`.
pub fn bounded_lambda(o: f32, ub: f32) -> (f32, f32) {
    let t = (2.0 * o / ub).tanh();
    (0.5 * ub * (1.0 + t), 1.0 - t * t)
}

/// Settings of the multiplier loss.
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

/// Per-sample multiplier loss and `∂L/∂λ` (before the 1/n batch mean).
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

/// The multiplier network.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Multiplier {
    /// `[s, Z_h]` → hidden tanh → hidden tanh → 1.
    pub net: Mlp,
    /// λ_max (the output bound).
    pub lambda_max: f32,
}

/// Forward results of one multiplier use.
#[derive(Clone, Debug, Default)]
pub struct MultiplierCache {
    net: MlpCache,
    input: Matrix,
    /// λ per sample.
    pub lambda: Vec<f32>,
    d_lambda_d_o: Vec<f32>,
    d_out: Matrix,
}

impl Multiplier {
    /// A fresh multiplier for observations of width `obs_dim`.
    pub fn new<R: Rng + ?Sized>(
        obs_dim: usize,
        hidden: usize,
        lambda_max: f32,
        rng: &mut R,
    ) -> Multiplier {
        Multiplier {
            net: Mlp::new(
                &[obs_dim + 1, hidden, hidden, 1],
                Activation::Tanh,
                Activation::Identity,
                rng,
            ),
            lambda_max,
        }
    }

    /// λ(s) for a batch of observations and their `Z_h`.
    #[allow(clippy::needless_range_loop)] // indexes several parallel arrays
    pub fn forward(&self, obs: &Matrix, z_shield: &[f32], cache: &mut MultiplierCache) {
        let (n, d) = obs.shape();
        cache.input.resize(n, d + 1);
        for b in 0..n {
            let row = cache.input.row_mut(b);
            row[..d].copy_from_slice(obs.row(b));
            row[d] = z_shield[b];
        }
        let out = self.net.forward(&cache.input, &mut cache.net);
        cache.lambda.clear();
        cache.d_lambda_d_o.clear();
        for b in 0..n {
            let (l, d) = bounded_lambda(out.get(b, 0), self.lambda_max);
            cache.lambda.push(l);
            cache.d_lambda_d_o.push(d);
        }
    }

    /// The batch-mean loss; accumulates parameter gradients into `grads`.
    pub fn loss_backward(
        &self,
        cache: &mut MultiplierCache,
        z_shield: &[f32],
        z_pi: &[f32],
        cfg: &MultiplierLossConfig,
        grads: &mut MlpGrads,
    ) -> f32 {
        let n = cache.lambda.len();
        cache.d_out.resize(n, 1);
        let mut total = 0.0f64;
        for b in 0..n {
            let (l, dl) = multiplier_loss_element(cache.lambda[b], z_shield[b], z_pi[b], cfg);
            total += f64::from(l);
            cache.d_out.set(b, 0, dl * cache.d_lambda_d_o[b] / n as f32);
        }
        self.net.backward(&mut cache.net, &cache.d_out, grads);
        (total / n as f64) as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn output_stays_in_zero_to_lambda_max() {
        for o in [-1e6f32, -100.0, -1.0, 0.0, 1.0, 100.0, 1e6] {
            let (l, d) = bounded_lambda(o, 50.0);
            assert!((0.0..=50.0).contains(&l), "{o} -> {l}");
            assert!((0.0..=1.0).contains(&d));
        }
        assert_eq!(bounded_lambda(0.0, 50.0).0, 25.0);
        // near-unit slope around 0, so λ moves like o there
        assert_eq!(bounded_lambda(0.0, 50.0).1, 1.0);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let m = Multiplier::new(3, 16, 50.0, &mut rng);
        let obs = Matrix::from_vec(3, 3, vec![1e3, -1e3, 0.0, 0.0, 0.0, 0.0, -5.0, 5.0, 1.0]);
        let mut c = MultiplierCache::default();
        m.forward(&obs, &[1e4, -1e4, 0.0], &mut c);
        assert!(c.lambda.iter().all(|l| (0.0..=50.0).contains(l)));
    }

    #[test]
    fn loss_parts_on_hand_examples() {
        let cfg = MultiplierLossConfig {
            lambda_max: 50.0,
            clamp_low: -5.0,
            clamp_high: 100.0,
            threshold: 0.0,
        };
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
    fn parameter_gradients_match_finite_differences() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let m = Multiplier::new(2, 8, 50.0, &mut rng);
        let cfg = MultiplierLossConfig {
            lambda_max: 50.0,
            clamp_low: -5.0,
            clamp_high: 100.0,
            threshold: 0.0,
        };
        let obs = Matrix::from_vec(4, 2, vec![0.1, 0.2, -0.3, 0.4, 0.5, -0.6, 0.0, 1.0]);
        let z_h = [-0.5f32, 0.3, -2.0, 1.0];
        let z_pi = [1.0f32, -1.0, -8.0, 2.0];
        let loss_of = |m: &Multiplier| {
            let mut c = MultiplierCache::default();
            m.forward(&obs, &z_h, &mut c);
            let mut g = m.net.zero_grads();
            f64::from(m.loss_backward(&mut c, &z_h, &z_pi, &cfg, &mut g))
        };
        let mut c = MultiplierCache::default();
        m.forward(&obs, &z_h, &mut c);
        let mut g = m.net.zero_grads();
        m.loss_backward(&mut c, &z_h, &z_pi, &cfg, &mut g);
        let grads: Vec<f32> = g.tensors().concat();
        let mut probe = m.clone();
        let n = grads.len();
        for k in (0..n).step_by(5) {
            let bump =
                |p: &mut Multiplier, delta: f32| crate::drc::bump_param(&mut p.net, k, delta);
            bump(&mut probe, 1e-2);
            let lp = loss_of(&probe);
            bump(&mut probe, -2e-2);
            let lm = loss_of(&probe);
            bump(&mut probe, 1e-2);
            let fd = (lp - lm) / 2e-2;
            assert!(
                (fd - f64::from(grads[k])).abs() < 1e-2 * (1.0 + fd.abs()),
                "param {k}: {fd} vs {}",
                grads[k]
            );
        }
    }
}
