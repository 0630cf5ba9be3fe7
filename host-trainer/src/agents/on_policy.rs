//! The on-policy machinery PPO-Lagrangian (`ppo_lag`) uses (and CPO would): the trajectory
//! collected with the current policy since the last update, the value networks of reward and
//! cost, their advantages (GAE, `crate::losses::gae`) and the policy's log-density of the
//! collected actions. The policy is the agent's main policy π (`DrpoAgent::actor`), so the
//! bundle, the evaluation and the export are the off-policy algorithms' own.
//!
//! An update runs at the end of every training episode on that episode's steps after the
//! random warm-up, and empties the trajectory, so a checkpoint never holds one (resume stays
//! exact).

use crate::agents::sac::{LogProbCache, PolicySample};
use crate::agents::DrpoAgent;
use crate::config::TrainConfig;
use crate::losses::gae::{gae, GaeStep};
use crate::nn::{clip_grad_norm, mse_loss, Activation, Adam, AdamConfig, Matrix, Mlp, MlpCache};
use crate::seeds::Rng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

/// A policy loss of the rows' current `log π(a|s)`: its value and `∂L/∂log π` per row.
pub type PolicyLoss<'a> = dyn Fn(&[f32]) -> (f64, Vec<f32>) + 'a;

/// One collected step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OnPolicyStep {
    /// `s_t`.
    pub obs: Vec<f32>,
    /// The action's pre-squash value `u` (so its log-density under new parameters is exact).
    pub u: Vec<f32>,
    /// `log π_old(a_t|s_t)`.
    pub log_prob: f32,
    /// The training reward.
    pub reward: f32,
    /// The cost, 1 at a violation.
    pub cost: f32,
    /// `s_{t+1}`.
    pub next_obs: Vec<f32>,
    /// `s_{t+1}` is terminal.
    pub terminal: bool,
    /// The trajectory is cut after this step (a task episode ended, or the training episode).
    pub last: bool,
}

/// Losses of one update (means over its gradient steps).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct OnPolicyStats {
    /// Policy loss.
    pub policy_loss: f64,
    /// Mean of the two value losses.
    pub value_loss: f64,
    /// The multiplier's loss.
    pub multiplier_loss: f64,
    /// λ after the update.
    pub lambda: f64,
}

/// Value networks, their optimisers, the policy's optimiser, the scalar multiplier and the
/// trajectory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OnPolicy {
    /// `V_r(s)`.
    pub v_reward: Mlp,
    /// `V_c(s)`.
    pub v_cost: Mlp,
    v_opt: [Adam; 2],
    policy_opt: Adam,
    /// λ = softplus(ρ).
    pub rho: f32,
    rho_opt: Adam,
    /// Steps collected since the last update.
    pub steps: Vec<OnPolicyStep>,
}

fn value_network(obs_dim: usize, hidden: usize, rng: &mut Rng) -> Mlp {
    Mlp::new(
        &[obs_dim, hidden, hidden, 1],
        Activation::Tanh,
        Activation::Identity,
        rng,
    )
}

impl OnPolicy {
    /// Fresh value networks and optimisers for a task of `obs_dim`.
    pub fn new(cfg: &TrainConfig, obs_dim: usize, rng: &mut Rng) -> OnPolicy {
        let critic = AdamConfig::new(cfg.critic_lr, 0.0);
        OnPolicy {
            v_reward: value_network(obs_dim, cfg.hidden, rng),
            v_cost: value_network(obs_dim, cfg.hidden, rng),
            v_opt: [Adam::new(critic), Adam::new(critic)],
            policy_opt: Adam::new(AdamConfig::new(cfg.actor_lr, 0.0)),
            rho: cfg.lagrange_init.exp_m1().ln(),
            rho_opt: Adam::new(AdamConfig::new(cfg.lagrange_lr, 0.0)),
            steps: Vec::new(),
        }
    }

    /// λ = softplus(ρ).
    pub fn lambda(&self) -> f32 {
        crate::nn::softplus(self.rho)
    }

    /// A sample `a ~ π(s)` with its log-density and pre-squash value.
    pub fn act(agent: &DrpoAgent, obs: &[f32], rng: &mut Rng) -> (Vec<f32>, f32, Vec<f32>) {
        let o = Matrix::from_vec(1, obs.len(), obs.to_vec());
        let mut s = PolicySample::default();
        agent.actor.sample(&o, rng, &mut s);
        (
            s.action.row(0).to_vec(),
            s.log_prob[0],
            s.pre_tanh().to_vec(),
        )
    }

    /// Advantages and value targets of the trajectory, of the reward and of the cost:
    /// `(adv_r, ret_r, adv_c, ret_c)`.
    pub fn advantages(&self, cfg: &TrainConfig) -> (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>) {
        let obs = self.matrix(|s| &s.obs);
        let next = self.matrix(|s| &s.next_obs);
        let value = |net: &Mlp, x: &Matrix| net.forward(x, &mut MlpCache::default()).clone();
        let one = |signal: &dyn Fn(&OnPolicyStep) -> f32, net: &Mlp| {
            let (v, v_next) = (value(net, &obs), value(net, &next));
            let steps: Vec<GaeStep> = self
                .steps
                .iter()
                .enumerate()
                .map(|(t, s)| GaeStep {
                    reward: signal(s),
                    value: v.get(t, 0),
                    next_value: v_next.get(t, 0),
                    last: s.last,
                    terminal: s.terminal,
                })
                .collect();
            gae(&steps, cfg.gamma, cfg.gae_lambda)
        };
        let (adv_r, ret_r) = one(&|s| s.reward, &self.v_reward);
        let (adv_c, ret_c) = one(&|s| s.cost, &self.v_cost);
        (adv_r, ret_r, adv_c, ret_c)
    }

    /// `n × width` matrix of one field of every step.
    pub fn matrix(&self, field: impl Fn(&OnPolicyStep) -> &Vec<f32>) -> Matrix {
        let rows: Vec<Vec<f32>> = self.steps.iter().map(|s| field(s).clone()).collect();
        Matrix::from_rows(&rows)
    }

    /// One pass over the trajectory in minibatches of `batch_size` rows, shuffled by `rng`.
    pub fn minibatches(&self, batch_size: usize, rng: &mut Rng) -> Vec<Vec<usize>> {
        let mut order: Vec<usize> = (0..self.steps.len()).collect();
        order.shuffle(rng);
        order
            .chunks(batch_size.max(1))
            .map(|c| c.to_vec())
            .collect()
    }

    /// One regression step of both value networks on the rows `idx` towards `ret_r` and
    /// `ret_c` (½·mean squared error each); returns the mean of the two losses.
    pub fn value_step(&mut self, cfg: &TrainConfig, idx: &[usize], ret: (&[f32], &[f32])) -> f64 {
        let rows: Vec<Vec<f32>> = idx.iter().map(|&i| self.steps[i].obs.clone()).collect();
        let x = Matrix::from_rows(&rows);
        let mut total = 0.0;
        let nets = [&mut self.v_reward, &mut self.v_cost];
        for ((net, opt), ret) in nets.into_iter().zip(&mut self.v_opt).zip([ret.0, ret.1]) {
            let y = Matrix::from_vec(idx.len(), 1, idx.iter().map(|&i| ret[i]).collect());
            let mut cache = MlpCache::default();
            let mut d = Matrix::default();
            let pred = net.forward(&x, &mut cache).clone();
            total += 0.5 * f64::from(mse_loss(&pred, &y, &mut d));
            let mut g = net.zero_grads();
            net.backward(&mut cache, &d, &mut g);
            clip_grad_norm(&mut g.tensors_mut(), cfg.grad_clip);
            opt.step(&mut net.params_mut(), &g.tensors());
        }
        total
    }

    /// One policy gradient step on the rows `idx`: `d_log_prob(lp)` gives `∂L/∂log π` per row
    /// from the rows' current log-densities and returns the loss. Returns the loss.
    pub fn policy_step(
        &mut self,
        agent: &mut DrpoAgent,
        cfg: &TrainConfig,
        idx: &[usize],
        d_log_prob: &PolicyLoss<'_>,
    ) -> f64 {
        let rows: Vec<Vec<f32>> = idx.iter().map(|&i| self.steps[i].obs.clone()).collect();
        let u: Vec<f32> = idx.iter().flat_map(|&i| self.steps[i].u.clone()).collect();
        let x = Matrix::from_rows(&rows);
        let mut cache = LogProbCache::default();
        let lp = agent.actor.log_prob_of(&x, &u, &mut cache);
        let (loss, d) = d_log_prob(&lp);
        let mut g = agent.actor.net.zero_grads();
        agent.actor.log_prob_backward(&mut cache, &d, &mut g);
        clip_grad_norm(&mut g.tensors_mut(), cfg.grad_clip);
        self.policy_opt
            .step(&mut agent.actor.net.params_mut(), &g.tensors());
        loss
    }

    /// One step of the scalar multiplier on the batch's mean discounted cost-to-go `cost`
    /// against `cost_limit` (`crate::losses::multiplier_loss::lagrange_loss`); returns the loss.
    pub fn multiplier_step(&mut self, cost: f32, limit: f32) -> f64 {
        let (loss, g) = crate::losses::multiplier_loss::lagrange_loss(self.rho, cost, limit);
        let mut rho = [self.rho];
        self.rho_opt.step(&mut [&mut rho[..]], &[&[g][..]]);
        self.rho = rho[0];
        f64::from(loss)
    }
}
