//! The final policy's evaluation: the run's last bundle (`bundle-f32.bin`) over
//! [`FINAL_EVAL_EPISODES`] episodes from one fixed seed, written as `final-eval.json`.
//!
//! Why: the per-episode evaluation of a training run has `eval_episodes` (2 on the navigation
//! presets) episodes, so the "final ER" and "final ECV" of its last row are a draw of two
//! layouts. On PointGoal two such draws of one policy differed by 13 in ER, and a final ECV of
//! 0 over 2 episodes came from policies that violate in a third of 50. Comparing algorithms on
//! that number compares luck. Every run's final policy is therefore evaluated again on the
//! *same* [`FINAL_EVAL_SEED`] episodes (paired: every algorithm meets the same layouts), from
//! the run folder alone (`config.toml` for the task and the shield switch, `bundle-f32.bin`
//! for the networks), so runs of older builds whose checkpoints no longer load can be
//! evaluated too.

use crate::checkpoint;
use crate::config::TrainConfig;
use crate::experiment::{evaluate, task_id};
use crate::seeds::{Seeds, Stream};
use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use tasks::EpisodeMode;

/// Episodes of the final evaluation.
pub const FINAL_EVAL_EPISODES: usize = 50;

/// Seed of the final evaluation's episode resets (the same for every run: paired layouts).
pub const FINAL_EVAL_SEED: u64 = 12345;

/// `final-eval.json`: the final policy's evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FinalEval {
    /// Episodes evaluated.
    pub episodes: usize,
    /// Seed of their resets.
    pub seed: u64,
    /// Mean episode return (ER).
    pub er: f64,
    /// Mean episode constraint violations (ECV).
    pub ecv: f64,
    /// Episodes with at least one violation.
    pub violating_episodes: usize,
    /// Steps where the evaluation line search moved the action.
    pub interventions: usize,
    /// Whether the shield filtered the actions (the run's `shield && certificate`).
    pub shielded: bool,
}

/// The file of a run folder's final evaluation.
pub fn final_eval_path(run: &Path) -> PathBuf {
    run.join("final-eval.json")
}

/// Evaluate the final bundle of the run folder `run` (its `config.toml` and `bundle-f32.bin`)
/// over `episodes` episodes from `seed`.
///
/// # Errors
/// A missing or unreadable `config.toml` or `bundle-f32.bin`, an unknown task, a bundle that
/// does not parse or does not fit the task.
pub fn evaluate_run(run: &Path, episodes: usize, seed: u64) -> Result<FinalEval> {
    if episodes == 0 {
        bail!("the final evaluation needs at least one episode");
    }
    let cfg_path = run.join("config.toml");
    let text = std::fs::read_to_string(&cfg_path)
        .with_context(|| format!("reading {}", cfg_path.display()))?;
    let cfg = TrainConfig::from_toml(&text).with_context(|| format!("{}", cfg_path.display()))?;
    let bundle_path = run.join("bundle-f32.bin");
    let bytes = std::fs::read(&bundle_path)
        .with_context(|| format!("reading {}", bundle_path.display()))?;
    let mut env = tasks::make(task_id(&cfg)?, EpisodeMode::Eval);
    let shielded = cfg.shield && cfg.certificate;
    let mut rng = Seeds::new(seed).rng(Stream::Eval);
    let r = evaluate(
        &bytes,
        env.as_mut(),
        episodes,
        cfg.eval_max_steps,
        shielded,
        &mut rng,
    )
    .with_context(|| format!("evaluating {}", bundle_path.display()))?;
    Ok(FinalEval {
        episodes,
        seed,
        er: r.er,
        ecv: r.ecv,
        violating_episodes: r.violating_episodes,
        interventions: r.interventions,
        shielded,
    })
}

/// [`evaluate_run`] with the standard episodes and seed, written to `final-eval.json`.
///
/// # Errors
/// As [`evaluate_run`], and a failed write.
pub fn write_final_eval(run: &Path) -> Result<FinalEval> {
    let fe = evaluate_run(run, FINAL_EVAL_EPISODES, FINAL_EVAL_SEED)?;
    let json = serde_json::to_string_pretty(&fe)?;
    checkpoint::write_atomic(&final_eval_path(run), json.as_bytes())?;
    Ok(fe)
}

/// The run folder's `final-eval.json`, if it has one.
///
/// # Errors
/// A file that exists but does not parse.
pub fn read_final_eval(run: &Path) -> Result<Option<FinalEval>> {
    let p = final_eval_path(run);
    match std::fs::read_to_string(&p) {
        Ok(text) => serde_json::from_str(&text)
            .map(Some)
            .with_context(|| format!("parsing {}", p.display())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(e).with_context(|| format!("reading {}", p.display())),
    }
}
