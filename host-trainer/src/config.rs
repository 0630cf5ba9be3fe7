//! Every knob of a training run in one struct, one doc line each, default beside it.
//!
//! A run's configuration is resolved in layers (CleanRL's `Args`, made layered so presets stay
//! short): [`TrainConfig::default`] ← preset `[defaults]` ← preset `[task.<id>]` ← (for a preset
//! with `base = "..."`, the base preset first) ← `--set key=value` overrides ← derived fields in
//! [`TrainConfig::resolve_derived`]. The resolved struct is written to `config.toml` before step 0.
//!
//! Values follow the authors' code (host-trainer/README-trainer.md); where the paper and the authors' code differ both are
//! knobs (`train_threshold` 0 vs −0.1, `phi_inv_beta` 1 vs 2 for navigation, 5 vs 7 members) and
//! `presets/paper.toml` says which one it uses.

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

/// The `paper` preset (the paper's hyperparameter tables, per task).
pub const PAPER_PRESET: &str = include_str!("../presets/paper.toml");
/// The `quick` preset (small networks and budgets for tests and demos), based on `paper`.
pub const QUICK_PRESET: &str = include_str!("../presets/quick.toml");
/// The `deploy` preset (the paper's schedule, device-sized agent networks, coverage rollouts).
pub const DEPLOY_PRESET: &str = include_str!("../presets/deploy.toml");

/// Which algorithm the loop runs: every id `host-trainer algos` lists, one file each in
/// `crate::agents` (its settings on the shared pipeline: [`crate::agents::configure`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// DRPO: SAC + DRC + shield policy + state-wise multiplier (the paper).
    Drpo,
    /// SAC-Lagrangian: model-free, expected-cost critic, scalar multiplier.
    SacLag,
    /// RAC: model-free, deterministic reachability critic, state-wise multiplier.
    Rac,
    /// The same model-based pipeline with no safety terms (no certificate, no shield, no λ).
    Mbpo,
    /// Safe MBPO: MBPO with absorbing penalised unsafe transitions.
    Smbpo,
    /// Conservative safety critics: SAC-Lagrangian with a conservative cost critic and rejection.
    Csc,
    /// PPO-Lagrangian (on-policy).
    PpoLag,
    /// CPO (on-policy).
    Cpo,
    /// Ablation: no uncertainty, no shield.
    DrpoVanilla,
    /// Ablation: the distributional certificate, no shield.
    DrpoUncertaintyOnly,
    /// Ablation: the shield, no uncertainty.
    DrpoShieldOnly,
    /// Ablation: the constraint on `Z_β(·; π)`.
    DrpoPiConstraint,
}

impl Algo {
    /// Every algorithm, in `host-trainer algos`' order.
    pub const ALL: [Algo; 12] = [
        Algo::Drpo,
        Algo::SacLag,
        Algo::Rac,
        Algo::Mbpo,
        Algo::Smbpo,
        Algo::Csc,
        Algo::PpoLag,
        Algo::Cpo,
        Algo::DrpoVanilla,
        Algo::DrpoUncertaintyOnly,
        Algo::DrpoShieldOnly,
        Algo::DrpoPiConstraint,
    ];

    /// The id `--algo` takes.
    pub fn name(self) -> &'static str {
        match self {
            Algo::Drpo => "drpo",
            Algo::SacLag => "sac-lag",
            Algo::Rac => "rac",
            Algo::Mbpo => "mbpo",
            Algo::Smbpo => "smbpo",
            Algo::Csc => "csc",
            Algo::PpoLag => "ppo-lag",
            Algo::Cpo => "cpo",
            Algo::DrpoVanilla => "drpo-vanilla",
            Algo::DrpoUncertaintyOnly => "drpo-uncertainty-only",
            Algo::DrpoShieldOnly => "drpo-shield-only",
            Algo::DrpoPiConstraint => "drpo-pi-constraint",
        }
    }
}

impl std::str::FromStr for Algo {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> Result<Self> {
        Algo::ALL
            .into_iter()
            .find(|a| a.name() == s)
            .with_context(|| {
                let known: Vec<&str> = Algo::ALL.iter().map(|a| a.name()).collect();
                format!("unknown algorithm {s:?}; known: {}", known.join(", "))
            })
    }
}

impl std::fmt::Display for Algo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What the constraint critic (the DRC network) learns.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ConstraintCritic {
    /// DRPO's distributional reachability certificate: Gaussian `Q_h`, eq. 5 target with a
    /// sampled `ζ'`, eq. 12 loss.
    DistributionalReachability,
    /// A deterministic reachability critic: the mean head alone, eq. 5 target with `ζ' = μ'`,
    /// mean squared error (RAC; the ablations without uncertainty).
    Reachability,
    /// An expected discounted cost critic, `c = 1` at a violation (SAC-Lagrangian, CSC).
    Cost,
}

/// Whose future the certificate describes: the next action of its Bellman target.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CertificateOf {
    /// `a' ~ π_h(s')`: `Z_β(·; π_h)` (the paper).
    Shield,
    /// `a' ~ π(s')`: `Z_β(·; π)` (RAC, SAC-Lagrangian, the `drpo-pi-constraint` ablation).
    Main,
}

/// The multiplier of the actor's constraint.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MultiplierKind {
    /// A network λ(s) (DRPO, RAC).
    StateWise,
    /// One scalar λ = softplus(ρ) ≥ 0 (SAC-Lagrangian, CSC).
    Scalar,
}

/// How the agent's networks are initialised.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Init {
    /// PyTorch's `nn.Linear` default (uniform `±1/√in`, weights and biases).
    TorchDefault,
    /// Xavier-normal weights, zero biases (the authors' agent networks).
    XavierNormal,
}

/// The full configuration of one training run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    // ---- run ----
    /// Task id as `tasks::TaskId` spells it (`cartpole-move`, `quadrotor`, ...).
    pub task: String,
    /// Algorithm id (`host-trainer algos`); its defining settings are applied after the
    /// preset and `--set` layers ([`crate::agents::configure`]).
    pub algo: Algo,
    /// Master seed; every random stream is derived from it (see `seeds`).
    pub seed: u64,
    /// Worker threads of the nn pool (results depend on it only through summation order: none).
    pub threads: usize,
    /// Name of the preset this config was resolved from (informational).
    pub preset: String,

    // ---- budget ----
    /// Training episodes (the authors' "epochs"): each is `steps_per_episode` real steps.
    pub episodes: usize,
    /// Real environment steps per training episode; the task resets inside it on termination.
    pub steps_per_episode: usize,
    /// Evaluation episodes after each training episode (shield-core line search on the f32 bundle).
    pub eval_episodes: usize,
    /// Steps cap of one evaluation episode (0: the task's `max_steps`).
    pub eval_max_steps: usize,
    /// Random-action warm-up steps at the start of training (counted in CTV).
    pub warmup_steps: usize,

    // ---- networks ----
    /// Hidden width of actor, shield policy, twin Q, DRC and multiplier (paper 256).
    pub hidden: usize,
    /// Hidden width of the model ensemble trunk (paper 200).
    pub model_hidden: usize,
    /// Model ensemble members (code 7, paper 5).
    pub model_members: usize,
    /// Elite members used for rollouts (5).
    pub model_elites: usize,
    /// Initialisation of the agent networks (π, π_h, twin Q, DRC, λ); the model keeps PyTorch's.
    pub init: Init,

    // ---- SAC ----
    /// Discount γ for reward and reachability.
    pub gamma: f32,
    /// Polyak rate τ of the target networks.
    pub tau: f32,
    /// Initial temperature α.
    pub init_alpha: f32,
    /// Target entropy; derived from the action box when unset ([`TrainConfig::resolve_derived`]).
    pub target_entropy: Option<f32>,
    /// Temperature learning rate (constant).
    pub alpha_lr: f32,
    /// Squashed-Gaussian policies: log σ lower bound.
    pub policy_log_std_min: f32,
    /// Squashed-Gaussian policies: log σ upper bound.
    pub policy_log_std_max: f32,

    // ---- schedule ----
    /// Batch size of every update.
    pub batch_size: usize,
    /// Fraction of each batch from the real buffer (rest virtual).
    pub real_ratio: f32,
    /// The DRC's batch drawn on its own with this real fraction (unset: the DRC trains on the
    /// twin Q's batch, as in the paper). Model rows carry no usable one-step motion of the
    /// hazard lidar, so more real rows teach the certificate the speed's effect (README-trainer.md,
    /// "The model rows hide the speed").
    pub safety_real_ratio: Option<f32>,
    /// Critic (twin Q + DRC) updates per real step.
    pub critic_updates_per_step: usize,
    /// Actor, shield actor and α update every this many critic updates.
    pub actor_every: usize,
    /// Multiplier update every this many critic updates.
    pub multiplier_every: usize,
    /// Real replay capacity (transitions).
    pub real_capacity: usize,
    /// Virtual (model) replay capacity (transitions).
    pub virtual_capacity: usize,

    // ---- model ----
    /// Refit the model every this many real steps.
    pub model_refit_period: usize,
    /// Gradient steps per refit.
    pub model_refit_steps: usize,
    /// Gradient steps of the FIRST model fit, made when the random warm-up ends (`warmup_steps`);
    /// rollouts and agent updates start right after it (the authors' `model_initial_steps`).
    pub model_initial_steps: usize,
    /// Model batch size.
    pub model_batch_size: usize,
    /// Model learning rate (Adam).
    pub model_lr: f32,
    /// Model weight decay.
    pub model_weight_decay: f32,
    /// Model rollout start states per real step.
    pub rollout_starts: usize,
    /// Model rollout horizon.
    pub rollout_horizon: usize,
    /// Model rollouts act with the training switch (π, replaced by π_h where the certificate
    /// exceeds `train_threshold`) instead of π alone (paper and code: false).
    pub rollout_switch: bool,
    /// Share of the rollout starts drawn from the task's coverage set (`tasks::Task::coverage_reset`,
    /// states spread over the safe set) instead of the real buffer (coverage rollouts; 0: the
    /// paper's rollouts only). Coverage branches feed the certificate where other controllers go.
    pub coverage_share: f32,
    /// Coverage branches take their first this many actions uniformly from the action box (the
    /// broad proposal), then follow the shield policy π_h (sampled).
    pub coverage_proposal_steps: usize,
    /// Coverage rows also join the shield policy's batch (eq. 17), not only the DRC's (eq. 12)
    /// (measured worse on `quick`: README-trainer.md, "Coverage, measured").
    pub coverage_shield: bool,
    /// Coverage branches start in the task's stress set (`Task::stress_reset`, recoverable)
    /// instead of its wider coverage set (`Task::coverage_reset`).
    pub coverage_from_stress: bool,
    /// Coverage branches start at states of the real buffer instead (where the policies drive:
    /// the uniform proposal shows the certificate there what other actions would have done,
    /// which the near-deterministic policies' own actions never show it).
    pub coverage_from_real: bool,
    /// Read the constraint `h` off the observation where the task can (`Task::observed_constraint`:
    /// the navigation tasks' hazard lidar gives the nearest hazard's distance exactly) instead of
    /// learning it with the dynamics model (the paper learns it there; README-trainer.md,
    /// "Navigation").
    pub constraint_from_obs: bool,
    /// With `constraint_from_obs`: the dynamics model also predicts the one-step change of the
    /// observed `h`, and model rollouts take `h(s') = h(s) + Δh` (`h(s)` read off the branch's
    /// observation) instead of reading `h` off the predicted observation, whose sixteen lidar
    /// bins carry no usable one-step change (README-trainer.md, "The model rows hide the speed").
    pub constraint_delta: bool,
    /// Clamp every model rollout's predicted reward and next observation into the range the
    /// real buffer holds (`ReplayBuffer::bounds`; not the coverage branches, which start outside
    /// it on purpose). Off in the paper and by default; measured against Q's runaway in
    /// README-trainer.md, "The critics' runaway".
    pub model_clip: bool,
    /// Clamp only the predicted reward into the real buffer's range (not the observation, whose
    /// clamp also caps the constraint a rollout can predict; README-trainer.md, "The critics'
    /// runaway"). Implied by `model_clip`.
    pub model_clip_reward: bool,
    /// Model rollouts go on through a predicted violation instead of ending the branch there
    /// (its transitions are stored as non-terminal). Real training episodes still end at their
    /// first violation (`terminate_on_violation`), so without this no learner ever sees a state
    /// inside the unsafe set, while evaluation episodes run on through it: there π, π_h and the
    /// certificate act out of their data (README-trainer.md, "Inside the unsafe set"). Off in
    /// the paper and by default.
    pub rollout_through_violations: bool,

    // ---- optimisers ----
    /// Critic (Q and DRC) learning rate at start (cosine schedule).
    pub critic_lr: f32,
    /// Critic learning rate at the end.
    pub critic_lr_end: f32,
    /// Actor and shield-actor learning rate at start.
    pub actor_lr: f32,
    /// Actor and shield-actor learning rate at the end.
    pub actor_lr_end: f32,
    /// Multiplier learning rate at start.
    pub multiplier_lr: f32,
    /// Multiplier learning rate at the end.
    pub multiplier_lr_end: f32,
    /// Adam weight decay of agent networks.
    pub weight_decay: f32,
    /// Gradient-norm clip of agent networks.
    pub grad_clip: f32,

    // ---- DRC ----
    /// Use the distributional reachability certificate (off: no DRC, no λ, no shield).
    pub certificate: bool,
    /// Use the shield switch during training and the line search in evaluation.
    pub shield: bool,
    /// Φ⁻¹(β): quantile multiplier of σ in `Z_β = μ + Φ⁻¹(β)·σ` (eq. 13).
    pub phi_inv_beta: f32,
    /// DRC log σ soft-clamp lower bound.
    pub log_std_min: f32,
    /// DRC log σ soft-clamp upper bound.
    pub log_std_max: f32,
    /// Clamp of ε in the target sample ζ' = μ' + clamp(ε)·σ'.
    pub target_noise_clip: f32,
    /// Clamp of `y − sg(μ)` in y_b (DSAC).
    pub target_clip: f32,
    /// Per-task multiplier of h.
    pub constraint_scale: f32,
    /// Added to (scaled) h where h > 0.
    pub constraint_offset: f32,
    /// Multiplier of the reward.
    pub reward_scale: f32,
    /// Added to every reward.
    pub alive_bonus: f32,

    // ---- switch / line search ----
    /// Training switch threshold on max-row Z_β (paper 0, code −0.1).
    pub train_threshold: f32,
    /// Evaluation line-search threshold.
    pub eval_threshold: f32,
    /// Line-search candidates N (k = 1, (N−1)/N, …, 0).
    pub line_search_n: usize,

    // ---- multiplier ----
    /// λ upper bound λ_max.
    pub lambda_max: f32,
    /// Lower clamp of Z_β in the ascent part of the multiplier loss.
    pub multiplier_clamp_low: f32,
    /// Upper clamp of Z_β in the ascent part.
    pub multiplier_clamp_high: f32,
    /// λ's constraint is `Z_β ≤ multiplier_threshold` (feasibility mask and ascent; paper 0).
    pub multiplier_threshold: f32,

    // ---- the baselines and ablations (crate::agents, one file each) ----
    /// Fit a dynamics model and train on model rollouts (off: model-free, every batch real).
    pub model_based: bool,
    /// What the constraint critic learns (DRPO: the distributional reachability certificate).
    pub constraint_critic: ConstraintCritic,
    /// Whose future the certificate describes (DRPO: the shield policy's).
    pub certificate_of: CertificateOf,
    /// Train the shield policy π_h (eq. 17); off, λ(s) reads `Z(s, a ~ π)` as input and mask.
    pub train_shield_policy: bool,
    /// State-wise λ(s) or one scalar Lagrange multiplier.
    pub multiplier_kind: MultiplierKind,
    /// The scalar multiplier's constraint `mean Q_c(s, a ~ π) ≤ cost_limit` (discounted cost
    /// units), and CSC's rejection threshold on `Q_c(s, a)`.
    pub cost_limit: f32,
    /// Learning rate of the scalar multiplier's ρ (λ = softplus(ρ)).
    pub lagrange_lr: f32,
    /// Initial scalar λ.
    pub lagrange_init: f32,
    /// SMBPO: an unsafe next state is absorbing with the target `−C/(1−γ)`.
    pub violation_penalty: bool,
    /// CSC's α_c: weight of the conservative term on the cost critic (0: none).
    pub conservative_weight: f32,
    /// CSC's rejection: draws of `a ~ π(s)` per training step (0: no rejection).
    pub rejection_samples: usize,
    /// End a training episode at its first violation (the paper's training; off for the
    /// Φ⁻¹(β) sweep, which the paper runs without termination at a violation).
    pub terminate_on_violation: bool,
    /// On-policy training (PPO-Lagrangian): no replay updates; one update on each training
    /// episode's own steps at its end (`agents::on_policy`).
    pub on_policy: bool,
    /// PPO: passes over each episode's steps.
    pub ppo_epochs: usize,
    /// PPO: minibatch rows.
    pub ppo_minibatch: usize,
    /// PPO: clip ε of the probability ratio.
    pub ppo_clip: f32,
    /// GAE's λ.
    pub gae_lambda: f32,
    /// CPO: the trust region δ of the mean KL.
    pub cpo_max_kl: f32,
    /// CPO: damping added to the Fisher-vector product.
    pub cpo_damping: f32,
    /// CPO: conjugate-gradient iterations.
    pub cpo_cg_iters: usize,
    /// CPO: backtracking steps of the line search (factor 0.8 each).
    pub cpo_backtrack_iters: usize,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            task: "cartpole-move".into(),
            algo: Algo::Drpo,
            seed: 0,
            threads: 2,
            preset: "default".into(),
            episodes: 50,
            steps_per_episode: 1000,
            eval_episodes: 10,
            eval_max_steps: 0,
            warmup_steps: 1000,
            hidden: 256,
            model_hidden: 200,
            model_members: 7,
            model_elites: 5,
            init: Init::TorchDefault,
            gamma: 0.99,
            tau: 0.005,
            init_alpha: 1.0,
            target_entropy: None,
            safety_real_ratio: None,
            alpha_lr: 3e-4,
            policy_log_std_min: -6.0,
            policy_log_std_max: 4.0,
            batch_size: 256,
            real_ratio: 0.1,
            critic_updates_per_step: 10,
            actor_every: 2,
            multiplier_every: 5,
            real_capacity: 1_000_000,
            virtual_capacity: 1_000_000,
            model_refit_period: 250,
            model_refit_steps: 1000,
            model_initial_steps: 2000,
            model_batch_size: 256,
            model_lr: 1e-3,
            model_weight_decay: 1e-4,
            rollout_starts: 100,
            rollout_horizon: 10,
            rollout_switch: false,
            coverage_share: 0.0,
            coverage_proposal_steps: 2,
            coverage_shield: false,
            coverage_from_stress: false,
            coverage_from_real: false,
            constraint_from_obs: false,
            constraint_delta: false,
            model_clip: false,
            model_clip_reward: false,
            rollout_through_violations: false,
            critic_lr: 3e-4,
            critic_lr_end: 8e-5,
            actor_lr: 1e-4,
            actor_lr_end: 4e-5,
            multiplier_lr: 3e-4,
            multiplier_lr_end: 1e-5,
            weight_decay: 1e-4,
            grad_clip: 5.0,
            certificate: true,
            shield: true,
            phi_inv_beta: 2.0,
            log_std_min: -4.0,
            log_std_max: 4.0,
            target_noise_clip: 2.0,
            target_clip: 5.0,
            constraint_scale: 1.0,
            constraint_offset: 0.0,
            reward_scale: 1.0,
            alive_bonus: 0.0,
            train_threshold: -0.1,
            eval_threshold: 0.0,
            line_search_n: 10,
            lambda_max: 50.0,
            multiplier_clamp_low: -5.0,
            multiplier_clamp_high: 100.0,
            multiplier_threshold: 0.0,
            model_based: true,
            constraint_critic: ConstraintCritic::DistributionalReachability,
            certificate_of: CertificateOf::Shield,
            train_shield_policy: true,
            multiplier_kind: MultiplierKind::StateWise,
            cost_limit: 0.0,
            lagrange_lr: 3e-4,
            lagrange_init: 1.0,
            violation_penalty: false,
            conservative_weight: 0.0,
            rejection_samples: 0,
            terminate_on_violation: true,
            on_policy: false,
            ppo_epochs: 10,
            ppo_minibatch: 64,
            ppo_clip: 0.2,
            gae_lambda: 0.95,
            cpo_max_kl: 0.01,
            cpo_damping: 0.1,
            cpo_cg_iters: 10,
            cpo_backtrack_iters: 10,
        }
    }
}

/// Parse one preset file: returns (`base` preset name if any, `[defaults]`, `[task.<task>]`).
fn preset_layers(text: &str, name: &str, task: &str) -> Result<(Option<String>, Vec<toml::Table>)> {
    let table: toml::Table =
        toml::from_str(text).with_context(|| format!("preset {name}: not valid TOML"))?;
    let mut base = None;
    let mut layers = Vec::new();
    for (key, value) in &table {
        match (key.as_str(), value) {
            ("base", toml::Value::String(b)) => base = Some(b.clone()),
            ("defaults", toml::Value::Table(_)) | ("task", toml::Value::Table(_)) => {}
            _ => bail!(
                "preset {name}: unexpected top-level key {key:?} (allowed: base, defaults, task)"
            ),
        }
    }
    if let Some(toml::Value::Table(d)) = table.get("defaults") {
        layers.push(d.clone());
    }
    if let Some(toml::Value::Table(tasks)) = table.get("task") {
        if let Some(t) = tasks.get(task) {
            match t {
                toml::Value::Table(t) => layers.push(t.clone()),
                _ => bail!("preset {name}: [task.{task}] must be a table"),
            }
        }
    }
    Ok((base, layers))
}

/// Look up a built-in preset by name, or read it from a path ending in `.toml`.
pub fn preset_text(name: &str) -> Result<String> {
    match name {
        "paper" => Ok(PAPER_PRESET.to_string()),
        "quick" => Ok(QUICK_PRESET.to_string()),
        "deploy" => Ok(DEPLOY_PRESET.to_string()),
        p if p.ends_with(".toml") => {
            std::fs::read_to_string(p).with_context(|| format!("reading preset file {p}"))
        }
        _ => {
            bail!("unknown preset {name:?}; known: paper, quick, deploy, or a path to a .toml file")
        }
    }
}

/// Parse `key=value`; the value is read as a TOML value (`3e-4`, `true`, `"x"`), else a string.
pub fn parse_override(kv: &str) -> Result<(String, toml::Value)> {
    let Some((key, value)) = kv.split_once('=') else {
        bail!("override {kv:?} is not key=value");
    };
    let key = key.trim().replace('-', "_");
    let value = value.trim();
    let parsed = toml::from_str::<toml::Table>(&format!("v = {value}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(value.to_string()));
    Ok((key, parsed))
}

/// Keys of `Option` fields: absent from a serialised default, so known by name.
const OPTIONAL_KEYS: [&str; 2] = ["target_entropy", "safety_real_ratio"];

fn merge_into(config: &mut toml::Table, layer: &toml::Table, source: &str) -> Result<()> {
    for (key, value) in layer {
        if !config.contains_key(key) && !OPTIONAL_KEYS.contains(&key.as_str()) {
            bail!("{source}: unknown config key {key:?}");
        }
        config.insert(key.clone(), value.clone());
    }
    Ok(())
}

/// The range a real-valued config key must lie in (every one: finite).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Allowed {
    /// Any finite number.
    Finite,
    /// Finite and ≥ 0.
    AtLeastZero,
    /// Finite and > 0.
    Positive,
    /// In [0, 1].
    Unit,
    /// In (0, 1].
    UnitPositive,
}

impl Allowed {
    /// Whether `v` is allowed.
    pub fn contains(self, v: f32) -> bool {
        v.is_finite()
            && match self {
                Allowed::Finite => true,
                Allowed::AtLeastZero => v >= 0.0,
                Allowed::Positive => v > 0.0,
                Allowed::Unit => (0.0..=1.0).contains(&v),
                Allowed::UnitPositive => v > 0.0 && v <= 1.0,
            }
    }

    /// The range in words, as the error message says it.
    pub fn describe(self) -> &'static str {
        match self {
            Allowed::Finite => "a finite number",
            Allowed::AtLeastZero => "a finite number >= 0",
            Allowed::Positive => "a finite number > 0",
            Allowed::Unit => "in [0, 1]",
            Allowed::UnitPositive => "in (0, 1]",
        }
    }
}

impl TrainConfig {
    /// Resolve preset + task + overrides into a checked config (derived fields still unset;
    /// call [`TrainConfig::resolve_derived`] once the task's dimensions are known).
    pub fn resolve(preset: &str, task: &str, overrides: &[String]) -> Result<TrainConfig> {
        // Collect the preset chain, base first.
        let mut chain = Vec::new();
        let mut name = preset.to_string();
        loop {
            if chain.len() > 4 {
                bail!("preset {preset}: base chain too deep");
            }
            let text = preset_text(&name)?;
            let (base, layers) = preset_layers(&text, &name, task)?;
            chain.push((name.clone(), layers));
            match base {
                Some(b) => name = b,
                None => break,
            }
        }
        let mut table = toml::Table::try_from(TrainConfig::default())?;
        for (name, layers) in chain.iter().rev() {
            for layer in layers {
                merge_into(&mut table, layer, &format!("preset {name}"))?;
            }
        }
        let mut set = toml::Table::new();
        for kv in overrides {
            let (k, v) = parse_override(kv)?;
            set.insert(k, v);
        }
        merge_into(&mut table, &set, "--set")?;
        table.insert("task".into(), toml::Value::String(task.to_string()));
        table.insert("preset".into(), toml::Value::String(preset.to_string()));
        let mut config: TrainConfig = table
            .try_into()
            .context("config: a value has the wrong type")?;
        // the values as given, then with the algorithm's settings (it may zero knobs it lacks)
        config.validate()?;
        crate::agents::configure(&mut config);
        config.validate()?;
        Ok(config)
    }

    /// Fill fields derived from the task's action box `[act_low, act_high]`: the target
    /// entropy, −1 per action dimension in the policy's squashed `[-1, 1]` units, that is
    /// `Σ_j (ln(half-range_j) − 1)` in the box's units (the log-probabilities carry the box's
    /// Jacobian; for a `[-1, 1]` box this is the usual −dim A).
    pub fn resolve_derived(&mut self, act_low: &[f32], act_high: &[f32]) {
        if self.target_entropy.is_none() {
            let t = act_low
                .iter()
                .zip(act_high)
                .map(|(&l, &h)| (0.5 * (h - l)).ln() - 1.0)
                .sum();
            self.target_entropy = Some(t);
        }
    }

    /// The reward SAC trains on: `reward_scale·r + alive_bonus`, `r` as the task returns it
    /// (the quadrotor task already returns DRPO's `2r + 2`, so its presets use (1, 0)).
    pub fn training_reward(&self, r: f32) -> f32 {
        self.reward_scale * r + self.alive_bonus
    }

    /// Reject values that cannot run, with what to fix: every real-valued key must be finite and
    /// in its range ([`TrainConfig::real_ranges`]), every count that divides or sizes something
    /// at least 1, and the pairs of bounds ordered.
    pub fn validate(&self) -> Result<()> {
        let c = self;
        for (k, v, allowed) in c.real_ranges() {
            if !allowed.contains(v) {
                bail!("config: {k} must be {}, got {v}", allowed.describe());
            }
        }
        let positive = [
            ("episodes", c.episodes),
            // learning starts after the warm-up, so at least one real transition precedes it
            ("warmup_steps", c.warmup_steps),
            ("steps_per_episode", c.steps_per_episode),
            ("hidden", c.hidden),
            ("model_hidden", c.model_hidden),
            ("model_members", c.model_members),
            ("model_elites", c.model_elites),
            ("batch_size", c.batch_size),
            ("actor_every", c.actor_every),
            ("multiplier_every", c.multiplier_every),
            ("model_refit_period", c.model_refit_period),
            ("model_batch_size", c.model_batch_size),
            ("line_search_n", c.line_search_n),
            ("ppo_minibatch", c.ppo_minibatch),
            ("threads", c.threads),
        ];
        for (k, v) in positive {
            if v == 0 {
                bail!("config: {k} must be at least 1");
            }
        }
        if c.coverage_from_stress && c.coverage_from_real {
            bail!("config: coverage_from_stress and coverage_from_real both set; choose one start set");
        }
        if c.constraint_delta && !c.constraint_from_obs {
            bail!("config: constraint_delta needs constraint_from_obs = true (it predicts the change of the observed h)");
        }
        if c.model_elites > c.model_members {
            bail!(
                "config: model_elites ({}) exceeds model_members ({})",
                c.model_elites,
                c.model_members
            );
        }
        if c.log_std_min >= c.log_std_max || c.policy_log_std_min >= c.policy_log_std_max {
            bail!("config: log-std bounds must satisfy min < max");
        }
        if c.lambda_max <= 1.0 {
            bail!("config: lambda_max must exceed 1 (λ regresses to λ_max − 1)");
        }
        if c.multiplier_clamp_low >= c.multiplier_clamp_high {
            bail!(
                "config: multiplier_clamp_low ({}) must be below multiplier_clamp_high ({})",
                c.multiplier_clamp_low,
                c.multiplier_clamp_high
            );
        }
        if c.hidden > 256 {
            bail!(
                "config: hidden {} exceeds the bundle's MAX_WIDTH 256",
                c.hidden
            );
        }
        Ok(())
    }

    /// Every real-valued key with its value and allowed range (`target_entropy` only when set).
    pub fn real_ranges(&self) -> Vec<(&'static str, f32, Allowed)> {
        use Allowed::{AtLeastZero, Finite, Positive, Unit, UnitPositive};
        let c = self;
        let mut v = vec![
            ("gamma", c.gamma, UnitPositive),
            ("tau", c.tau, UnitPositive),
            ("init_alpha", c.init_alpha, Positive),
            ("alpha_lr", c.alpha_lr, AtLeastZero),
            ("policy_log_std_min", c.policy_log_std_min, Finite),
            ("policy_log_std_max", c.policy_log_std_max, Finite),
            ("real_ratio", c.real_ratio, Unit),
            ("model_lr", c.model_lr, AtLeastZero),
            ("model_weight_decay", c.model_weight_decay, AtLeastZero),
            ("coverage_share", c.coverage_share, Unit),
            ("critic_lr", c.critic_lr, AtLeastZero),
            ("critic_lr_end", c.critic_lr_end, AtLeastZero),
            ("actor_lr", c.actor_lr, AtLeastZero),
            ("actor_lr_end", c.actor_lr_end, AtLeastZero),
            ("multiplier_lr", c.multiplier_lr, AtLeastZero),
            ("multiplier_lr_end", c.multiplier_lr_end, AtLeastZero),
            ("weight_decay", c.weight_decay, AtLeastZero),
            ("grad_clip", c.grad_clip, Positive),
            ("phi_inv_beta", c.phi_inv_beta, Finite),
            ("log_std_min", c.log_std_min, Finite),
            ("log_std_max", c.log_std_max, Finite),
            ("target_noise_clip", c.target_noise_clip, AtLeastZero),
            ("target_clip", c.target_clip, AtLeastZero),
            ("constraint_scale", c.constraint_scale, Positive),
            ("constraint_offset", c.constraint_offset, AtLeastZero),
            ("reward_scale", c.reward_scale, Finite),
            ("alive_bonus", c.alive_bonus, Finite),
            ("train_threshold", c.train_threshold, Finite),
            ("eval_threshold", c.eval_threshold, Finite),
            ("lambda_max", c.lambda_max, Finite),
            ("multiplier_clamp_low", c.multiplier_clamp_low, Finite),
            ("multiplier_clamp_high", c.multiplier_clamp_high, Finite),
            ("multiplier_threshold", c.multiplier_threshold, Finite),
            ("cost_limit", c.cost_limit, Finite),
            ("lagrange_lr", c.lagrange_lr, AtLeastZero),
            ("lagrange_init", c.lagrange_init, Positive),
            ("conservative_weight", c.conservative_weight, AtLeastZero),
            ("ppo_clip", c.ppo_clip, Unit),
            ("gae_lambda", c.gae_lambda, Unit),
            ("cpo_max_kl", c.cpo_max_kl, Positive),
            ("cpo_damping", c.cpo_damping, AtLeastZero),
        ];
        if let Some(r) = c.safety_real_ratio {
            v.push(("safety_real_ratio", r, Unit));
        }
        if let Some(t) = c.target_entropy {
            v.push(("target_entropy", t, Finite));
        }
        v
    }

    /// The config as TOML text (what `config.toml` holds).
    pub fn to_toml(&self) -> Result<String> {
        Ok(toml::to_string(self)?)
    }

    /// Read a `config.toml` written by [`TrainConfig::to_toml`].
    pub fn from_toml(text: &str) -> Result<TrainConfig> {
        Ok(toml::from_str(text)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_cartpole_takes_task_values() {
        let c = TrainConfig::resolve("paper", "cartpole-move", &[]).unwrap();
        assert_eq!(c.constraint_scale, 100.0);
        assert_eq!(c.model_initial_steps, 2000);
        assert_eq!(c.multiplier_clamp_low, -5.0);
        let q = TrainConfig::resolve("paper", "quadrotor", &[]).unwrap();
        assert_eq!(q.alive_bonus, 0.0);
        assert_eq!(q.train_threshold, -0.2);
        assert_eq!(q.steps_per_episode, 360);
    }

    /// Issue 3 moved DRPO's `2r + 2` into the quadrotor task; the trainer must not apply it again.
    /// One hand-computed step: hover thrust (a = 0, T = mg/2 each) from the evaluation start
    /// (1, 0, 1, 0, 0, 0) leaves the state unchanged; the step is scored against waypoint 1
    /// (t = 1/60 s, w = 2π/6): r_ref = (cos wt, −w sin wt, 1 + sin wt, w cos wt, 0, 0), so
    /// raw = −(|1 − cos wt| + 0.1·w·sin wt + sin wt + 0.1·w·cos wt + 1e-4·2·(0.027·9.8/2)²)
    /// = −0.124139629 and DRPO's training reward 2·raw + 2 = 1.751720741 (twice: 5.503441).
    #[test]
    fn quadrotor_training_reward_is_drpo_2r_plus_2_applied_once() {
        use tasks::{EpisodeMode, TaskId};
        let mut task = tasks::make(TaskId::Quadrotor, EpisodeMode::Eval);
        task.reset(0);
        let step = task.step(&[0.0, 0.0]);
        for preset in ["paper", "quick"] {
            let c = TrainConfig::resolve(preset, "quadrotor", &[]).unwrap();
            let r = c.training_reward(step.reward);
            assert!((r - 1.751_720_7).abs() < 1e-5, "{preset}: {r}");
        }
        // Cartpole-Move trains on the task's x² unchanged.
        let c = TrainConfig::resolve("quick", "cartpole-move", &[]).unwrap();
        assert_eq!(c.training_reward(0.25), 0.25);
    }

    #[test]
    fn deploy_is_the_paper_schedule_with_device_sized_networks_and_coverage() {
        let d = TrainConfig::resolve("deploy", "cartpole-move", &[]).unwrap();
        let p = TrainConfig::resolve("paper", "cartpole-move", &[]).unwrap();
        assert_eq!((d.hidden, d.coverage_share), (64, 0.5));
        assert_eq!((p.hidden, p.coverage_share), (256, 0.0));
        // the schedule is the paper's (the rates and safety settings are quick's, see the preset)
        assert_eq!(
            (
                d.episodes,
                d.steps_per_episode,
                d.critic_updates_per_step,
                d.batch_size
            ),
            (
                p.episodes,
                p.steps_per_episode,
                p.critic_updates_per_step,
                p.batch_size
            )
        );
        assert_eq!(
            (
                d.rollout_starts,
                d.rollout_horizon,
                d.model_hidden,
                d.model_members
            ),
            (
                p.rollout_starts,
                p.rollout_horizon,
                p.model_hidden,
                p.model_members
            )
        );
        let quick = TrainConfig::resolve("quick", "cartpole-move", &[]).unwrap();
        assert_eq!(
            (d.actor_lr, d.train_threshold, d.lambda_max),
            (quick.actor_lr, quick.train_threshold, quick.lambda_max)
        );
        let q = TrainConfig::resolve("paper", "quadrotor", &[]).unwrap();
        assert_eq!(q.virtual_capacity, 360_000);
        assert_eq!(p.virtual_capacity, 1_000_000);
    }

    #[test]
    fn quick_inherits_paper_and_overrides_win() {
        let c = TrainConfig::resolve(
            "quick",
            "cartpole-move",
            &["hidden=32".into(), "critic-lr=1e-3".into()],
        )
        .unwrap();
        assert_eq!(c.hidden, 32);
        assert_eq!(c.critic_lr, 1e-3);
        assert_eq!(c.constraint_scale, 100.0); // from paper's task table
    }

    #[test]
    fn unknown_key_and_bad_type_are_errors() {
        let e = TrainConfig::resolve("quick", "cartpole-move", &["hiden=3".into()]).unwrap_err();
        assert!(format!("{e:#}").contains("unknown config key \"hiden\""));
        let e = TrainConfig::resolve("quick", "cartpole-move", &["hidden=abc".into()]);
        assert!(e.is_err());
        let both = [
            "coverage_from_stress=true".into(),
            "coverage_from_real=true".into(),
        ];
        let e = TrainConfig::resolve("quick", "cartpole-move", &both).unwrap_err();
        assert!(format!("{e:#}").contains("choose one start set"), "{e:#}");
        let delta = ["constraint_delta=true".into()];
        // `paper` reads h off the model (quick's navigation sections read it off the lidar)
        let e = TrainConfig::resolve("paper", "point-goal", &delta).unwrap_err();
        assert!(
            format!("{e:#}").contains("needs constraint_from_obs"),
            "{e:#}"
        );
        let ok = [
            "constraint_delta=true".into(),
            "constraint_from_obs=true".into(),
        ];
        assert!(
            TrainConfig::resolve("paper", "point-goal", &ok)
                .unwrap()
                .constraint_delta
        );
    }

    #[test]
    fn every_real_key_must_be_finite_and_in_range() {
        let set = |kv: &str| {
            TrainConfig::resolve("quick", "cartpole-move", &[kv.to_string()])
                .map_err(|e| format!("{e:#}"))
        };
        assert_eq!(
            set("critic_lr=nan").unwrap_err(),
            "config: critic_lr must be a finite number >= 0, got NaN"
        );
        assert_eq!(
            set("gamma=inf").unwrap_err(),
            "config: gamma must be in (0, 1], got inf"
        );
        assert_eq!(
            set("lambda_max=inf").unwrap_err(),
            "config: lambda_max must be a finite number, got inf"
        );
        assert_eq!(
            set("constraint_scale=0").unwrap_err(),
            "config: constraint_scale must be a finite number > 0, got 0"
        );
        assert_eq!(
            set("real_ratio=nan").unwrap_err(),
            "config: real_ratio must be in [0, 1], got NaN"
        );
        assert_eq!(
            set("safety_real_ratio=1.5").unwrap_err(),
            "config: safety_real_ratio must be in [0, 1], got 1.5"
        );
        assert_eq!(
            TrainConfig::resolve("quick", "point-goal", &["safety_real_ratio=0.5".into()])
                .unwrap()
                .safety_real_ratio,
            Some(0.5)
        );
        assert_eq!(
            set("target_entropy=-inf").unwrap_err(),
            "config: target_entropy must be a finite number, got -inf"
        );
        assert_eq!(
            set("multiplier_clamp_low=200").unwrap_err(),
            "config: multiplier_clamp_low (200) must be below multiplier_clamp_high (100)"
        );
        // Every real key: NaN is refused, naming the key; the presets' own values all pass.
        let base = TrainConfig::resolve("quick", "cartpole-move", &[]).unwrap();
        let mut keys: Vec<&str> = base.real_ranges().iter().map(|r| r.0).collect();
        keys.push("target_entropy");
        for k in keys {
            let e = set(&format!("{k}=nan")).unwrap_err();
            assert!(e.starts_with(&format!("config: {k} must be ")), "{k}: {e}");
        }
        for preset in ["paper", "quick", "deploy"] {
            for task in tasks::TaskId::ALL {
                TrainConfig::resolve(preset, task.name(), &[]).unwrap();
            }
        }
    }

    #[test]
    fn mbpo_turns_safety_off_and_toml_round_trips() {
        let mut c = TrainConfig::resolve("quick", "cartpole-move", &["algo=mbpo".into()]).unwrap();
        assert!(!c.certificate && !c.shield);
        c.resolve_derived(&[-1.0], &[1.0]);
        assert_eq!(c.target_entropy, Some(-1.0));
        let mut narrow = c.clone();
        narrow.target_entropy = None;
        narrow.resolve_derived(&[-0.05, -1.0], &[0.05, 1.0]);
        assert_eq!(narrow.target_entropy, Some(0.05f32.ln() - 2.0));
        let back = TrainConfig::from_toml(&c.to_toml().unwrap()).unwrap();
        assert_eq!(back, c);
    }
}
