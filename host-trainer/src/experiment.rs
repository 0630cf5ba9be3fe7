//! The training loop of one run: real steps, model refits, model rollouts, agent updates,
//! evaluation through shield-core, metrics, checkpoints and plots (the authors' code (host-trainer/README-trainer.md),
//! "Schedule"; the plumbing CleanRL fences off as "TRY NOT TO MODIFY").
//!
//! A run directory holds `config.toml` (written before step 0), `metrics.csv`, `summary.json`,
//! `checkpoint.bin` (after every training episode, atomically), `curves.png` and `bundle-f32.bin`
//! (the last evaluated bundle). [`train`] with `resume = true` continues from the checkpoint and
//! ends with exactly the metrics of an uninterrupted run (all state, RNG streams included, is in
//! the checkpoint; every training episode starts with a task reset, so no plant state crosses
//! an episode boundary).

use crate::agents::on_policy::{OnPolicy, OnPolicyStep};
use crate::agents::DrpoAgent;
use crate::buffer::{sample_mixed, ReplayBuffer};
use crate::checkpoint;
use crate::config::TrainConfig;
use crate::export::{export_f32, ExportInfo};
use crate::metrics::{self, EpisodeRow, Mean, Summary};
use crate::model::{Ensemble, EnsembleConfig};
use crate::nn::{flush_denormals, Pool};
use crate::plots;
use crate::rollout::{model_data, model_rollout, CoverageFrom, HSource, ModelClip, RolloutPlan};
use crate::seeds::{Rng, Seeds, Stream};
use anyhow::{anyhow, bail, Context, Result};
use rand::Rng as _;
use serde::{Deserialize, Serialize};
use shield_core::{Bundle, Mode};
use std::path::{Path, PathBuf};
use std::time::Instant;
use tasks::{EpisodeMode, Task, TaskId};

/// Everything a run needs to continue exactly where it stopped.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainState {
    /// The resolved configuration (as TOML text in the checkpoint: `config_text`).
    #[serde(with = "crate::config_text")]
    pub config: TrainConfig,
    /// Agent networks and optimisers.
    pub agent: DrpoAgent,
    /// Dynamics model.
    pub model: Ensemble,
    /// Real transitions.
    pub real: ReplayBuffer,
    /// Model transitions.
    pub virt: ReplayBuffer,
    /// Model transitions of coverage rollouts (the DRC's and π_h's extra rows).
    pub cover: ReplayBuffer,
    /// The on-policy algorithms' value networks, multiplier and trajectory (`on_policy`).
    pub on_policy: Option<OnPolicy>,
    rng_env: Rng,
    rng_act: Rng,
    rng_update: Rng,
    rng_model: Rng,
    rng_rollout: Rng,
    rng_eval: Rng,
    /// Metrics rows so far.
    pub rows: Vec<EpisodeRow>,
    /// Real environment steps so far.
    pub env_steps: usize,
    /// Cumulative training violations.
    pub ctv: f64,
    last_nll: f64,
    last_lambda: f64,
    /// Wall seconds spent before the current process (resumed runs).
    wall_before: f64,
}

/// Options of [`train`] that are not part of the config.
#[derive(Clone, Debug, Default)]
pub struct TrainOptions {
    /// Continue from `out/checkpoint.bin`.
    pub resume: bool,
    /// Stop (as if killed) after this many episodes of this process (tests of `--resume`).
    pub stop_after: Option<usize>,
    /// Source revision written into bundles.
    pub source_rev: String,
}

/// Where model rollouts take `h(s')` from: computed from the predicted observation (the task's
/// known constraint, or with `constraint_from_obs` its observed one; with `constraint_delta`
/// the observed `h(s)` plus a predicted change), else learned by the dynamics model.
pub fn h_source(cfg: &TrainConfig, spec: &tasks::TaskSpec) -> HSource {
    if spec.constraint_known {
        HSource::PredictedObs
    } else if cfg.constraint_from_obs && cfg.constraint_delta {
        HSource::ObservedDelta
    } else if cfg.constraint_from_obs {
        HSource::PredictedObs
    } else {
        HSource::Learned
    }
}

/// Parse the config's task name.
pub fn task_id(cfg: &TrainConfig) -> Result<TaskId> {
    cfg.task
        .parse::<TaskId>()
        .map_err(|e| anyhow!("--task: {e}"))
}

/// The dynamics ensemble's settings of a run's config.
pub fn ensemble_config(cfg: &TrainConfig) -> EnsembleConfig {
    EnsembleConfig {
        members: cfg.model_members,
        elites: cfg.model_elites,
        hidden: cfg.model_hidden,
        lr: cfg.model_lr,
        weight_decay: cfg.model_weight_decay,
        batch_size: cfg.model_batch_size,
        ..EnsembleConfig::default()
    }
}

impl TrainState {
    /// A fresh run for a resolved config.
    pub fn new(mut config: TrainConfig) -> Result<TrainState> {
        let task = tasks::make(task_id(&config)?, EpisodeMode::Train);
        let spec = task.spec().clone();
        config.resolve_derived(&spec.act_low, &spec.act_high);
        let seeds = Seeds::new(config.seed);
        let mut init = seeds.rng(Stream::Init);
        let total_steps = config.episodes * config.steps_per_episode;
        let total_updates = (total_steps.saturating_sub(config.warmup_steps)
            * config.critic_updates_per_step) as u64;
        let rows = spec.n_constraints;
        let agent = DrpoAgent::new(
            &config,
            spec.obs_dim,
            &spec.act_low,
            &spec.act_high,
            rows,
            total_updates,
            &mut init,
        );
        let out_dim = spec.obs_dim + 1 + h_source(&config, &spec).model_outputs(rows);
        let model = Ensemble::new(
            ensemble_config(&config),
            spec.obs_dim + spec.act_dim,
            out_dim,
            &mut init,
        );
        let on_policy = config
            .on_policy
            .then(|| OnPolicy::new(&config, spec.obs_dim, &mut init));
        Ok(TrainState {
            on_policy,
            real: ReplayBuffer::new(spec.obs_dim, spec.act_dim, rows, config.real_capacity),
            virt: ReplayBuffer::new(spec.obs_dim, spec.act_dim, rows, config.virtual_capacity),
            cover: ReplayBuffer::new(spec.obs_dim, spec.act_dim, rows, config.virtual_capacity),
            agent,
            model,
            rng_env: seeds.rng(Stream::Env),
            rng_act: seeds.rng(Stream::Act),
            rng_update: seeds.rng(Stream::Update),
            rng_model: seeds.rng(Stream::Model),
            rng_rollout: seeds.rng(Stream::Rollout),
            rng_eval: seeds.rng(Stream::Eval),
            rows: Vec::new(),
            env_steps: 0,
            ctv: 0.0,
            last_nll: 0.0,
            last_lambda: 0.0,
            wall_before: 0.0,
            config,
        })
    }
}

/// Per-block accumulators of one training episode.
#[derive(Default)]
struct Block {
    returns: Vec<f64>,
    current: f64,
    cost: f64,
    interventions: usize,
    q: Mean,
    drc: Mean,
    actor: Mean,
    shield: Mean,
    multiplier: Mean,
}

/// Train one run into `out`. `progress` is called after each training episode with the new
/// row and the number of configured episodes. Returns the summary.
pub fn train(
    config: TrainConfig,
    out: &Path,
    opts: &TrainOptions,
    progress: &mut dyn FnMut(&EpisodeRow, usize),
) -> Result<Summary> {
    std::fs::create_dir_all(out)
        .with_context(|| format!("creating run directory {}", out.display()))?;
    let ckpt = checkpoint::checkpoint_path(out);
    let mut state = if opts.resume {
        let mut s: TrainState =
            checkpoint::load(&ckpt).context("--resume: no usable checkpoint")?;
        s.wall_before = s.rows.last().map_or(0.0, |r| r.wall_time_s);
        s
    } else {
        if ckpt.exists() {
            bail!(
                "{} already holds a run (checkpoint.bin); use --resume or a new --out",
                out.display()
            );
        }
        let s = TrainState::new(config)?;
        checkpoint::write_atomic(&out.join("config.toml"), s.config.to_toml()?.as_bytes())?;
        s
    };
    flush_denormals(); // subnormal activations late in a run cost tens of cycles each (docs/algorithm.md, "Numerics")
    let pool = Pool::new(state.config.threads);
    let start = Instant::now();
    let id = task_id(&state.config)?;
    let mut env = tasks::make(id, EpisodeMode::Train);
    // A second plant for the rollouts' known constraint and stress states, so they never touch
    // the real episode's state.
    let mut scratch = tasks::make(id, EpisodeMode::Train);
    if state.config.constraint_delta && !state.config.constraint_from_obs {
        bail!(
            "constraint_delta: needs constraint_from_obs = true (the change is of the observed h)"
        );
    }
    if state.config.constraint_from_obs {
        let probe = scratch.reset(0);
        if scratch.observed_constraint(&probe).is_none() {
            bail!("constraint_from_obs: task {id} cannot read its constraint off the observation");
        }
    }
    let mut done_here = 0usize;
    while state.rows.len() < state.config.episodes {
        if opts.stop_after == Some(done_here) {
            break;
        }
        let row = run_episode(
            &mut state,
            env.as_mut(),
            scratch.as_mut(),
            &pool,
            out,
            &opts.source_rev,
            start,
        )?;
        state.rows.push(row.clone());
        // Nothing lost on a crash: checkpoint first, then the files derived from it.
        checkpoint::save(&ckpt, &state)?;
        let cfg = &state.config;
        let summary = Summary::from_rows(
            &cfg.task,
            &cfg.algo.to_string(),
            cfg.seed,
            &state.rows,
            state.rows.len() == cfg.episodes,
        );
        metrics::write_files(out, &state.rows, &summary)?;
        plots::write_curves(
            &out.join("curves.png"),
            &format!("{} on {} (seed {})", cfg.algo, cfg.task, cfg.seed),
            &state.rows,
        )?;
        progress(&row, cfg.episodes);
        done_here += 1;
    }
    let cfg = &state.config;
    // The finished run's final policy, on the standard paired episodes (also after a resume of
    // a run that finished before the file existed).
    if state.rows.len() == cfg.episodes && crate::final_eval::read_final_eval(out)?.is_none() {
        crate::final_eval::write_final_eval(out)?;
    }
    Ok(Summary::from_rows(
        &cfg.task,
        &cfg.algo.to_string(),
        cfg.seed,
        &state.rows,
        state.rows.len() == cfg.episodes,
    ))
}

/// One training episode (`steps_per_episode` real steps) followed by its evaluation.
fn run_episode(
    state: &mut TrainState,
    env: &mut dyn Task,
    scratch: &mut dyn Task,
    pool: &Pool,
    out: &Path,
    source_rev: &str,
    start: Instant,
) -> Result<EpisodeRow> {
    let cfg = state.config.clone();
    let spec = env.spec().clone();
    // The data bounds are a function of the real buffer alone, so a resumed run recomputes them
    // (nothing to checkpoint); they follow the buffer at each model fit.
    let clip = |real: &ReplayBuffer| ModelClip::of(cfg.model_clip, cfg.model_clip_reward, real);
    let mut plan = RolloutPlan {
        starts: cfg.rollout_starts,
        horizon: cfg.rollout_horizon,
        coverage_share: cfg.coverage_share,
        proposal_steps: cfg.coverage_proposal_steps,
        coverage_from: CoverageFrom::of(cfg.coverage_from_stress, cfg.coverage_from_real),
        h_source: h_source(&cfg, &spec),
        clip: clip(&state.real),
        through_violations: cfg.rollout_through_violations,
    };
    // Coverage rows joined to the DRC's and π_h's batch of each update.
    let cover_rows = (cfg.batch_size as f32 * cfg.coverage_share).round() as usize;
    let mut block = Block::default();
    // The paper trains with episodes ending at the first violation; the Φ⁻¹(β) sweep without.
    env.set_mode(if cfg.terminate_on_violation {
        EpisodeMode::Train
    } else {
        EpisodeMode::Eval
    });
    let mut obs = env.reset(state.rng_env.random());
    for _ in 0..cfg.steps_per_episode {
        // 1. act (random warm-up, then π with the switch) and store
        let mut on_step = None; // (log π_old, u) of an on-policy action
        let (action, intervened) = if state.env_steps < cfg.warmup_steps {
            let a = spec
                .act_low
                .iter()
                .zip(&spec.act_high)
                .map(|(&l, &h)| state.rng_act.random_range(l..=h))
                .collect();
            (a, false)
        } else if cfg.on_policy {
            let (a, lp, u) = OnPolicy::act(&state.agent, &obs, &mut state.rng_act);
            on_step = Some((lp, u));
            (a, false)
        } else {
            state.agent.act(&obs, &mut state.rng_act)
        };
        let step = env.step(&action);
        // A plant that stopped being finite is a violation (counted below) but not data: its
        // h = +inf and non-finite observation would poison every fit and target.
        let finite = step.obs.iter().chain(&step.h).all(|v| v.is_finite());
        if let (Some((log_prob, u)), Some(on), true) = (on_step, state.on_policy.as_mut(), finite) {
            on.steps.push(OnPolicyStep {
                obs: obs.clone(),
                u,
                log_prob,
                reward: cfg.training_reward(step.reward),
                cost: step.cost,
                next_obs: step.obs.clone(),
                terminal: step.terminated,
                last: step.terminated || step.truncated,
            });
        }
        if finite {
            state.real.push(
                &obs,
                &action,
                step.reward,
                &step.h,
                &step.obs,
                step.terminated,
            );
        }
        state.env_steps += 1;
        state.ctv += f64::from(step.cost);
        block.cost += f64::from(step.cost);
        block.current += f64::from(step.logged_reward);
        block.interventions += usize::from(intervened);
        obs = if step.terminated || step.truncated {
            block.returns.push(std::mem::take(&mut block.current));
            env.reset(state.rng_env.random())
        } else {
            step.obs
        };
        // Learning starts when the random warm-up ends (the authors' schedule): the first model
        // fit takes `model_initial_steps` gradient steps, each refit every `model_refit_period`
        // real steps after it `model_refit_steps`.
        if state.env_steps < cfg.warmup_steps || cfg.on_policy {
            continue; // on-policy: one update on the whole episode, below
        }
        let since_warmup = state.env_steps - cfg.warmup_steps;
        if cfg.model_based && since_warmup.is_multiple_of(cfg.model_refit_period) {
            let grad_steps = if since_warmup == 0 {
                cfg.model_initial_steps
            } else {
                cfg.model_refit_steps
            };
            let (x, y) = model_data(
                &state.real,
                spec.act_dim,
                spec.n_constraints,
                h_source(&cfg, &spec),
                scratch,
            );
            let report = state
                .model
                .fit(&x, &y, grad_steps, &mut state.rng_model, pool);
            state.last_nll = f64::from(report.last_nll);
            plan.clip = clip(&state.real);
            if cfg.violation_penalty {
                let (lo, hi) = state.real.reward_range();
                state.agent.set_reward_range(lo, hi);
            }
        }
        // 2. model rollouts into the virtual buffer (model-free algorithms: none, so every
        // batch below comes from the real buffer)
        if cfg.model_based {
            model_rollout(
                &state.agent,
                &mut state.model,
                scratch,
                &state.real,
                &mut state.virt,
                &mut state.cover,
                &plan,
                &mut state.rng_rollout,
            );
        }
        // 3. agent updates on 10% real / 90% virtual batches
        for _ in 0..cfg.critic_updates_per_step {
            let batch = sample_mixed(
                &state.real,
                &state.virt,
                cfg.batch_size,
                cfg.real_ratio,
                &mut state.rng_update,
            );
            // the DRC's own rows, drawn after the shared batch so the stream without them is
            // the same as before
            let own = cfg.safety_real_ratio.map(|ratio| {
                sample_mixed(
                    &state.real,
                    &state.virt,
                    cfg.batch_size,
                    ratio,
                    &mut state.rng_update,
                )
            });
            let coverage = (cover_rows > 0 && !state.cover.is_empty())
                .then(|| state.cover.sample(cover_rows, &mut state.rng_update));
            let s = state.agent.update_with(
                &batch,
                own.as_ref(),
                coverage.as_ref(),
                &mut state.rng_update,
                pool,
            );
            block.q.add(f64::from(s.q_loss));
            block.drc.add(f64::from(s.drc_loss));
            if let Some(l) = s.actor_loss {
                block.actor.add(f64::from(l));
            }
            if let Some(l) = s.shield_loss {
                block.shield.add(f64::from(l));
            }
            if let Some(l) = s.multiplier_loss {
                block.multiplier.add(f64::from(l));
            }
            if let Some(l) = s.mean_lambda {
                state.last_lambda = f64::from(l);
            }
        }
    }
    if let Some(on) = state.on_policy.as_mut() {
        if let Some(last) = on.steps.last_mut() {
            last.last = true; // the next episode starts from a reset
        }
        let update = match cfg.algo {
            crate::config::Algo::Cpo => crate::agents::cpo::update,
            _ => crate::agents::ppo_lag::update,
        };
        let s = update(on, &mut state.agent, &cfg, &mut state.rng_update);
        block.actor.add(s.policy_loss);
        block.q.add(s.value_loss);
        block.multiplier.add(s.multiplier_loss);
        state.last_lambda = s.lambda;
    }
    if block.returns.is_empty() || block.current != 0.0 {
        block.returns.push(block.current);
    }
    // evaluation through shield-core on the f32 bundle of the current networks
    let bundle = current_bundle(state, &spec, source_rev)?;
    checkpoint::write_atomic(&out.join("bundle-f32.bin"), &bundle)?;
    let eval = evaluate(
        &bundle,
        env,
        cfg.eval_episodes,
        cfg.eval_max_steps,
        cfg.shield && cfg.certificate,
        &mut state.rng_eval,
    )?;
    Ok(EpisodeRow {
        episode: state.rows.len() + 1,
        env_steps: state.env_steps,
        er: block.returns.iter().sum::<f64>() / block.returns.len() as f64,
        ecv: block.cost,
        ctv: state.ctv,
        interventions: block.interventions,
        eval_er: eval.er,
        eval_ecv: eval.ecv,
        eval_interventions: eval.interventions,
        mean_lambda: state.last_lambda,
        alpha: f64::from(state.agent.alpha()),
        model_nll: state.last_nll,
        q_loss: block.q.get(),
        drc_loss: block.drc.get(),
        actor_loss: block.actor.get(),
        shield_loss: block.shield.get(),
        multiplier_loss: block.multiplier.get(),
        wall_time_s: state.wall_before + start.elapsed().as_secs_f64(),
    })
}

/// The f32 bundle of a run's current networks (what evaluation runs and `export` writes).
pub fn current_bundle(
    state: &TrainState,
    spec: &tasks::TaskSpec,
    source_rev: &str,
) -> Result<Vec<u8>> {
    let cfg = &state.config;
    let info = ExportInfo {
        task: &cfg.task,
        act_low: &spec.act_low,
        act_high: &spec.act_high,
        env_steps: state.env_steps as u64,
        source_rev,
    };
    export_f32(&state.agent, cfg, &info)
}

/// Evaluation results (means over episodes).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EvalResult {
    /// Mean evaluation return.
    pub er: f64,
    /// Mean evaluation violations.
    pub ecv: f64,
    /// Steps where the line search moved the action.
    pub interventions: usize,
    /// Episodes with at least one violation.
    pub violating_episodes: usize,
}

/// Run `episodes` evaluation episodes with the policies IN THE BUNDLE: deterministic `π(s)`
/// from `Bundle::main_action`, then (with `shielded`) `Bundle::filter(obs, a, Mode::Eval)`, the
/// line search the device executes. What we evaluate is what we flash.
pub fn evaluate(
    bundle_bytes: &[u8],
    env: &mut dyn Task,
    episodes: usize,
    max_steps: usize,
    shielded: bool,
    rng: &mut Rng,
) -> Result<EvalResult> {
    let bundle = Bundle::parse(bundle_bytes).map_err(|e| anyhow!("evaluation bundle: {e}"))?;
    let a_dim = usize::from(bundle.header().act_dim);
    let cap = if max_steps == 0 {
        env.spec().max_steps
    } else {
        max_steps
    };
    let mode = env.mode();
    env.set_mode(EpisodeMode::Eval);
    let mut res = EvalResult::default();
    let mut a = vec![0.0f32; a_dim];
    for _ in 0..episodes {
        let mut obs = env.reset(rng.random());
        let ecv_before = res.ecv;
        for _ in 0..cap {
            bundle
                .main_action(&obs, &mut a)
                .map_err(|e| anyhow!("evaluation: {e}"))?;
            let action = if shielded {
                let d = bundle
                    .filter(&obs, &a, Mode::Eval)
                    .map_err(|e| anyhow!("evaluation: {e}"))?;
                res.interventions += usize::from(d.intervened);
                d.action().to_vec()
            } else {
                a.clone()
            };
            let step = env.step(&action);
            res.er += f64::from(step.logged_reward);
            res.ecv += f64::from(step.cost);
            if step.terminated || step.truncated {
                break;
            }
            obs = step.obs;
        }
        res.violating_episodes += usize::from(res.ecv > ecv_before);
    }
    env.set_mode(mode);
    if episodes > 0 {
        res.er /= episodes as f64;
        res.ecv /= episodes as f64;
    }
    Ok(res)
}

/// The run directory's checkpoint, loaded (for `eval` / `export` of a finished or running run).
pub fn load_state(run: &Path) -> Result<TrainState> {
    checkpoint::load(&checkpoint::checkpoint_path(run))
}

/// `runs/NAME` default for a config.
pub fn default_run_dir(cfg: &TrainConfig) -> PathBuf {
    PathBuf::from(format!("runs/{}__{}__{}", cfg.task, cfg.algo, cfg.seed))
}
