//! DRPO: Distributional Reachability Policy Optimization.
//!
//! Yu, Zou, Yang, Ma, Li, Duan, Chen, *Safe Model-Based Reinforcement Learning with an
//! Uncertainty-Aware Reachability Certificate*; details the paper leaves out follow the authors'
//! code as summarised in the authors' code (host-trainer/README-trainer.md). Reads top to bottom: networks → critic
//! update (twin Q + DRC, eq. 12) → actor update (eq. 19) + shield policy (eq. 17) + α →
//! multiplier λ(s) → the training switch. Plumbing (buffers, model rollouts, the loop,
//! evaluation through shield-core) lives in `experiment`, `rollout`, `buffer`.
//!
//! With `certificate = false` the same agent is "MBPO-like": SAC on the same model-based
//! pipeline with no DRC, no shield policy, no multiplier and no switch.
//!
//! Work sharing (maths unchanged), each step side by side on the nn [`Pool`]: the two policy
//! samples at s', the three target forwards (Q'₁, Q'₂, target DRC), the three critic updates; the DRC forward at `(s, a_h ~ π_h(s))` of the actor step serves the shield loss,
//! the multiplier input `Z_h` and λ's feasibility mask. All noise is drawn on the calling thread
//! in a fixed order before any parallel work, so results do not depend on the thread count.

use crate::agents::sac::{critic_input, q_network, PolicySample, SquashedGaussian};
use crate::buffer::Batch;
use crate::config::{CertificateOf, ConstraintCritic, Init, MultiplierKind, TrainConfig};
use crate::drc::{drc_loss, z_beta_backward, z_beta_batch, z_beta_values, Drc, DrcCache, DrcGrads};
use crate::losses::actor_loss::actor_loss;
use crate::losses::alpha_loss::alpha_loss;
use crate::losses::conservative_cost_loss::conservative_cost_loss;
use crate::losses::cost_target::cost_targets;
use crate::losses::drc_target::{drc_targets, DrcTargetConfig};
use crate::losses::multiplier_loss::lagrange_loss;
use crate::losses::sac_target::soft_q_target;
use crate::losses::shield_loss::shield_loss;
use crate::losses::smbpo_target::{absorb_violations, violation_penalty};
use crate::multiplier::{Multiplier, MultiplierCache, MultiplierLossConfig};
use crate::nn::{
    clip_grad_norm, mse_loss, standard_normal, Adam, AdamConfig, CosineSchedule, Matrix, Mlp,
    MlpCache, MlpGrads, Pool, ScopedJob,
};
use crate::seeds::Rng;
use rand::Rng as _;
use serde::{Deserialize, Serialize};

mod action_split;
pub use action_split::ActionGradSplit;

/// `host-trainer algos`' line.
pub const SUMMARY: &str =
    "DRPO (the paper): model-based SAC, distributional reachability certificate, shield policy, state-wise multiplier, training switch and line search";

/// Losses and diagnostics of one update (NaN-free zeros for parts that did not run).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateStats {
    /// Mean of the two Q losses.
    pub q_loss: f32,
    /// DRC loss.
    pub drc_loss: f32,
    /// Actor loss (eq. 19), when the actor updated.
    pub actor_loss: Option<f32>,
    /// Shield loss (eq. 17), when it updated.
    pub shield_loss: Option<f32>,
    /// Multiplier loss, when λ updated.
    pub multiplier_loss: Option<f32>,
    /// Mean λ of the multiplier batch, when λ updated.
    pub mean_lambda: Option<f32>,
}

/// Buffers the critic update reuses across calls (caches, gradients): fresh ones cost
/// allocation and page faults every update (README-nn.md, "Using it fast"). Not state: skipped
/// by serde, rebuilt empty on load, and ignored by `==`; results are bit-identical either way.
#[derive(Clone, Debug, Default)]
struct CriticScratch {
    q: [MlpCache; 2],
    q_grads: [Option<MlpGrads>; 2],
    q_d: [Matrix; 2],
    q_target: [MlpCache; 2],
    drc: DrcCache,
    drc_grads: Option<DrcGrads>,
}

impl PartialEq for CriticScratch {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

/// Every network, optimiser and counter of a DRPO agent (serialisable for checkpoints).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DrpoAgent {
    /// As TOML text in checkpoints (`config_text`): as a postcard struct, every configuration
    /// key added later made every earlier checkpoint unreadable ("Found a bool that wasn't 0
    /// or 1"), the run's own `TrainState::config` already being text.
    #[serde(with = "crate::config_text")]
    cfg: TrainConfig,
    obs_dim: usize,
    act_dim: usize,
    rows: usize,
    /// Main SAC policy π.
    pub actor: SquashedGaussian,
    actor_opt: Adam,
    /// Twin Q critics and their targets.
    pub q: [Mlp; 2],
    q_target: [Mlp; 2],
    q_opt: [Adam; 2],
    /// log α (temperature).
    pub log_alpha: f32,
    alpha_opt: Adam,
    /// The DRC and its target.
    pub drc: Drc,
    drc_target: Drc,
    drc_opt: Adam,
    /// Shield policy π_h (a copy of π at init).
    pub shield_policy: SquashedGaussian,
    shield_opt: Adam,
    /// The state-wise multiplier λ(s).
    pub multiplier: Multiplier,
    multiplier_opt: Adam,
    /// The scalar multiplier's ρ, λ = softplus(ρ) (`multiplier_kind = "scalar"`).
    pub lagrange_rho: f32,
    lagrange_opt: Adam,
    /// SMBPO's penalty `C` of the latest reward range (`violation_penalty`).
    pub violation_cost: f32,
    /// Critic updates done.
    pub updates: u64,
    critic_schedule: CosineSchedule,
    actor_schedule: CosineSchedule,
    multiplier_schedule: CosineSchedule,
    #[serde(skip)]
    scratch: CriticScratch,
}

impl DrpoAgent {
    /// A fresh agent for a task of the given sizes; `total_updates` sets the cosine schedules'
    /// length (critic updates over the whole run).
    pub fn new(
        cfg: &TrainConfig,
        obs_dim: usize,
        act_low: &[f32],
        act_high: &[f32],
        rows: usize,
        total_updates: u64,
        rng: &mut Rng,
    ) -> DrpoAgent {
        let act_dim = act_low.len();
        let h = cfg.hidden;
        let log_std = (cfg.policy_log_std_min, cfg.policy_log_std_max);
        let actor = SquashedGaussian::new(obs_dim, h, act_low, act_high, log_std, rng);
        let q = [
            q_network(obs_dim, act_dim, h, rng),
            q_network(obs_dim, act_dim, h, rng),
        ];
        let drc = Drc::new(
            obs_dim + act_dim,
            h,
            rows,
            cfg.log_std_min,
            cfg.log_std_max,
            rng,
        );
        let mut multiplier = Multiplier::new(obs_dim, h, cfg.lambda_max, rng);
        let (mut actor, mut q, mut drc) = (actor, q, drc);
        if cfg.init == Init::XavierNormal {
            // Redrawn after the default draws, so the stream stays one fixed sequence.
            actor.net.reinit_xavier_normal(rng);
            for net in &mut q {
                net.reinit_xavier_normal(rng);
            }
            for net in [&mut drc.trunk, &mut drc.mu_head, &mut drc.log_std_head] {
                net.reinit_xavier_normal(rng);
            }
            multiplier.net.reinit_xavier_normal(rng);
        }
        let critic = AdamConfig::new(cfg.critic_lr, cfg.weight_decay);
        let actor_cfg = AdamConfig::new(cfg.actor_lr, cfg.weight_decay);
        let actor_updates = total_updates / cfg.actor_every as u64;
        DrpoAgent {
            cfg: cfg.clone(),
            obs_dim,
            act_dim,
            rows,
            shield_policy: actor.clone(),
            actor,
            actor_opt: Adam::new(actor_cfg),
            q_target: q.clone(),
            q,
            q_opt: [Adam::new(critic), Adam::new(critic)],
            log_alpha: cfg.init_alpha.ln(),
            alpha_opt: Adam::new(AdamConfig::new(cfg.alpha_lr, 0.0)),
            drc_target: drc.clone(),
            drc,
            drc_opt: Adam::new(critic),
            shield_opt: Adam::new(actor_cfg),
            multiplier,
            multiplier_opt: Adam::new(AdamConfig::new(cfg.multiplier_lr, cfg.weight_decay)),
            // softplus⁻¹(λ₀) = ln(e^λ₀ − 1)
            lagrange_rho: cfg.lagrange_init.exp_m1().ln(),
            lagrange_opt: Adam::new(AdamConfig::new(cfg.lagrange_lr, 0.0)),
            violation_cost: 0.0,
            updates: 0,
            critic_schedule: CosineSchedule {
                lr0: cfg.critic_lr,
                lr_min: cfg.critic_lr_end,
                steps: total_updates,
            },
            actor_schedule: CosineSchedule {
                lr0: cfg.actor_lr,
                lr_min: cfg.actor_lr_end,
                steps: actor_updates,
            },
            multiplier_schedule: CosineSchedule {
                lr0: cfg.multiplier_lr,
                lr_min: cfg.multiplier_lr_end,
                steps: total_updates / cfg.multiplier_every as u64,
            },
            scratch: CriticScratch::default(),
        }
    }

    /// Temperature α.
    pub fn alpha(&self) -> f32 {
        self.log_alpha.exp()
    }

    /// Whether the safety terms are on.
    pub fn certificate(&self) -> bool {
        self.cfg.certificate
    }

    /// Whether π_h learns (eq. 17) and serves as `Z_h`'s policy.
    fn shield_trained(&self) -> bool {
        self.cfg.certificate && self.cfg.train_shield_policy
    }

    /// The scalar multiplier λ = softplus(ρ).
    pub fn lagrange_lambda(&self) -> f32 {
        crate::nn::softplus(self.lagrange_rho)
    }

    /// SMBPO: the penalty `C` from the real buffer's raw reward range (as the critics learn it).
    pub fn set_reward_range(&mut self, r_min: f32, r_max: f32) {
        let (a, b) = (
            self.cfg.training_reward(r_min),
            self.cfg.training_reward(r_max),
        );
        self.violation_cost =
            violation_penalty(a.min(b), a.max(b), self.cfg.gamma, self.cfg.rollout_horizon);
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Constraint rows.
    pub fn rows(&self) -> usize {
        self.rows
    }

    // ------------------------------------------------------------ one update

    /// One critic update on `batch`, plus actor/shield/α every `actor_every`-th and λ every
    /// `multiplier_every`-th (docs/algorithm.md, "Schedule").
    ///
    /// `coverage` (coverage rollouts' transitions, see `rollout`) joins the batch of the DRC
    /// (eq. 12) and of the shield policy (eq. 17) only: the certificate and π_h must be right
    /// wherever a controller can take the plant, while π, Q and λ keep the paper's data (fed
    /// coverage states, λ sat at λ_max on the many infeasible ones and its λ·Z_β gradient
    /// swamped π's ∂Q/∂a: measured, README-trainer.md "Coverage").
    pub fn update(
        &mut self,
        batch: &Batch,
        coverage: Option<&Batch>,
        rng: &mut Rng,
        pool: &Pool,
    ) -> UpdateStats {
        self.update_with(batch, None, coverage, rng, pool)
    }

    /// [`DrpoAgent::update`] with the DRC's (and, with `coverage_shield`, π_h's) rows drawn on
    /// their own (`safety_real_ratio`): `own` replaces `batch` in front of the coverage rows.
    pub fn update_with(
        &mut self,
        batch: &Batch,
        own: Option<&Batch>,
        coverage: Option<&Batch>,
        rng: &mut Rng,
        pool: &Pool,
    ) -> UpdateStats {
        self.updates += 1;
        let base = own.unwrap_or(batch);
        let joined = self.joined_with(base, coverage);
        let safety = joined.as_ref().unwrap_or(base);
        let mut stats = self.update_critics(batch, safety, rng, pool);
        let mut shared = None;
        if self.updates.is_multiple_of(self.cfg.actor_every as u64) {
            let shield_batch = if self.cfg.coverage_shield {
                safety
            } else {
                batch
            };
            let (a, s, certs) = self.update_actor_and_shield(batch, shield_batch, rng, pool);
            stats.actor_loss = Some(a);
            stats.shield_loss = s;
            shared = certs;
        }
        if self.cfg.certificate
            && self
                .updates
                .is_multiple_of(self.cfg.multiplier_every as u64)
        {
            let (l, mean) = match self.cfg.multiplier_kind {
                MultiplierKind::StateWise => self.update_multiplier(batch, shared, rng, pool),
                MultiplierKind::Scalar => self.update_lagrange(batch, shared, rng, pool),
            };
            stats.multiplier_loss = Some(l);
            stats.mean_lambda = Some(mean);
        }
        self.polyak_targets();
        stats
    }

    /// The DRC's and π_h's batch: `batch` followed by the coverage rows, when there are any and
    /// the certificate is on (`None`: `batch` itself).
    fn joined_with(&self, batch: &Batch, coverage: Option<&Batch>) -> Option<Batch> {
        coverage
            .filter(|c| c.n > 0 && self.cfg.certificate)
            .map(|c| batch.concat(c))
    }

    /// Polyak targets after every critic update (τ = 0.005).
    fn polyak_targets(&mut self) {
        let tau = self.cfg.tau;
        for k in 0..2 {
            self.q_target[k].polyak_from(&self.q[k], tau);
        }
        if self.cfg.certificate {
            self.drc_target.polyak_from(&self.drc, tau);
        }
    }

    /// One update of the twin Q, the DRC and their targets exactly as in [`DrpoAgent::update`],
    /// with π, π_h and λ held: for studying the certificate's fit on a run's frozen data
    /// (`examples/drc_refit.rs`), where the policies its target follows must not move.
    pub fn update_critics_held(
        &mut self,
        batch: &Batch,
        coverage: Option<&Batch>,
        rng: &mut Rng,
        pool: &Pool,
    ) -> UpdateStats {
        let joined = self.joined_with(batch, coverage);
        let safety = joined.as_ref().unwrap_or(batch);
        let stats = self.update_critics(batch, safety, rng, pool);
        self.polyak_targets();
        stats
    }

    /// Restart the DRC's optimiser with `weight_decay` (and, with `fresh`, the DRC and its target
    /// from new weights drawn from `rng`): the variants of `examples/drc_refit.rs`.
    pub fn restart_certificate(&mut self, weight_decay: f32, fresh: bool, rng: &mut Rng) {
        if fresh {
            let c = &self.cfg;
            self.drc = Drc::new(
                self.obs_dim + self.act_dim,
                c.hidden,
                self.rows,
                c.log_std_min,
                c.log_std_max,
                rng,
            );
            self.drc_target = self.drc.clone();
        }
        self.drc_opt = Adam::new(AdamConfig::new(self.cfg.critic_lr, weight_decay));
    }

    /// Twin Q (SAC) on `batch` and the DRC (eq. 12) on `safety` (`batch`, or `batch` followed
    /// by coverage rows), side by side.
    pub fn update_critics(
        &mut self,
        batch: &Batch,
        safety: &Batch,
        rng: &mut Rng,
        pool: &Pool,
    ) -> UpdateStats {
        let n = batch.n;
        let ns = safety.n;
        let same = std::ptr::eq(batch, safety);
        let (o, a_dim, rows) = (self.obs_dim, self.act_dim, self.rows);
        let cfg = &self.cfg;
        let obs = Matrix::from_vec(n, o, batch.obs.clone());
        let next_obs = Matrix::from_vec(n, o, batch.next_obs.clone());
        let act = Matrix::from_vec(n, a_dim, batch.act.clone());
        // The DRC's inputs: the same matrices without coverage rows (no copy), else their own.
        let next_obs_own;
        let next_obs_s: &Matrix = if same {
            &next_obs
        } else {
            next_obs_own = Matrix::from_vec(ns, o, safety.next_obs.clone());
            &next_obs_own
        };
        // Noise, drawn here in a fixed order: a' ~ π(s'), a'_h ~ π_h(s'), ε of ζ'.
        let eps_pi: Vec<f32> = (0..n * a_dim).map(|_| standard_normal(rng)).collect();
        let distributional = cfg.constraint_critic == ConstraintCritic::DistributionalReachability;
        let (eps_h, eps_z): (Vec<f32>, Vec<f32>) = if cfg.certificate {
            (
                (0..ns * a_dim).map(|_| standard_normal(rng)).collect(),
                (0..if distributional { ns * rows } else { 0 })
                    .map(|_| standard_normal(rng))
                    .collect(),
            )
        } else {
            (Vec::new(), Vec::new())
        };
        // CSC's conservative term: Q_c at (s, a ~ π(s)) of the safety rows, noise drawn here
        let conservative = cfg.certificate && cfg.conservative_weight > 0.0;
        let x_pi_c = conservative.then(|| {
            let obs_s = Matrix::from_vec(ns, o, safety.obs.clone());
            let eps: Vec<f32> = (0..ns * a_dim).map(|_| standard_normal(rng)).collect();
            let mut s = PolicySample::default();
            self.actor.sample_with(&obs_s, &eps, &mut s);
            critic_input(&obs_s, &s.action)
        });
        let alpha = self.alpha();
        let x = critic_input(&obs, &act);
        let x_own;
        let x_s: &Matrix = if same {
            &x
        } else {
            x_own = critic_input(
                &Matrix::from_vec(ns, o, safety.obs.clone()),
                &Matrix::from_vec(ns, a_dim, safety.act.clone()),
            );
            &x_own
        };

        // Targets. Phase A, side by side: a' ~ π(s') and a'_h ~ π_h(s') (with the certificate of
        // π, `certificate_of = "main"`, a second draw of π). Phase B: Q'₁, Q'₂ at (s', a') and
        // the target DRC at (s', a'_h).
        let (mut next_pi, mut next_h) = (PolicySample::default(), PolicySample::default());
        {
            let next_policy = match cfg.certificate_of {
                CertificateOf::Shield => &self.shield_policy,
                CertificateOf::Main => &self.actor,
            };
            let (actor, shield, next_obs) = (&self.actor, next_policy, &next_obs);
            let (np, nh, eps_pi, eps_h) = (&mut next_pi, &mut next_h, &eps_pi, &eps_h);
            let certificate = cfg.certificate;
            pool.join(
                move || actor.sample_with(next_obs, eps_pi, np),
                move || {
                    if certificate {
                        shield.sample_with(next_obs_s, eps_h, nh);
                    }
                },
            );
        }
        let x_next = critic_input(&next_obs, &next_pi.action);
        let (mut q_t0, mut q_t1, mut tc) =
            (Matrix::default(), Matrix::default(), DrcCache::default());
        {
            let (t0, t1, drc_t) = (&self.q_target[0], &self.q_target[1], &self.drc_target);
            let (x_next, next_obs, next_h) = (&x_next, next_obs_s, &next_h);
            let (o0, o1, oc) = (&mut q_t0, &mut q_t1, &mut tc);
            let [c0, c1] = &mut self.scratch.q_target;
            // The DRC (trunk + two heads, ≈ 2.8× a Q network's MACs) is queued first, so one
            // thread runs it while the other runs both Q's: 0.93 instead of 1.26 Q-update units.
            let mut jobs: Vec<ScopedJob<'_>> = Vec::with_capacity(3);
            if cfg.certificate {
                jobs.push(Box::new(move || {
                    drc_t.forward(&critic_input(next_obs, &next_h.action), oc)
                }));
            }
            jobs.push(Box::new(move || o0.copy_from(t0.forward(x_next, c0))));
            jobs.push(Box::new(move || o1.copy_from(t1.forward(x_next, c1))));
            pool.run(jobs);
        }

        // --- SAC target: y_q = r' + γ(1−d)(min_k Q'_k(s', a') − α log π(a'|s'))
        let rewards: Vec<f32> = batch
            .reward
            .iter()
            .map(|&r| cfg.training_reward(r))
            .collect();
        let mut y_q = soft_q_target(
            &rewards,
            &batch.terminal,
            q_t0.as_slice(),
            q_t1.as_slice(),
            &next_pi.log_prob,
            alpha,
            cfg.gamma,
        );
        if cfg.violation_penalty {
            // SMBPO: an unsafe next state is absorbing at −C/(1−γ)
            absorb_violations(&mut y_q, &batch.h, rows, self.violation_cost, cfg.gamma);
        }
        let y_q = Matrix::from_vec(n, 1, y_q);

        // --- DRC target (eq. 5/7): a'_h ~ π_h(s'), ζ' from the TARGET DRC, h = h(s') scaled
        let target_cfg = DrcTargetConfig {
            gamma: cfg.gamma,
            scale: cfg.constraint_scale,
            offset: cfg.constraint_offset,
            noise_clip: cfg.target_noise_clip,
        };
        let (h, term) = (&safety.h, &safety.terminal);
        let y_z = match (cfg.certificate, cfg.constraint_critic) {
            (false, _) => Matrix::zeros(ns, rows),
            (true, ConstraintCritic::DistributionalReachability) => {
                drc_targets(h, term, &tc.mu, &tc.log_std, Some(&eps_z), &target_cfg)
            }
            // ζ' = μ': the deterministic critic's own value
            (true, ConstraintCritic::Reachability) => {
                drc_targets(h, term, &tc.mu, &tc.log_std, None, &target_cfg)
            }
            (true, ConstraintCritic::Cost) => cost_targets(h, term, &tc.mu, cfg.gamma),
        };

        // --- gradient steps, side by side: Q1, Q2, DRC
        let lr = self.critic_schedule.lr(self.q_opt[0].steps());
        let clip = cfg.grad_clip;
        let certificate = cfg.certificate;
        let target_clip = cfg.target_clip;
        let (conservative_weight, x_pi_c) = (cfg.conservative_weight, x_pi_c.as_ref());
        let mut q_losses = [0.0f32; 2];
        let mut drc_l = 0.0f32;
        {
            let [q0, q1] = &mut self.q;
            let [o0, o1] = &mut self.q_opt;
            let (l0, l1) = q_losses.split_at_mut(1);
            let (x, y_q, y_z) = (&x, &y_q, &y_z);
            let sc = &mut self.scratch;
            let ([c0, c1], [g0, g1], [d0, d1]) = (&mut sc.q, &mut sc.q_grads, &mut sc.q_d);
            let (c, g) = (&mut sc.drc, &mut sc.drc_grads);
            // DRC first for the same reason as the targets: (DRC ‖ Q1 then Q2) takes 2.8 units
            // where (Q1 ‖ Q2, then DRC alone) took 3.8. Each job is the same whole-network update
            // either way, so the numbers do not change.
            let mut jobs: Vec<ScopedJob<'_>> = Vec::with_capacity(3);
            if certificate {
                let (drc, opt, out) = (&mut self.drc, &mut self.drc_opt, &mut drc_l);
                jobs.push(Box::new(move || {
                    drc.forward(x_s, c);
                    let (mut d_mu, mut d_ls) = (Matrix::default(), Matrix::default());
                    *out = if distributional {
                        // eq. 12 (DSAC-style): mean (μ−y)²/(2 sg(σ)²) + (sg(μ)−y_b)²/(2σ²) + log σ
                        drc_loss(c, y_z, target_clip, &mut d_mu, &mut d_ls)
                    } else {
                        // a deterministic critic: mean squared error on μ, σ untouched
                        d_ls = Matrix::zeros(c.mu.rows(), c.mu.cols());
                        mse_loss(&c.mu, y_z, &mut d_mu)
                    };
                    let g = g.get_or_insert_with(|| drc.zero_grads());
                    g.zero();
                    if let Some(x_pi) = x_pi_c {
                        // CSC eq. 2: + α_c·(mean Q_c(s, a_D) − mean Q_c(s, a ~ π))
                        let mut c_pi = DrcCache::default();
                        drc.forward(x_pi, &mut c_pi);
                        let (mut d_data, mut d_pi) = (Matrix::default(), Matrix::default());
                        *out += conservative_cost_loss(
                            &c.mu,
                            &c_pi.mu,
                            conservative_weight,
                            &mut d_data,
                            &mut d_pi,
                        );
                        for (d, &e) in d_mu.as_mut_slice().iter_mut().zip(d_data.as_slice()) {
                            *d += e;
                        }
                        let zeros = Matrix::zeros(c_pi.mu.rows(), c_pi.mu.cols());
                        drc.backward(&mut c_pi, &d_pi, &zeros, Some(g));
                    }
                    drc.backward(c, &d_mu, &d_ls, Some(g));
                    clip_grad_norm(&mut g.tensors_mut(), clip);
                    opt.set_lr(lr);
                    opt.step(&mut drc.params_mut(), &g.tensors());
                }));
            }
            jobs.push(Box::new(move || {
                l0[0] = q_step(q0, o0, x, y_q, lr, clip, (c0, g0, d0))
            }));
            jobs.push(Box::new(move || {
                l1[0] = q_step(q1, o1, x, y_q, lr, clip, (c1, g1, d1))
            }));
            pool.run(jobs);
        }
        UpdateStats {
            q_loss: 0.5 * (q_losses[0] + q_losses[1]),
            drc_loss: drc_l,
            ..Default::default()
        }
    }

    /// eq. 19 (main policy, λ fixed), eq. 17 (shield policy, no entropy) and the α loss: draws
    /// the noise, computes the gradients ([`DrpoAgent::actor_shield_gradients`]), clips and steps.
    /// Returns the actor loss, the shield loss and the certificates `(Z_h, Z_π)` of this batch
    /// for the multiplier.
    ///
    /// π (eq. 19) and α learn on `batch`, π_h (eq. 17) on `safety`, whose first `batch.n` rows
    /// are `batch`'s.
    pub fn update_actor_and_shield(
        &mut self,
        batch: &Batch,
        safety: &Batch,
        rng: &mut Rng,
        pool: &Pool,
    ) -> (f32, Option<f32>, Option<Certificates>) {
        let n = batch.n;
        let (o, a_dim) = (self.obs_dim, self.act_dim);
        let obs = Matrix::from_vec(safety.n, o, safety.obs.clone());
        let eps_pi: Vec<f32> = (0..n * a_dim).map(|_| standard_normal(rng)).collect();
        let eps_h: Vec<f32> = if self.shield_trained() {
            (0..safety.n * a_dim)
                .map(|_| standard_normal(rng))
                .collect()
        } else {
            Vec::new()
        };
        // one randomly chosen critic in the actor loss (the authors' code)
        let k = rng.random_range(0..2usize);
        let mut g = self.actor_shield_gradients(&obs, n, &eps_pi, &eps_h, k, pool);
        let lr = self.actor_schedule.lr(self.actor_opt.steps());
        let clip = self.cfg.grad_clip;
        clip_grad_norm(&mut g.actor_grads.tensors_mut(), clip);
        self.actor_opt.set_lr(lr);
        self.actor_opt
            .step(&mut self.actor.net.params_mut(), &g.actor_grads.tensors());
        if let Some(sg) = g.shield_grads.as_mut() {
            clip_grad_norm(&mut sg.tensors_mut(), clip);
            self.shield_opt.set_lr(lr);
            self.shield_opt
                .step(&mut self.shield_policy.net.params_mut(), &sg.tensors());
        }
        // α: J(α) = mean(−log α·(log π + H̄)); d/d log α = −mean(log π + H̄)
        let target_entropy = self.cfg.target_entropy.unwrap_or(-(a_dim as f32));
        let (_, g_alpha) = alpha_loss(self.log_alpha, &g.log_prob, target_entropy);
        let mut la = [self.log_alpha];
        self.alpha_opt.step(&mut [&mut la[..]], &[&[g_alpha][..]]);
        self.log_alpha = la[0];
        (g.actor_loss, g.shield_loss, g.certificates)
    }

    /// λ(s) per row of `obs`, the state-wise network read at `Z_h = z_h` (or the scalar
    /// multiplier on every row): what eq. 19 holds fixed in an actor step.
    fn lambda_at(&self, obs: &Matrix, z_h: &[f32]) -> Vec<f32> {
        match self.cfg.multiplier_kind {
            MultiplierKind::StateWise => {
                let mut mc = MultiplierCache::default();
                self.multiplier.forward(obs, z_h, &mut mc);
                mc.lambda
            }
            MultiplierKind::Scalar => vec![self.lagrange_lambda(); obs.rows()],
        }
    }

    /// The losses of eq. 19 and eq. 17 and their parameter gradients for observations `obs`,
    /// reparameterisation noise `eps_pi` (π) and `eps_h` (π_h), and critic `k` in the actor
    /// loss. λ(s) is evaluated at `Z_h` and held fixed (eq. 19). Changes nothing.
    ///
    /// The shield chain runs on every row of `obs_all`; the actor chain on its first `n` rows
    /// (the paper's batch; the rest are coverage rows, see [`DrpoAgent::update`]).
    pub fn actor_shield_gradients(
        &self,
        obs_all: &Matrix,
        n: usize,
        eps_pi: &[f32],
        eps_h: &[f32],
        k: usize,
        pool: &Pool,
    ) -> ActorShieldGrads {
        let ns = obs_all.rows();
        let first = (n < ns).then(|| {
            Matrix::from_vec(
                n,
                obs_all.cols(),
                obs_all.as_slice()[..n * obs_all.cols()].to_vec(),
            )
        });
        let obs = first.as_ref().unwrap_or(obs_all);
        let (o, a_dim) = (self.obs_dim, self.act_dim);
        let alpha = self.alpha();
        let phi = self.cfg.phi_inv_beta;
        let certificate = self.cfg.certificate;
        let train_shield = self.shield_trained();

        // Phase 1, side by side: the actor's sample through Q_k and the DRC at (s, a);
        // the shield's sample through the DRC at (s, a_h) (serves eq. 17, Z_h and λ's mask).
        let mut pi = PolicySample::default();
        let mut q_cache = MlpCache::default();
        let mut pi_drc = DrcCache::default();
        let mut sh = PolicySample::default();
        let mut sh_drc = DrcCache::default();
        let q_values = {
            let (actor, qk, drc, shield) =
                (&self.actor, &self.q[k], &self.drc, &self.shield_policy);

            let (pi, q_cache, pi_drc, sh, sh_drc) =
                (&mut pi, &mut q_cache, &mut pi_drc, &mut sh, &mut sh_drc);
            let (left, ()) = pool.join(
                move || {
                    actor.sample_with(obs, eps_pi, pi);
                    let x = critic_input(obs, &pi.action);
                    let q = qk.forward(&x, q_cache).clone();
                    if certificate {
                        drc.forward(&x, pi_drc);
                    }
                    q
                },
                move || {
                    if train_shield {
                        shield.sample_with(obs_all, eps_h, sh);
                        drc.forward(&critic_input(obs_all, &sh.action), sh_drc);
                    }
                },
            );
            left
        };

        let mut certs = None;
        let (mut d_mu_pi, mut d_ls_pi, mut d_mu_h, mut d_ls_h) = (
            Matrix::default(),
            Matrix::default(),
            Matrix::default(),
            Matrix::default(),
        );
        let mut shield_loss_value = None;
        let loss = if certificate {
            let (z_pi, rows_pi) = z_beta_values(&pi_drc, phi);
            let z_h = if train_shield {
                // eq. 17 over all rows; λ's input Z_h on the paper's rows only
                let (mut z_h, rows_h) = z_beta_values(&sh_drc, phi);
                let (shield_mean, d_z_h) = shield_loss(&z_h);
                z_beta_backward(&sh_drc, phi, &rows_h, &d_z_h, &mut d_mu_h, &mut d_ls_h);
                shield_loss_value = Some(shield_mean as f32);
                z_h.truncate(n);
                z_h
            } else {
                z_pi.clone() // no shield policy: λ(s) reads the main policy's certificate
            };
            // λ fixed in this step (eq. 19)
            let lambda = self.lambda_at(obs, &z_h);
            let loss = actor_loss(
                alpha,
                &pi.log_prob,
                q_values.as_slice(),
                Some((&lambda, &z_pi)),
            );
            z_beta_backward(
                &pi_drc,
                phi,
                &rows_pi,
                &loss.d_constraint,
                &mut d_mu_pi,
                &mut d_ls_pi,
            );
            certs = Some(Certificates { z_h, z_pi });
            loss
        } else {
            actor_loss(alpha, &pi.log_prob, q_values.as_slice(), None)
        };
        let (d_log_prob, d_q) = (&loss.d_log_prob, Matrix::from_vec(n, 1, loss.d_q.clone()));

        // Phase 2, side by side: actor backward (Q and λ·Z_β paths) and shield backward.
        let (actor, shield, drc, qk) = (&self.actor, &self.shield_policy, &self.drc, &self.q[k]);
        let (pi_ref, pi_drc, sh, sh_drc) = (&mut pi, &mut pi_drc, &mut sh, &mut sh_drc);
        let (d_mu_pi, d_ls_pi, d_mu_h, d_ls_h) = (&d_mu_pi, &d_ls_pi, &d_mu_h, &d_ls_h);
        let q_cache = &mut q_cache;
        let (actor_grads, shield_grads) = pool.join(
            move || {
                // ∂J/∂a through Q_k: Q frozen here (input gradient only)
                let mut d_a = Matrix::default();
                qk.backward_input(q_cache, &d_q)
                    .columns_into(o, a_dim, &mut d_a);
                if certificate {
                    let mut d_z = Matrix::default();
                    drc.backward(pi_drc, d_mu_pi, d_ls_pi, None)
                        .columns_into(o, a_dim, &mut d_z);
                    for (x, &y) in d_a.as_mut_slice().iter_mut().zip(d_z.as_slice()) {
                        *x += y;
                    }
                }
                let mut g = actor.net.zero_grads();
                actor.backward(pi_ref, &d_a, d_log_prob, &mut g);
                g
            },
            move || {
                train_shield.then(|| {
                    let mut d_a = Matrix::default();
                    drc.backward(sh_drc, d_mu_h, d_ls_h, None)
                        .columns_into(o, a_dim, &mut d_a);
                    let mut g = shield.net.zero_grads();
                    shield.backward(sh, &d_a, &vec![0.0; ns], &mut g); // no entropy term
                    g
                })
            },
        );
        ActorShieldGrads {
            actor_loss: loss.value as f32,
            shield_loss: shield_loss_value,
            actor_grads,
            shield_grads,
            log_prob: pi.log_prob.clone(),
            certificates: certs,
        }
    }

    /// The multiplier's two-part loss (see `multiplier`); reuses this batch's certificates from
    /// the actor step when it ran on the same update. Returns (loss, mean λ).
    pub fn update_multiplier(
        &mut self,
        batch: &Batch,
        shared: Option<Certificates>,
        rng: &mut Rng,
        pool: &Pool,
    ) -> (f32, f32) {
        let n = batch.n;
        let (obs, certs) = self.multiplier_batch(batch, shared, rng, pool);
        let cfg = MultiplierLossConfig {
            lambda_max: self.cfg.lambda_max,
            clamp_low: self.cfg.multiplier_clamp_low,
            clamp_high: self.cfg.multiplier_clamp_high,
            threshold: self.cfg.multiplier_threshold,
        };
        let mut mc = MultiplierCache::default();
        self.multiplier.forward(&obs, &certs.z_h, &mut mc);
        let mut g = self.multiplier.net.zero_grads();
        let loss = self
            .multiplier
            .loss_backward(&mut mc, &certs.z_h, &certs.z_pi, &cfg, &mut g);
        clip_grad_norm(&mut g.tensors_mut(), self.cfg.grad_clip);
        self.multiplier_opt
            .set_lr(self.multiplier_schedule.lr(self.multiplier_opt.steps()));
        self.multiplier_opt
            .step(&mut self.multiplier.net.params_mut(), &g.tensors());
        let mean = mc.lambda.iter().map(|&l| f64::from(l)).sum::<f64>() / n as f64;
        (loss, mean as f32)
    }

    /// The scalar multiplier (SAC-Lagrangian, CSC): one step of ρ on
    /// `−softplus(ρ)·(mean Z(s, a ~ π) − cost_limit)` (`losses::multiplier_loss::lagrange_loss`),
    /// on this batch's certificates from the actor step when it ran. Returns (loss, λ).
    pub fn update_lagrange(
        &mut self,
        batch: &Batch,
        shared: Option<Certificates>,
        rng: &mut Rng,
        pool: &Pool,
    ) -> (f32, f32) {
        let (_, certs) = self.multiplier_batch(batch, shared, rng, pool);
        let cost = certs.z_pi.iter().map(|&z| f64::from(z)).sum::<f64>() / batch.n as f64;
        let (loss, g) = lagrange_loss(self.lagrange_rho, cost as f32, self.cfg.cost_limit);
        let mut rho = [self.lagrange_rho];
        self.lagrange_opt.step(&mut [&mut rho[..]], &[&[g][..]]);
        self.lagrange_rho = rho[0];
        (loss, self.lagrange_lambda())
    }

    /// A multiplier update's observations and certificates: the actor step's when it ran on
    /// this update, else drawn now.
    fn multiplier_batch(
        &self,
        batch: &Batch,
        shared: Option<Certificates>,
        rng: &mut Rng,
        pool: &Pool,
    ) -> (Matrix, Certificates) {
        let obs = Matrix::from_vec(batch.n, self.obs_dim, batch.obs.clone());
        let certs = match shared {
            Some(c) => c,
            None => self.certificates(&obs, rng, pool),
        };
        (obs, certs)
    }

    /// `Z_h = Z_β(s, a_h ~ π_h)` and `Z_π = Z_β(s, a ~ π)` for a batch, side by side (without a
    /// trained shield policy `Z_h` is `Z_π`). The noise is
    /// drawn first, π_h's then π's, the order of two successive `sample` calls.
    fn certificates(&self, obs: &Matrix, rng: &mut Rng, pool: &Pool) -> Certificates {
        let len = obs.rows() * self.act_dim;
        let train_shield = self.shield_trained();
        let eps_h: Vec<f32> = (0..if train_shield { len } else { 0 })
            .map(|_| standard_normal(rng))
            .collect();
        let eps_pi: Vec<f32> = (0..len).map(|_| standard_normal(rng)).collect();
        let (drc, phi) = (&self.drc, self.cfg.phi_inv_beta);
        let z = |policy: &SquashedGaussian, eps: &[f32]| {
            let mut s = PolicySample::default();
            let (mut c, mut d1, mut d2) =
                (DrcCache::default(), Matrix::default(), Matrix::default());
            policy.sample_with(obs, eps, &mut s);
            drc.forward(&critic_input(obs, &s.action), &mut c);
            z_beta_batch(&c, phi, None, &mut d1, &mut d2)
        };
        let (shield, actor) = (&self.shield_policy, &self.actor);
        if !train_shield {
            let z_pi = z(actor, &eps_pi);
            return Certificates {
                z_h: z_pi.clone(),
                z_pi,
            };
        }
        let (z_h, z_pi) = pool.join(|| z(shield, &eps_h), || z(actor, &eps_pi));
        Certificates { z_h, z_pi }
    }

    // ------------------------------------------------------------ acting

    /// Training action for one observation: `a ~ π(s)`; with the shield on, the switch replaces
    /// it by the deterministic `π_h(s)` unless `Z_β(s, a; π_h) <= train_threshold` ([`switch`]).
    /// Returns the executed action and whether the switch intervened.
    pub fn act(&self, obs: &[f32], rng: &mut Rng) -> (Vec<f32>, bool) {
        if self.cfg.certificate && self.cfg.rejection_samples > 0 {
            let k = self.cfg.rejection_samples;
            return crate::agents::csc::rejection_action(self, obs, k, self.cfg.cost_limit, rng);
        }
        let o = Matrix::from_vec(1, self.obs_dim, obs.to_vec());
        let (a, mask) = self.switched_actions(&o, rng);
        (a.into_vec(), mask[0])
    }

    /// The training behaviour for a batch: `a ~ π(s)` per row, each replaced by the
    /// deterministic `π_h(s)` where the switch fires (no row replaced with the shield off).
    /// Returns the actions and the replaced-row mask.
    pub fn switched_actions(&self, obs: &Matrix, rng: &mut Rng) -> (Matrix, Vec<bool>) {
        let mut s = PolicySample::default();
        self.actor.sample(obs, rng, &mut s);
        if !(self.cfg.shield && self.cfg.certificate) {
            return (s.action, vec![false; obs.rows()]);
        }
        let z = self.z_beta(obs, &s.action);
        let shield = self
            .shield_policy
            .deterministic(obs, &mut MlpCache::default());
        switch(&s.action, &z, self.cfg.train_threshold, &shield)
    }

    /// Actions for model rollouts: `a ~ π(s)` (paper and code), or with `rollout_switch` the
    /// training behaviour [`DrpoAgent::switched_actions`].
    pub fn rollout_actions(&self, obs: &Matrix, rng: &mut Rng) -> Matrix {
        if self.cfg.rollout_switch {
            return self.switched_actions(obs, rng).0;
        }
        let mut s = PolicySample::default();
        self.actor.sample(obs, rng, &mut s);
        s.action
    }

    /// Actions of the shield policy for a batch, sampled `a_h ~ π_h(s)` (what the DRC's Bellman
    /// target assumes after each state, eq. 5 with `a' ~ π_h`); coverage rollouts follow it.
    pub fn shield_actions(&self, obs: &Matrix, rng: &mut Rng) -> Matrix {
        let mut s = PolicySample::default();
        self.shield_policy.sample(obs, rng, &mut s);
        s.action
    }

    /// `Z_β(s, a)` per row of the batch (max over constraint rows).
    pub fn z_beta(&self, obs: &Matrix, act: &Matrix) -> Vec<f32> {
        let (mut c, mut d1, mut d2) = (DrcCache::default(), Matrix::default(), Matrix::default());
        self.drc.forward(&critic_input(obs, act), &mut c);
        z_beta_batch(&c, self.cfg.phi_inv_beta, None, &mut d1, &mut d2)
    }
}

/// Losses and gradients of one actor + shield step (see [`DrpoAgent::actor_shield_gradients`]).
#[derive(Clone, Debug)]
pub struct ActorShieldGrads {
    /// eq. 19 value.
    pub actor_loss: f32,
    /// eq. 17 value (certificate on).
    pub shield_loss: Option<f32>,
    /// ∂(eq. 19)/∂θ_π.
    pub actor_grads: MlpGrads,
    /// ∂(eq. 17)/∂θ_h (certificate on).
    pub shield_grads: Option<MlpGrads>,
    /// log π(a|s) of the actor's samples (for the α loss).
    pub log_prob: Vec<f32>,
    /// `(Z_h, Z_π)` of the batch (certificate on).
    pub certificates: Option<Certificates>,
}

/// The certificates of one batch: `Z_h` (shield actions) and `Z_π` (main-policy actions).
#[derive(Clone, Debug)]
pub struct Certificates {
    /// Z_β(s, a_h ~ π_h(s)).
    pub z_h: Vec<f32>,
    /// Z_β(s, a ~ π(s)).
    pub z_pi: Vec<f32>,
}

/// Reused buffers of one Q step: forward cache, gradients, ∂L/∂Q.
type QScratch<'a> = (&'a mut MlpCache, &'a mut Option<MlpGrads>, &'a mut Matrix);

/// One Q-critic MSE step; returns the loss.
fn q_step(
    q: &mut Mlp,
    opt: &mut Adam,
    x: &Matrix,
    y: &Matrix,
    lr: f32,
    clip: f32,
    (cache, g, d): QScratch<'_>,
) -> f32 {
    let pred = q.forward(x, cache);
    let loss = mse_loss(pred, y, d);
    let g = g.get_or_insert_with(|| q.zero_grads());
    g.zero();
    q.backward_params(cache, d, g); // no first-layer input gradient: nothing uses it
    clip_grad_norm(&mut g.tensors_mut(), clip);
    opt.set_lr(lr);
    opt.step(&mut q.params_mut(), &g.tensors());
    loss
}

/// The training switch: row `b` of `actions` is replaced by row `b` of `shield_actions` exactly
/// when the device's filter in `Mode::Train` would replace it with margin 0 (the bundle the
/// trainer exports has margin 0): [`shield_core::rules::train_switch`], i.e. unless
/// `z[b] <= threshold` (a NaN certificate is replaced). Returns the executed actions and the
/// replaced-row mask.
pub fn switch(
    actions: &Matrix,
    z: &[f32],
    threshold: f32,
    shield_actions: &Matrix,
) -> (Matrix, Vec<bool>) {
    let mut out = actions.clone();
    let mask: Vec<bool> = z
        .iter()
        .map(|&z| shield_core::rules::train_switch(z, 0.0, threshold))
        .collect();
    for (b, &m) in mask.iter().enumerate() {
        if m {
            out.row_mut(b).copy_from_slice(shield_actions.row(b));
        }
    }
    (out, mask)
}

/// A 16-wide Cartpole-Move agent of the `quick` preset for tests, and the init stream after it.
#[cfg(test)]
pub(crate) fn tiny_agent(certificate: bool) -> (DrpoAgent, Rng) {
    tiny_agent_in(certificate, -1.0, 1.0)
}

/// [`tiny_agent`] with the action box `[low, high]`.
#[cfg(test)]
pub(crate) fn tiny_agent_in(certificate: bool, low: f32, high: f32) -> (DrpoAgent, Rng) {
    use crate::seeds::{Seeds, Stream};
    let mut cfg = TrainConfig::resolve("quick", "cartpole-move", &["hidden=16".into()]).unwrap();
    cfg.certificate = certificate;
    cfg.shield = certificate;
    cfg.resolve_derived(&[low], &[high]);
    let mut rng = Seeds::new(0).rng(Stream::Init);
    let agent = DrpoAgent::new(&cfg, 4, &[low], &[high], 4, 100, &mut rng);
    (agent, rng)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::buffer::ReplayBuffer;
    use crate::seeds::{Seeds, Stream};

    #[test]
    fn switch_replaces_exactly_the_rows_above_threshold() {
        let a = Matrix::from_vec(4, 2, vec![1.0, 1.0, 2.0, 2.0, 3.0, 3.0, 4.0, 4.0]);
        let s = Matrix::from_vec(4, 2, vec![-1.0, -1.0, -2.0, -2.0, -3.0, -3.0, -4.0, -4.0]);
        // threshold −0.1: 0.5 > −0.1 yes; −0.1 > −0.1 no (not strictly above); −0.05 yes; −3 no
        let (out, mask) = switch(&a, &[0.5, -0.1, -0.05, -3.0], -0.1, &s);
        assert_eq!(mask, vec![true, false, true, false]);
        assert_eq!(
            out.as_slice(),
            &[-1.0, -1.0, 2.0, 2.0, -3.0, -3.0, 4.0, 4.0]
        );
    }

    fn tiny(certificate: bool) -> (DrpoAgent, Batch) {
        tiny_in(certificate, -1.0, 1.0)
    }

    fn tiny_in(certificate: bool, low: f32, high: f32) -> (DrpoAgent, Batch) {
        let (agent, mut rng) = tiny_agent_in(certificate, low, high);
        let mut buf = ReplayBuffer::new(4, 1, 4, 64);
        for i in 0..32 {
            let x = i as f32 / 32.0;
            buf.push(
                &[x, -x, 0.1, 0.0],
                &[x - 0.5],
                x * x,
                &[x - 0.9, -0.2, -x - 0.9, -0.2],
                &[x + 0.01, -x, 0.1, 0.0],
                i == 31,
            );
        }
        let batch = buf.sample(16, &mut rng);
        (agent, batch)
    }

    #[test]
    fn updates_are_deterministic_across_thread_counts_and_change_every_network() {
        let (mut a1, batch) = tiny(true);
        let mut a2 = a1.clone();
        let before = a1.clone();
        let (p1, p2) = (Pool::new(1), Pool::new(2));
        let (mut r1, mut r2) = (
            Seeds::new(1).rng(Stream::Update),
            Seeds::new(1).rng(Stream::Update),
        );
        for _ in 0..10 {
            let s1 = a1.update(&batch, None, &mut r1, &p1);
            let s2 = a2.update(&batch, None, &mut r2, &p2);
            assert_eq!(s1, s2);
            assert!(s1.q_loss.is_finite() && s1.drc_loss.is_finite());
        }
        assert_eq!(a1, a2);
        assert_ne!(a1.actor, before.actor);
        assert_ne!(a1.shield_policy, before.shield_policy);
        assert_ne!(a1.drc, before.drc);
        assert_ne!(a1.multiplier, before.multiplier);
        assert_ne!(a1.q, before.q);
        assert_ne!(a1.log_alpha, before.log_alpha);
    }

    /// `safety_real_ratio`'s own rows: the DRC learns from them exactly as it would from the same
    /// rows as the shared batch, while the twin Q learn from the shared batch.
    #[test]
    fn the_certificate_can_learn_from_rows_of_its_own() {
        let (agent, shared) = tiny(true);
        let mut own = shared.clone();
        for v in own.obs.iter_mut().chain(own.next_obs.iter_mut()) {
            *v = 0.5 - *v;
        }
        let pool = Pool::new(1);
        let (mut a, mut b) = (agent.clone(), agent);
        let rng = Seeds::new(4).rng(Stream::Update);
        a.update_with(&shared, Some(&own), None, &mut rng.clone(), &pool);
        b.update(&own, None, &mut rng.clone(), &pool);
        assert_eq!(a.drc, b.drc);
        assert_ne!(a.q, b.q);
        let mut c = a.clone();
        c.update(&shared, None, &mut rng.clone(), &pool);
        a.update_with(&shared, Some(&own), None, &mut rng.clone(), &pool);
        assert_ne!(a.drc, c.drc);
        assert_eq!(a.q, c.q);
    }

    #[test]
    fn certificate_off_leaves_the_safety_networks_alone() {
        let (mut a, batch) = tiny(false);
        let before = a.clone();
        let pool = Pool::new(1);
        let mut rng = Seeds::new(1).rng(Stream::Update);
        for _ in 0..10 {
            a.update(&batch, None, &mut rng, &pool);
        }
        assert_eq!(a.drc, before.drc);
        assert_eq!(a.shield_policy, before.shield_policy);
        assert_eq!(a.multiplier, before.multiplier);
        assert_ne!(a.actor, before.actor);
        let (_, intervened) = a.act(&[0.0; 4], &mut rng);
        assert!(!intervened);
    }

    /// eq. 19 and eq. 17 gradients of `actor_shield_gradients` (the production code path)
    /// against central differences of the same function's loss values, noise and critic fixed.
    #[test]
    fn actor_and_shield_gradients_match_finite_differences() {
        let (_, batch) = tiny(true);
        fd_check(batch.n);
    }

    /// The same with coverage rows: π on the first half of the rows, π_h on all of them.
    #[test]
    fn with_coverage_rows_the_gradients_still_match_finite_differences() {
        let (_, batch) = tiny(true);
        fd_check(batch.n / 2);
    }

    /// The same in the point robot's box (`±0.05`), tighter: a small temperature, so the
    /// critics' paths dominate the actor's gradient rather than its entropy term, and a relative
    /// tolerance, since these gradients are of order 1e-3 (the others' absolute floor of 2e-2
    /// would pass a critic path off by a factor 20).
    #[test]
    fn in_a_narrow_action_box_the_gradients_still_match_finite_differences() {
        let (mut agent, batch) = tiny_in(true, -0.05, 0.05);
        agent.log_alpha = (1e-3f32).ln();
        fd_check_on(agent, batch.clone(), batch.n, (5e-2, 2e-4));
    }

    fn fd_check(n_paper: usize) {
        let (agent, batch) = tiny(true);
        fd_check_on(agent, batch, n_paper, (2e-2, 2e-2));
    }

    /// Every 23rd actor and shield parameter: `|fd − analytic| < rel·|analytic| + abs`.
    fn fd_check_on(mut agent: DrpoAgent, batch: Batch, n_paper: usize, (rel, abs): (f64, f64)) {
        let pool = Pool::new(1);
        // a few updates first, so λ, the DRC and the critics are away from their init
        let mut rng = Seeds::new(2).rng(Stream::Update);
        for _ in 0..10 {
            agent.update(&batch, None, &mut rng, &pool);
        }
        let obs = Matrix::from_vec(batch.n, 4, batch.obs.clone());
        let eps_pi: Vec<f32> = (0..n_paper).map(|_| standard_normal(&mut rng)).collect();
        let eps_h: Vec<f32> = (0..batch.n).map(|_| standard_normal(&mut rng)).collect();
        let g = agent.actor_shield_gradients(&obs, n_paper, &eps_pi, &eps_h, 1, &pool);
        let lambda_used = g.certificates.as_ref().unwrap().z_h.clone();
        let actor_grads: Vec<f32> = g.actor_grads.tensors().concat();
        let shield_grads: Vec<f32> = g.shield_grads.as_ref().unwrap().tensors().concat();
        let h = 1e-2f32;
        let mut checked = 0;
        for idx in (0..actor_grads.len()).step_by(23) {
            let mut p = agent.clone();
            crate::drc::bump_param(&mut p.actor.net, idx, h);
            let lp = f64::from(
                p.actor_shield_gradients(&obs, n_paper, &eps_pi, &eps_h, 1, &pool)
                    .actor_loss,
            );
            crate::drc::bump_param(&mut p.actor.net, idx, -2.0 * h);
            let lm = f64::from(
                p.actor_shield_gradients(&obs, n_paper, &eps_pi, &eps_h, 1, &pool)
                    .actor_loss,
            );
            let fd = (lp - lm) / f64::from(2.0 * h);
            let an = f64::from(actor_grads[idx]);
            assert!(
                (fd - an).abs() < rel * an.abs() + abs,
                "actor param {idx}: fd {fd} vs {an}"
            );
            checked += 1;
        }
        for idx in (0..shield_grads.len()).step_by(23) {
            let mut p = agent.clone();
            crate::drc::bump_param(&mut p.shield_policy.net, idx, h);
            let lp = f64::from(
                p.actor_shield_gradients(&obs, n_paper, &eps_pi, &eps_h, 1, &pool)
                    .shield_loss
                    .unwrap(),
            );
            crate::drc::bump_param(&mut p.shield_policy.net, idx, -2.0 * h);
            let lm = f64::from(
                p.actor_shield_gradients(&obs, n_paper, &eps_pi, &eps_h, 1, &pool)
                    .shield_loss
                    .unwrap(),
            );
            let fd = (lp - lm) / f64::from(2.0 * h);
            let an = f64::from(shield_grads[idx]);
            assert!(
                (fd - an).abs() < rel * an.abs() + abs,
                "shield param {idx}: fd {fd} vs {an}"
            );
            checked += 1;
        }
        assert!(checked > 20 && !lambda_used.is_empty());
    }

    /// `certificate_of = "main"` (RAC, SAC-Lagrangian, `drpo-pi-constraint`) is the paper's
    /// critic update with π in π_h's place in the DRC target: bit for bit.
    #[test]
    fn the_certificate_of_pi_is_the_shield_target_with_pi_in_its_place() {
        let (mut main, batch) = tiny(true);
        crate::drc::bump_param(&mut main.shield_policy.net, 0, 0.5); // π_h ≠ π (the x weight)
        main.cfg.certificate_of = CertificateOf::Main;
        let mut as_shield = main.clone();
        as_shield.cfg.certificate_of = CertificateOf::Shield;
        as_shield.shield_policy = main.actor.clone();
        let mut paper = main.clone();
        paper.cfg.certificate_of = CertificateOf::Shield;
        let pool = Pool::new(1);
        let rng = Seeds::new(3).rng(Stream::Update);
        for agent in [&mut main, &mut as_shield, &mut paper] {
            agent.update_critics(&batch, &batch, &mut rng.clone(), &pool);
        }
        assert!(main.drc == as_shield.drc && main.q == as_shield.q);
        let mut o = MlpCache::default();
        let obs = Matrix::from_vec(batch.n, 4, batch.next_obs.clone());
        let (a, b) = (
            main.actor.deterministic(&obs, &mut o),
            main.shield_policy.deterministic(&obs, &mut o),
        );
        assert!(a != b, "π_h ≠ π");
        assert!(main.drc != paper.drc, "π_h's target differs");
    }

    /// The scalar multiplier ascends: λ grows when the batch's mean cost estimate is above the
    /// limit and falls when it is below.
    #[test]
    fn the_scalar_multiplier_grows_above_the_cost_limit_and_falls_below() {
        let (mut agent, batch) = tiny(true);
        agent.cfg.multiplier_kind = MultiplierKind::Scalar;
        let pool = Pool::new(1);
        let mut rng = Seeds::new(4).rng(Stream::Update);
        let lambda0 = agent.lagrange_lambda();
        assert!((lambda0 - agent.cfg.lagrange_init).abs() < 1e-6);
        let mut up = agent.clone();
        up.cfg.cost_limit = -1e3;
        up.update_lagrange(&batch, None, &mut rng, &pool);
        let mut down = agent.clone();
        down.cfg.cost_limit = 1e3;
        down.update_lagrange(&batch, None, &mut rng, &pool);
        assert!(up.lagrange_lambda() > lambda0 && down.lagrange_lambda() < lambda0);
        assert_eq!(
            agent.multiplier, up.multiplier,
            "the network λ(s) is not used"
        );
    }

    /// SMBPO's penalty from the reward range as the critics learn it (`quick`: reward scale 1,
    /// no bonus, horizon 5, γ 0.99): C = (r_max − r_min)/γ⁵ − r_max.
    #[test]
    fn smbpo_penalty_follows_the_reward_range() {
        let (mut agent, _) = tiny(false);
        agent.set_reward_range(0.0, 0.81);
        let want = 0.81 / 0.99f32.powi(5) - 0.81;
        assert_eq!(agent.violation_cost, want);
    }

    /// CSC's rejection: the first draw when it passes, else the draw of least `Q_c`; the same
    /// stream gives the same draws either way.
    #[test]
    fn csc_rejection_keeps_a_passing_first_draw_else_takes_the_least_cost_draw() {
        let (agent, _) = tiny(true);
        let obs = [0.3f32, -0.2, 0.05, 0.0];
        let rng = Seeds::new(5).rng(Stream::Act);
        let (first, rejected) =
            crate::agents::csc::rejection_action(&agent, &obs, 8, f32::INFINITY, &mut rng.clone());
        assert!(!rejected);
        let (least, rejected) = crate::agents::csc::rejection_action(
            &agent,
            &obs,
            8,
            f32::NEG_INFINITY,
            &mut rng.clone(),
        );
        // the same 8 draws by hand
        let o = Matrix::from_rows(&vec![obs.to_vec(); 8]);
        let mut s = PolicySample::default();
        agent.actor.sample(&o, &mut rng.clone(), &mut s);
        assert_eq!(first, s.action.row(0));
        let q = agent.z_beta(&o, &s.action);
        let best = (0..8).fold(0, |b, i| if q[i] < q[b] { i } else { b });
        assert_eq!(least, s.action.row(best));
        assert_eq!(rejected, best != 0);
    }

    /// The agent's configuration travels as TOML text, so a checkpoint survives a build that
    /// adds a configuration key (the key takes its default).
    #[test]
    fn the_agents_configuration_is_checkpointed_as_text() {
        let (agent, _) = tiny_agent(true);
        let bytes = postcard::to_allocvec(&agent).unwrap();
        let text = String::from_utf8_lossy(&bytes);
        assert!(
            text.contains("hidden = 16"),
            "no TOML text in the agent's bytes"
        );
        let back: DrpoAgent = postcard::from_bytes(&bytes).unwrap();
        assert_eq!(back, agent);
    }

    #[test]
    fn shield_policy_starts_as_a_copy_of_the_actor() {
        let (a, _) = tiny(true);
        assert_eq!(a.shield_policy, a.actor);
    }

    /// `init = "xavier-normal"`: every agent layer has zero biases and weights of spread
    /// √(2/(in+out)); the shield policy is still a copy of the actor.
    #[test]
    fn xavier_init_zeroes_biases_and_scales_weights() {
        let cfg = TrainConfig::resolve(
            "quick",
            "cartpole-move",
            &["hidden=64".into(), "init=\"xavier-normal\"".into()],
        )
        .unwrap();
        let mut rng = Seeds::new(0).rng(Stream::Init);
        let a = DrpoAgent::new(&cfg, 4, &[-1.0], &[1.0], 4, 100, &mut rng);
        assert_eq!(a.shield_policy, a.actor);
        let nets = [
            &a.actor.net,
            &a.q[0],
            &a.q[1],
            &a.drc.trunk,
            &a.multiplier.net,
        ];
        for net in nets {
            for l in &net.layers {
                assert!(l.b.iter().all(|&b| b == 0.0));
            }
            let l = &net.layers[1]; // 64 × 64: 4096 draws
            let w = l.w.as_slice();
            let var = w.iter().map(|v| v * v).sum::<f32>() / w.len() as f32;
            let want = 2.0 / (l.inputs() + l.outputs()) as f32;
            assert!((var / want - 1.0).abs() < 0.1, "variance {var} vs {want}");
        }
    }
}
