//! SAC pieces shared by every SAC-based agent: the squashed-Gaussian policy and the twin Q
//! critics (Haarnoja et al. 2018; the authors' code (host-trainer/README-trainer.md), "Main policy π (SAC)").
//!
//! Policy: MLP obs → hidden ReLU × 2 → `[m, raw]` (2·act_dim); log σ = min + ½(max−min)(tanh(raw)+1)
//! ∈ [−6, 4]; `u = m + σ·ε`, `a = low + (tanh(u)+1)/2·(high−low)`. The first `act_dim` outputs are
//! the pre-tanh means: exactly what the bundle keeps (`export`).

use crate::nn::{standard_normal, Activation, Matrix, Mlp, MlpCache, MlpGrads};
use crate::seeds::Rng;
use serde::{Deserialize, Serialize};

const TANH_EPS: f32 = 1e-6;
const HALF_LOG_2PI: f32 = 0.918_938_5;

/// A squashed-Gaussian policy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SquashedGaussian {
    /// obs → hidden → hidden → 2·act_dim.
    pub net: Mlp,
    /// Action lower bounds.
    pub low: Vec<f32>,
    /// Action upper bounds.
    pub high: Vec<f32>,
    /// log σ lower bound.
    pub log_std_min: f32,
    /// log σ upper bound.
    pub log_std_max: f32,
}

/// One reparameterised sample of a batch and what its backward pass needs.
#[derive(Clone, Debug, Default)]
pub struct PolicySample {
    net: MlpCache,
    /// `n × act_dim` actions in the task's bounds.
    pub action: Matrix,
    /// `n` log-densities `log π(a|s)`.
    pub log_prob: Vec<f32>,
    eps: Vec<f32>,
    tanh_u: Vec<f32>,
    sigma: Vec<f32>,
    tanh_raw: Vec<f32>,
    d_out: Matrix,
}

impl SquashedGaussian {
    /// A fresh policy.
    pub fn new(
        obs_dim: usize,
        hidden: usize,
        low: &[f32],
        high: &[f32],
        log_std: (f32, f32),
        rng: &mut Rng,
    ) -> SquashedGaussian {
        SquashedGaussian {
            net: Mlp::new(
                &[obs_dim, hidden, hidden, 2 * low.len()],
                Activation::Relu,
                Activation::Identity,
                rng,
            ),
            low: low.to_vec(),
            high: high.to_vec(),
            log_std_min: log_std.0,
            log_std_max: log_std.1,
        }
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.low.len()
    }

    fn squash(&self, j: usize, t: f32) -> f32 {
        self.low[j] + 0.5 * (t + 1.0) * (self.high[j] - self.low[j])
    }

    /// Deterministic actions `low + (tanh(m)+1)/2·(high−low)` (evaluation; what the bundle computes).
    pub fn deterministic(&self, obs: &Matrix, cache: &mut MlpCache) -> Matrix {
        let out = self.net.forward(obs, cache);
        let a_dim = self.act_dim();
        let mut a = Matrix::zeros(obs.rows(), a_dim);
        for b in 0..obs.rows() {
            for j in 0..a_dim {
                a.set(b, j, self.squash(j, out.get(b, j).tanh()));
            }
        }
        a
    }

    /// A reparameterised sample per row of `obs` (ε drawn from `rng`, row-major order).
    pub fn sample(&self, obs: &Matrix, rng: &mut Rng, s: &mut PolicySample) {
        let n = obs.rows();
        let eps: Vec<f32> = (0..n * self.act_dim())
            .map(|_| standard_normal(rng))
            .collect();
        self.sample_with(obs, &eps, s);
    }

    /// A sample with given noise `eps` (`n × act_dim`); fills `s`.
    pub fn sample_with(&self, obs: &Matrix, eps: &[f32], s: &mut PolicySample) {
        let a_dim = self.act_dim();
        let n = obs.rows();
        let out = self.net.forward(obs, &mut s.net);
        s.action.resize(n, a_dim);
        s.log_prob.clear();
        s.eps.clear();
        s.eps.extend_from_slice(eps);
        s.tanh_u.clear();
        s.sigma.clear();
        s.tanh_raw.clear();
        let half = 0.5 * (self.log_std_max - self.log_std_min);
        for b in 0..n {
            let mut lp = 0.0;
            for j in 0..a_dim {
                let m = out.get(b, j);
                let tr = out.get(b, a_dim + j).tanh();
                let log_std = self.log_std_min + half * (tr + 1.0);
                let sigma = log_std.exp();
                let e = eps[b * a_dim + j];
                let t = (m + sigma * e).tanh();
                let range = 0.5 * (self.high[j] - self.low[j]);
                lp += -0.5 * e * e
                    - log_std
                    - HALF_LOG_2PI
                    - (1.0 - t * t + TANH_EPS).ln()
                    - range.ln();
                s.action.set(b, j, self.squash(j, t));
                s.tanh_u.push(t);
                s.sigma.push(sigma);
                s.tanh_raw.push(tr);
            }
            s.log_prob.push(lp);
        }
    }

    /// Backward of a loss through a sample: `d_action` (`n × act_dim`, ∂L/∂a) and `d_log_prob`
    /// (per sample ∂L/∂log π). Adds parameter gradients into `grads`.
    #[allow(clippy::needless_range_loop)] // indexes several parallel arrays
    pub fn backward(
        &self,
        s: &mut PolicySample,
        d_action: &Matrix,
        d_log_prob: &[f32],
        grads: &mut MlpGrads,
    ) {
        let a_dim = self.act_dim();
        let n = s.log_prob.len();
        let half = 0.5 * (self.log_std_max - self.log_std_min);
        s.d_out.resize(n, 2 * a_dim);
        for b in 0..n {
            for j in 0..a_dim {
                let k = b * a_dim + j;
                let t = s.tanh_u[k];
                let one_minus = 1.0 - t * t;
                // log π = … − log σ − log(1 − t² + eps): ∂/∂u of the tanh correction
                let d_lp_du = 2.0 * t * one_minus / (one_minus + TANH_EPS);
                let range = 0.5 * (self.high[j] - self.low[j]);
                let d_u = d_action.get(b, j) * range * one_minus + d_log_prob[b] * d_lp_du;
                // u = m + σ ε, σ = exp(log σ); log π has −log σ directly
                let d_log_std = d_u * s.sigma[k] * s.eps[k] - d_log_prob[b];
                let d_raw = d_log_std * half * (1.0 - s.tanh_raw[k] * s.tanh_raw[k]);
                s.d_out.set(b, j, d_u);
                s.d_out.set(b, a_dim + j, d_raw);
            }
        }
        self.net.backward(&mut s.net, &s.d_out, grads);
    }
}

/// One Q critic `[s, a] → hidden ReLU × 2 → 1`.
pub fn q_network(obs_dim: usize, act_dim: usize, hidden: usize, rng: &mut Rng) -> Mlp {
    Mlp::new(
        &[obs_dim + act_dim, hidden, hidden, 1],
        Activation::Relu,
        Activation::Identity,
        rng,
    )
}

/// `[s, a]` for a critic input.
pub fn critic_input(obs: &Matrix, act: &Matrix) -> Matrix {
    let mut x = Matrix::default();
    x.hcat_into(obs, act);
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::seeds::{Seeds, Stream};

    /// L = Σ_b (w·a_b + c·log π_b) for fixed noise, checked against central differences of the
    /// policy parameters: covers the squash, the log σ map and the tanh log-density correction.
    #[test]
    fn policy_backward_matches_finite_differences() {
        let mut rng = Seeds::new(5).rng(Stream::Init);
        let pi = SquashedGaussian::new(3, 8, &[-1.0, -2.0], &[1.0, 0.0], (-6.0, 4.0), &mut rng);
        let obs = Matrix::from_vec(2, 3, vec![0.2, -0.5, 0.1, 0.7, 0.3, -0.9]);
        let eps = [0.3f32, -1.2, 0.8, 0.1];
        let (w, c) = ([0.7f32, -0.4], 0.3f32);
        let loss = |p: &SquashedGaussian| {
            let mut s = PolicySample::default();
            p.sample_with(&obs, &eps, &mut s);
            let mut l = 0.0f64;
            for b in 0..2 {
                for (j, &wj) in w.iter().enumerate() {
                    l += f64::from(wj * s.action.get(b, j));
                }
                l += f64::from(c * s.log_prob[b]);
            }
            l
        };
        let mut s = PolicySample::default();
        pi.sample_with(&obs, &eps, &mut s);
        let d_a = Matrix::from_vec(2, 2, vec![w[0], w[1], w[0], w[1]]);
        let mut g = pi.net.zero_grads();
        pi.backward(&mut s, &d_a, &[c, c], &mut g);
        let grads: Vec<f32> = g.tensors().concat();
        const H: f32 = 3e-3;
        let mut probe = pi.clone();
        for k in (0..grads.len()).step_by(3) {
            let bump = |p: &mut SquashedGaussian, d: f32| crate::drc::bump_param(&mut p.net, k, d);
            bump(&mut probe, H);
            let lp = loss(&probe);
            bump(&mut probe, -2.0 * H);
            let lm = loss(&probe);
            bump(&mut probe, H);
            let fd = (lp - lm) / f64::from(2.0 * H);
            assert!(
                (fd - f64::from(grads[k])).abs() < 5e-3 * (1.0 + fd.abs()),
                "param {k}: {fd} vs {}",
                grads[k]
            );
        }
    }

    #[test]
    fn actions_respect_bounds_and_deterministic_uses_the_mean() {
        let mut rng = Seeds::new(6).rng(Stream::Init);
        let pi = SquashedGaussian::new(2, 8, &[-1.0], &[3.0], (-6.0, 4.0), &mut rng);
        let obs = Matrix::from_vec(3, 2, vec![10.0, -10.0, 0.0, 0.0, -3.0, 4.0]);
        let mut s = PolicySample::default();
        pi.sample(&obs, &mut rng, &mut s);
        assert!(s.action.as_slice().iter().all(|a| (-1.0..=3.0).contains(a)));
        let mut c = MlpCache::default();
        let det = pi.deterministic(&obs, &mut c);
        let zero = vec![0.0; 3];
        pi.sample_with(&obs, &zero, &mut s);
        assert_eq!(det, s.action);
    }
}
