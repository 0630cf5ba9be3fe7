//! Where eq. 19's action gradient comes from (issue 16's diagnosis): per row, the reward part
//! `−∂Q_k(s, a)/∂a` and the constraint part `λ(s)·∂Z_β(s, a; π_h)/∂a`, at `a ~ π(s)`
//! reparameterised as in [`DrpoAgent::actor_shield_gradients`] (λ held fixed; λ's input is
//! `Z_β` at the shield's deterministic action, not at a sample as in training). The
//! entropy term's gradient goes through `log π` and is left out: it is the same in MBPO.

use super::DrpoAgent;
use crate::agents::sac::{critic_input, PolicySample};
use crate::drc::{z_beta_backward, z_beta_values, DrcCache};
use crate::losses::actor_loss::actor_loss;
use crate::nn::{Matrix, MlpCache};

/// One row's split of eq. 19's gradient with respect to the action (per-row scale: the batch
/// mean's `1/n` taken out).
#[derive(Clone, Debug, PartialEq)]
pub struct ActionGradSplit {
    /// `−∂Q_k/∂a`: the reward part of `∂J/∂a`.
    pub reward: Vec<f32>,
    /// `λ(s)·∂Z_β(s, a)/∂a`: the constraint part.
    pub constraint: Vec<f32>,
    /// λ(s) at this row, read at [`ActionGradSplit::z_h`] (training reads it at a sampled
    /// `a_h ~ π_h(s)`; the deterministic action keeps this diagnostic free of that noise).
    pub lambda: f32,
    /// `Z_β(s, a; π_h)` at the main policy's action.
    pub z_pi: f32,
    /// `Z_β(s, a_h)` at the shield policy's deterministic action.
    pub z_h: f32,
}

impl DrpoAgent {
    /// The split of eq. 19's action gradient on every row of `obs`, for critic `k` and
    /// reparameterisation noise `eps_pi` (`rows × act_dim`). `None` with the certificate off
    /// (there is no constraint part). Changes nothing.
    pub fn action_gradient_split(
        &self,
        obs: &Matrix,
        eps_pi: &[f32],
        k: usize,
    ) -> Option<Vec<ActionGradSplit>> {
        if !self.cfg.certificate || k > 1 || eps_pi.len() != obs.rows() * self.act_dim {
            return None;
        }
        let (n, o, a_dim, phi) = (
            obs.rows(),
            self.obs_dim,
            self.act_dim,
            self.cfg.phi_inv_beta,
        );
        let mut pi = PolicySample::default();
        self.actor.sample_with(obs, eps_pi, &mut pi);
        let x = critic_input(obs, &pi.action);
        let mut q_cache = MlpCache::default();
        let q = self.q[k].forward(&x, &mut q_cache).clone();
        let mut drc_cache = DrcCache::default();
        self.drc.forward(&x, &mut drc_cache);
        let (z_pi, rows_pi) = z_beta_values(&drc_cache, phi);
        let a_h = self
            .shield_policy
            .deterministic(obs, &mut MlpCache::default());
        let z_h = self.z_beta(obs, &a_h);
        let lambda = self.lambda_at(obs, &z_h);
        let loss = actor_loss(
            self.alpha(),
            &pi.log_prob,
            q.as_slice(),
            Some((&lambda, &z_pi)),
        );
        let mut d_a_q = Matrix::default();
        self.q[k]
            .backward_input(&mut q_cache, &Matrix::from_vec(n, 1, loss.d_q.clone()))
            .columns_into(o, a_dim, &mut d_a_q);
        let (mut d_mu, mut d_ls, mut d_a_z) =
            (Matrix::default(), Matrix::default(), Matrix::default());
        z_beta_backward(
            &drc_cache,
            phi,
            &rows_pi,
            &loss.d_constraint,
            &mut d_mu,
            &mut d_ls,
        );
        self.drc
            .backward(&mut drc_cache, &d_mu, &d_ls, None)
            .columns_into(o, a_dim, &mut d_a_z);
        let scale = n as f32; // undo the batch mean's 1/n
        let row = |m: &Matrix, b: usize| -> Vec<f32> {
            m.as_slice()[b * a_dim..(b + 1) * a_dim]
                .iter()
                .map(|v| v * scale)
                .collect()
        };
        Some(
            (0..n)
                .map(|b| ActionGradSplit {
                    reward: row(&d_a_q, b),
                    constraint: row(&d_a_z, b),
                    lambda: lambda[b],
                    z_pi: z_pi[b],
                    z_h: z_h[b],
                })
                .collect(),
        )
    }
}

#[cfg(test)]
mod tests {
    use crate::agents::drpo::tiny_agent;
    use crate::nn::{standard_normal, Matrix};

    /// The two parts add up to the action gradient eq. 19's own backward pass uses: checked by
    /// central differences of `−Q_k(s, a) + λ·Z_β(s, a)` in `a`, with λ held.
    #[test]
    fn the_two_parts_are_the_derivatives_of_reward_and_penalty() {
        let (agent, mut rng) = tiny_agent(true);
        let (o, a_dim) = (agent.obs_dim, agent.act_dim);
        let n = 5;
        let obs = Matrix::from_vec(
            n,
            o,
            (0..n * o).map(|_| standard_normal(&mut rng)).collect(),
        );
        let eps: Vec<f32> = (0..n * a_dim).map(|_| standard_normal(&mut rng)).collect();
        let split = agent.action_gradient_split(&obs, &eps, 1).unwrap();
        assert!(agent.action_gradient_split(&obs, &eps[1..], 1).is_none());
        let (off, _) = tiny_agent(false);
        assert!(off.action_gradient_split(&obs, &eps, 0).is_none());
        let mut pi = crate::agents::sac::PolicySample::default();
        agent.actor.sample_with(&obs, &eps, &mut pi);
        let f = |a: &Matrix| {
            let x = crate::agents::sac::critic_input(&obs, a);
            let q = agent.q[1].forward(&x, &mut Default::default()).clone();
            (q.into_vec(), agent.z_beta(&obs, a))
        };
        let h = 1e-2f32;
        let mut checked = 0;
        for b in 0..n {
            for j in 0..a_dim {
                let mut plus = pi.action.clone();
                let mut minus = pi.action.clone();
                plus.as_mut_slice()[b * a_dim + j] += h;
                minus.as_mut_slice()[b * a_dim + j] -= h;
                let ((qp, zp), (qm, zm)) = (f(&plus), f(&minus));
                let d_reward = -(qp[b] - qm[b]) / (2.0 * h);
                let d_z = split[b].lambda * (zp[b] - zm[b]) / (2.0 * h);
                let tol = |v: f32| 2e-2 * (1.0 + v.abs());
                assert!(
                    (d_reward - split[b].reward[j]).abs() < tol(d_reward),
                    "row {b} dim {j}: {d_reward} vs {}",
                    split[b].reward[j]
                );
                assert!(
                    (d_z - split[b].constraint[j]).abs() < tol(d_z),
                    "row {b} dim {j}: {d_z} vs {}",
                    split[b].constraint[j]
                );
                checked += 1;
            }
        }
        assert_eq!(checked, n * a_dim);
        assert!(split
            .iter()
            .all(|s| s.lambda.is_finite() && s.z_h.is_finite()));
        // both parts are there to be checked (a zero λ would make the second check empty)
        assert!(split
            .iter()
            .any(|s| s.constraint.iter().any(|&v| v.abs() > 1e-4)));
        assert!(split
            .iter()
            .any(|s| s.reward.iter().any(|&v| v.abs() > 1e-4)));
    }
}
