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
    u: Vec<f32>,
    d_out: Matrix,
}

impl PolicySample {
    /// The pre-squash values `u = m + σ·ε` (`n × act_dim`): what [`SquashedGaussian::log_prob_of`]
    /// needs to score the same actions under other parameters.
    pub fn pre_tanh(&self) -> &[f32] {
        &self.u
    }
}

/// What the backward pass of [`SquashedGaussian::log_prob_of`] needs.
#[derive(Clone, Debug, Default)]
pub struct LogProbCache {
    net: MlpCache,
    e: Vec<f32>,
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

    /// `(m, tanh(raw), log σ, σ)` of action dimension `j` in row `b` of the network's output.
    fn gaussian(&self, out: &Matrix, b: usize, j: usize) -> (f32, f32, f32, f32) {
        let half = 0.5 * (self.log_std_max - self.log_std_min);
        let m = out.get(b, j);
        let tr = out.get(b, self.act_dim() + j).tanh();
        let log_std = self.log_std_min + half * (tr + 1.0);
        (m, tr, log_std, log_std.exp())
    }

    /// One dimension's term of `log π(a|s)`: the Gaussian density of `ε` at `log σ`, the tanh
    /// correction at `t = tanh(u)` and the box's scale.
    fn log_density(&self, j: usize, e: f32, log_std: f32, t: f32) -> f32 {
        let range = 0.5 * (self.high[j] - self.low[j]);
        -0.5 * e * e - log_std - HALF_LOG_2PI - (1.0 - t * t + TANH_EPS).ln() - range.ln()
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
        s.u.clear();
        for b in 0..n {
            let mut lp = 0.0;
            for j in 0..a_dim {
                let (m, tr, log_std, sigma) = self.gaussian(out, b, j);
                let e = eps[b * a_dim + j];
                let u = m + sigma * e;
                let t = u.tanh();
                s.u.push(u);
                lp += self.log_density(j, e, log_std, t);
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

impl SquashedGaussian {
    /// `log π(a|s)` per row of `obs` for actions given by their pre-squash values `u`
    /// (`n × act_dim`, [`PolicySample::pre_tanh`]): `ε = (u − m)/σ` under this policy's
    /// parameters, then the density of [`SquashedGaussian::sample_with`] (the on-policy
    /// algorithms' ratio `π/π_old`).
    pub fn log_prob_of(&self, obs: &Matrix, u: &[f32], c: &mut LogProbCache) -> Vec<f32> {
        let a_dim = self.act_dim();
        let out = self.net.forward(obs, &mut c.net);
        c.e.clear();
        c.sigma.clear();
        c.tanh_raw.clear();
        let mut lps = Vec::with_capacity(obs.rows());
        for b in 0..obs.rows() {
            let mut lp = 0.0;
            for j in 0..a_dim {
                let (m, tr, log_std, sigma) = self.gaussian(out, b, j);
                let uj = u[b * a_dim + j];
                let e = (uj - m) / sigma;
                lp += self.log_density(j, e, log_std, uj.tanh());
                c.e.push(e);
                c.sigma.push(sigma);
                c.tanh_raw.push(tr);
            }
            lps.push(lp);
        }
        lps
    }

    /// Backward of `∂L/∂log π(a|s)` per row (`d_log_prob`) through the last
    /// [`SquashedGaussian::log_prob_of`] with `c`; adds parameter gradients into `grads`.
    /// With `e = (u − m)/σ`: `∂log π/∂m = e/σ`, `∂log π/∂log σ = e² − 1`.
    pub fn log_prob_backward(
        &self,
        c: &mut LogProbCache,
        d_log_prob: &[f32],
        grads: &mut MlpGrads,
    ) {
        let a_dim = self.act_dim();
        let half = 0.5 * (self.log_std_max - self.log_std_min);
        c.d_out.resize(d_log_prob.len(), 2 * a_dim);
        for (b, &d) in d_log_prob.iter().enumerate() {
            for j in 0..a_dim {
                let k = b * a_dim + j;
                let (e, tr) = (c.e[k], c.tanh_raw[k]);
                c.d_out.set(b, j, d * e / c.sigma[k]);
                c.d_out
                    .set(b, a_dim + j, d * (e * e - 1.0) * half * (1.0 - tr * tr));
            }
        }
        self.net.backward(&mut c.net, &c.d_out, grads);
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

    /// Every third parameter gradient of `pi` against central differences of `loss`.
    fn assert_matches_central_differences(
        pi: &SquashedGaussian,
        grads: &[f32],
        loss: impl Fn(&SquashedGaussian) -> f64,
    ) {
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
        assert_matches_central_differences(&pi, &grads, loss);
    }

    /// The log-density of given pre-squash values: the sampler's own log π for its samples, and
    /// its parameter gradient against central differences of `Σ_b w_b·log π_b`.
    #[test]
    fn log_prob_of_matches_the_sampler_and_finite_differences() {
        let mut rng = Seeds::new(7).rng(Stream::Init);
        let pi = SquashedGaussian::new(3, 8, &[-1.0, -2.0], &[1.0, 0.0], (-6.0, 4.0), &mut rng);
        let obs = Matrix::from_vec(2, 3, vec![0.2, -0.5, 0.1, 0.7, 0.3, -0.9]);
        let mut s = PolicySample::default();
        pi.sample_with(&obs, &[0.3, -1.2, 0.8, 0.1], &mut s);
        let u = s.pre_tanh().to_vec();
        let mut c = LogProbCache::default();
        let lp = pi.log_prob_of(&obs, &u, &mut c);
        for (a, b) in lp.iter().zip(&s.log_prob) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
        let w = [0.7f32, -0.4];
        let mut g = pi.net.zero_grads();
        pi.log_prob_backward(&mut c, &w, &mut g);
        let grads: Vec<f32> = g.tensors().concat();
        let loss = |p: &SquashedGaussian| {
            let lp = p.log_prob_of(&obs, &u, &mut LogProbCache::default());
            f64::from(w[0] * lp[0] + w[1] * lp[1])
        };
        assert_matches_central_differences(&pi, &grads, loss);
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
