//! CPO, constrained policy optimization (Achiam et al. 2017): on-policy; each update is the
//! trust-region step `max gᵀx` s.t. `c + bᵀx ≤ 0`, `D̄_KL ≤ δ` (eq. 10) with `g`, `b` the
//! gradients of the reward and cost surrogates `mean(π/π_old·Â)`, `c = J_c − cost_limit`
//! (`J_c` the batch's mean discounted cost-to-go, the units of the other algorithms'
//! `cost_limit`), `H` the Fisher matrix of the policy (the KL's Hessian,
//! `crate::losses::gaussian_kl`), `H⁻¹g` and `H⁻¹b` by conjugate gradient on Fisher-vector
//! products, the dual's solution or the recovery step (`crate::losses::cpo_step`), then a
//! backtracking line search that keeps the KL within δ, the cost surrogate within the
//! constraint and (where a feasible step exists) the reward surrogate from falling. The
//! trajectory, GAE and the value networks are PPO-Lagrangian's (`on_policy`).
//!
//! The Fisher-vector product `Hv = Jᵀ·diag(1/σ², 2)·J·v / n + damping·v` (J the Jacobian of
//! the policy's `(m, log σ)` outputs in its parameters) takes `J·v` by a central difference of
//! the network's outputs along `v` and `Jᵀ(·)` by its backward pass.

use crate::agents::on_policy::{OnPolicy, OnPolicyStats};
use crate::agents::sac::{LogProbCache, SquashedGaussian};
use crate::agents::DrpoAgent;
use crate::config::TrainConfig;
use crate::losses::cpo_step::{conjugate_gradient, cpo_step};
use crate::losses::gaussian_kl::gaussian_kl;
use crate::nn::{Matrix, Mlp, MlpCache};
use crate::seeds::Rng;

/// `host-trainer algos`' line.
pub const SUMMARY: &str =
    "CPO (Achiam et al. 2017): on-policy trust-region step with a cost constraint (conjugate gradient, dual step or recovery, line search)";

/// CPO's settings: the on-policy loop of PPO-Lagrangian with CPO's update.
pub fn configure(cfg: &mut TrainConfig) {
    super::ppo_lag::configure(cfg);
}

/// The parameters of `net` as one vector.
fn flat(net: &Mlp) -> Vec<f64> {
    net.params()
        .iter()
        .flat_map(|t| t.iter().map(|&v| f64::from(v)))
        .collect()
}

/// Set the parameters of `net` from one vector (the order of [`flat`]).
fn set_flat(net: &mut Mlp, v: &[f64]) {
    let mut k = 0;
    for t in net.params_mut() {
        for x in t.iter_mut() {
            *x = v[k] as f32;
            k += 1;
        }
    }
}

/// `(m, log σ)` of the policy's outputs, each `n × act_dim` row-major.
fn gaussian_params(pi: &SquashedGaussian, out: &Matrix) -> (Vec<f32>, Vec<f32>) {
    let a = pi.act_dim();
    let half = 0.5 * (pi.log_std_max - pi.log_std_min);
    let (mut m, mut ls) = (Vec::new(), Vec::new());
    for b in 0..out.rows() {
        for j in 0..a {
            m.push(out.get(b, j));
            ls.push(pi.log_std_min + half * (out.get(b, a + j).tanh() + 1.0));
        }
    }
    (m, ls)
}

/// `∂ mean_b(w_b·log π(a_b|s_b)) / ∂θ` as one vector.
fn grad_of(pi: &SquashedGaussian, obs: &Matrix, u: &[f32], w: &[f32]) -> Vec<f64> {
    let mut c = LogProbCache::default();
    pi.log_prob_of(obs, u, &mut c);
    let n = w.len() as f32;
    let d: Vec<f32> = w.iter().map(|&x| x / n).collect();
    let mut g = pi.net.zero_grads();
    pi.log_prob_backward(&mut c, &d, &mut g);
    g.tensors()
        .iter()
        .flat_map(|t| t.iter().map(|&v| f64::from(v)))
        .collect()
}

/// The Fisher-vector product at the policy's current parameters (see the module doc).
fn fisher_vector(pi: &SquashedGaussian, obs: &Matrix, v: &[f64], damping: f64) -> Vec<f64> {
    let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
    if norm == 0.0 {
        return vec![0.0; v.len()];
    }
    let theta = flat(&pi.net);
    let eps = 1e-3;
    let out_at = |sign: f64| {
        let mut p = pi.net.clone();
        let shifted: Vec<f64> = theta
            .iter()
            .zip(v)
            .map(|(t, x)| t + sign * eps * x / norm)
            .collect();
        set_flat(&mut p, &shifted);
        p.forward(obs, &mut MlpCache::default()).clone()
    };
    let (plus, minus) = (out_at(1.0), out_at(-1.0));
    let mut cache = MlpCache::default();
    let out = pi.net.forward(obs, &mut cache).clone();
    let (a, n) = (pi.act_dim(), obs.rows());
    let half = 0.5 * (pi.log_std_max - pi.log_std_min);
    let mut d_out = Matrix::zeros(n, 2 * a);
    for b in 0..n {
        for j in 0..a {
            let jv = |k: usize| {
                (f64::from(plus.get(b, k)) - f64::from(minus.get(b, k))) / (2.0 * eps) * norm
            };
            let tr = f64::from(out.get(b, a + j).tanh());
            let dlog_draw = f64::from(half) * (1.0 - tr * tr);
            let log_std = f64::from(pi.log_std_min) + f64::from(half) * (tr + 1.0);
            let inv_var = (-2.0 * log_std).exp();
            d_out.set(b, j, (inv_var * jv(j) / n as f64) as f32);
            let j_ls = dlog_draw * jv(a + j);
            d_out.set(b, a + j, (2.0 * j_ls * dlog_draw / n as f64) as f32);
        }
    }
    let mut g = pi.net.zero_grads();
    pi.net.backward(&mut cache, &d_out, &mut g);
    g.tensors()
        .iter()
        .flat_map(|t| t.iter().map(|&x| f64::from(x)))
        .zip(v)
        .map(|(h, x)| h + damping * x)
        .collect()
}

/// The update on the collected trajectory (emptied afterwards). `multiplier_loss` is 0 (CPO
/// has no multiplier to learn) and `lambda` reports the dual's ν of the cost constraint.
pub fn update(
    on: &mut OnPolicy,
    agent: &mut DrpoAgent,
    cfg: &TrainConfig,
    rng: &mut Rng,
) -> OnPolicyStats {
    if on.steps.is_empty() {
        return OnPolicyStats::default();
    }
    let (mut adv_r, ret_r, mut adv_c, ret_c) = on.advantages(cfg);
    super::ppo_lag::normalise(&mut adv_r);
    let mean_c = adv_c.iter().map(|&v| f64::from(v)).sum::<f64>() / adv_c.len() as f64;
    for v in &mut adv_c {
        *v = (f64::from(*v) - mean_c) as f32; // centred only: its scale is the constraint's
    }
    let obs = on.matrix(|s| &s.obs);
    let u: Vec<f32> = on.steps.iter().flat_map(|s| s.u.clone()).collect();
    let pi = &agent.actor;
    let lp0 = pi.log_prob_of(&obs, &u, &mut LogProbCache::default());
    let (m0, ls0) = gaussian_params(pi, pi.net.forward(&obs, &mut MlpCache::default()));
    let g = grad_of(pi, &obs, &u, &adv_r);
    let b = grad_of(pi, &obs, &u, &adv_c);
    let mut hvp = |v: &[f64]| fisher_vector(pi, &obs, v, f64::from(cfg.cpo_damping));
    let x_g = conjugate_gradient(&mut hvp, &g, cfg.cpo_cg_iters);
    let x_b = conjugate_gradient(&mut hvp, &b, cfg.cpo_cg_iters);
    let dot = |p: &[f64], q: &[f64]| p.iter().zip(q).map(|(x, y)| x * y).sum::<f64>();
    let j_c = ret_c.iter().map(|&v| f64::from(v)).sum::<f64>() / ret_c.len() as f64;
    let c = j_c - f64::from(cfg.cost_limit);
    let delta = f64::from(cfg.cpo_max_kl);
    let step = cpo_step(dot(&g, &x_g), dot(&g, &x_b), dot(&b, &x_b), c, delta);
    let x: Vec<f64> = x_g
        .iter()
        .zip(&x_b)
        .map(|(p, q)| step.coef_g * p + step.coef_b * q)
        .collect();
    // backtracking line search (Achiam et al., section 6.3)
    let theta0 = flat(&agent.actor.net);
    let surrogate = |pi: &SquashedGaussian, adv: &[f32]| {
        let lp = pi.log_prob_of(&obs, &u, &mut LogProbCache::default());
        lp.iter()
            .zip(&lp0)
            .zip(adv)
            .map(|((l, l0), a)| f64::from((l - l0).exp() * a))
            .sum::<f64>()
            / adv.len() as f64
    };
    let (r0, c0) = (
        surrogate(&agent.actor, &adv_r),
        surrogate(&agent.actor, &adv_c),
    );
    let mut accepted = None;
    for k in 0..cfg.cpo_backtrack_iters {
        let frac = 0.8f64.powi(k as i32);
        let trial: Vec<f64> = theta0.iter().zip(&x).map(|(t, d)| t + frac * d).collect();
        set_flat(&mut agent.actor.net, &trial);
        let pi = &agent.actor;
        let (m, ls) = gaussian_params(pi, pi.net.forward(&obs, &mut MlpCache::default()));
        let kl = gaussian_kl(&m0, &ls0, &m, &ls, obs.rows());
        let (r, cs) = (surrogate(pi, &adv_r), surrogate(pi, &adv_c));
        let cost_ok = cs - c0 <= (-c).max(0.0);
        let reward_ok = !step.feasible || r >= r0;
        if kl <= delta && cost_ok && reward_ok {
            accepted = Some(r);
            break;
        }
    }
    if accepted.is_none() {
        set_flat(&mut agent.actor.net, &theta0); // no acceptable step: keep the policy
    }
    let (mut v, mut k) = (0.0, 0usize);
    for _ in 0..cfg.ppo_epochs {
        for idx in on.minibatches(cfg.ppo_minibatch, rng) {
            v += on.value_step(cfg, &idx, (&ret_r, &ret_c));
            k += 1;
        }
    }
    on.steps.clear();
    OnPolicyStats {
        policy_loss: -accepted.unwrap_or(r0),
        value_loss: v / k.max(1) as f64,
        multiplier_loss: 0.0,
        lambda: if step.coef_g > 0.0 {
            -step.coef_b / step.coef_g
        } else {
            0.0
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::seeds::{Seeds, Stream};

    /// One update on a synthetic trajectory moves the policy, keeps the mean KL to the old one
    /// within `cpo_max_kl` (the line search's guarantee) and empties the trajectory.
    #[test]
    fn an_update_stays_inside_the_trust_region() {
        use crate::agents::on_policy::OnPolicyStep;
        let (mut agent, mut rng) = crate::agents::drpo::tiny_agent(false);
        let cfg = TrainConfig::resolve(
            "quick",
            "cartpole-move",
            &[
                "algo=cpo".into(),
                "hidden=16".into(),
                "cost_limit=0.5".into(),
            ],
        )
        .unwrap();
        let mut on = OnPolicy::new(&cfg, 4, &mut rng);
        for t in 0..64 {
            let x = t as f32 / 64.0 - 0.5;
            let obs = vec![x, -x, 0.1, 0.0];
            let (_, log_prob, u) = OnPolicy::act(&agent, &obs, &mut rng);
            on.steps.push(OnPolicyStep {
                obs,
                reward: u[0], // reward for pushing u up, cost for large |x|
                cost: if x.abs() > 0.3 { 1.0 } else { 0.0 },
                u,
                log_prob,
                next_obs: vec![x + 0.01, -x, 0.1, 0.0],
                terminal: false,
                last: t % 16 == 15,
            });
        }
        let obs = on.matrix(|s| &s.obs);
        let before = agent.actor.clone();
        let out = |p: &SquashedGaussian| p.net.forward(&obs, &mut MlpCache::default()).clone();
        let (m0, ls0) = gaussian_params(&before, &out(&before));
        update(&mut on, &mut agent, &cfg, &mut rng);
        let (m, ls) = gaussian_params(&agent.actor, &out(&agent.actor));
        let kl = gaussian_kl(&m0, &ls0, &m, &ls, obs.rows());
        assert!(agent.actor != before, "the step was taken");
        assert!(kl > 0.0 && kl <= f64::from(cfg.cpo_max_kl), "KL {kl}");
        assert!(on.steps.is_empty());
    }

    /// The Fisher-vector product equals `Jᵀ·diag(1/σ², 2)·J·v / n` with J by central
    /// differences of `(m, log σ)`: checked as `vᵀHv` against the second difference of the mean
    /// KL along `v` (which is `vᵀHv` at equality).
    #[test]
    fn fisher_vector_product_is_the_kl_curvature() {
        let mut rng = Seeds::new(9).rng(Stream::Init);
        let pi = SquashedGaussian::new(3, 8, &[-1.0, -2.0], &[1.0, 0.0], (-6.0, 4.0), &mut rng);
        let obs = Matrix::from_vec(3, 3, vec![0.2, -0.5, 0.1, 0.7, 0.3, -0.9, 0.0, 1.0, 0.5]);
        let theta = flat(&pi.net);
        let v: Vec<f64> = (0..theta.len())
            .map(|i| ((i * 7919) % 13) as f64 / 13.0 - 0.5)
            .collect();
        let hv = fisher_vector(&pi, &obs, &v, 0.0);
        let vhv: f64 = hv.iter().zip(&v).map(|(a, b)| a * b).sum();
        let (m0, ls0) = gaussian_params(&pi, pi.net.forward(&obs, &mut MlpCache::default()));
        let kl_at = |t: f64| {
            let mut p = pi.clone();
            let shifted: Vec<f64> = theta.iter().zip(&v).map(|(a, b)| a + t * b).collect();
            set_flat(&mut p.net, &shifted);
            let (m, ls) = gaussian_params(&p, p.net.forward(&obs, &mut MlpCache::default()));
            gaussian_kl(&m0, &ls0, &m, &ls, 3)
        };
        let t = 1e-2;
        let second = (kl_at(t) - 2.0 * kl_at(0.0) + kl_at(-t)) / (t * t);
        assert!(
            (second - vhv).abs() < 2e-2 * (1.0 + vhv.abs()),
            "{second} vs {vhv}"
        );
        assert!(vhv > 0.0);
    }
}
