//! The state-wise multiplier λ(s) (the authors' code (host-trainer/README-trainer.md), "Multiplier λ(s)").
//!
//! Input `[s, Z_h]` with `Z_h = Z_β(s, π_h(s))`; 2 × hidden tanh; one linear output `o`, bounded by
//! `λ = (ub/2)·(1 + tanh(2·o/ub)) ∈ (0, ub)`, `ub = λ_max`.
//!
//! Its two-part loss is `crate::losses::multiplier_loss` (re-exported here).

pub use crate::losses::multiplier_loss::{multiplier_loss_element, MultiplierLossConfig};
use crate::nn::{Activation, Matrix, Mlp, MlpCache, MlpGrads};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Bounded output `λ = (ub/2)·(1 + tanh(2·o/ub))` and `∂λ/∂o = 1 − tanh²(2·o/ub)`.
pub fn bounded_lambda(o: f32, ub: f32) -> (f32, f32) {
    let t = (2.0 * o / ub).tanh();
    (0.5 * ub * (1.0 + t), 1.0 - t * t)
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
        let (loss, d_lambda) =
            crate::losses::multiplier_loss::multiplier_loss(&cache.lambda, z_shield, z_pi, cfg);
        cache.d_out.resize(n, 1);
        for (b, (&dl, &dl_do)) in d_lambda.iter().zip(&cache.d_lambda_d_o).enumerate() {
            cache.d_out.set(b, 0, dl * dl_do / n as f32);
        }
        self.net.backward(&mut cache.net, &cache.d_out, grads);
        loss as f32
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
