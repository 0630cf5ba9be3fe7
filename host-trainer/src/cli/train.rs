//! `train`, `eval` and `export` subcommands: clap arguments → resolved plan → library call.
//!
//! The progress bar is `indicatif`: a run is minutes to hours of silent work, and a bar that
//! redraws one line (episode, ER, CTV, ETA) in place, drops itself when stdout is not a terminal
//! and costs nothing per step beats a hand-rolled `\r` printer that gets those cases wrong.

use crate::config::{Algo, TrainConfig};
use crate::experiment::{self, evaluate, load_state, TrainOptions};
use crate::metrics::EpisodeRow;
use crate::seeds::{Seeds, Stream};
use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use tasks::EpisodeMode;

/// `host-trainer train`: train one run.
#[derive(Args, Debug, Clone)]
pub struct TrainArgs {
    /// Task (cartpole-move, quadrotor, point-goal, car-goal, point-goal1, car-goal1).
    #[arg(long)]
    pub task: String,
    /// Algorithm: drpo, or mbpo (same pipeline, no safety terms).
    #[arg(long, default_value = "drpo")]
    pub algo: Algo,
    /// Master seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Preset: paper, quick, deploy, or a path to a .toml preset.
    #[arg(long, default_value = "paper")]
    pub preset: String,
    /// Override any config key, e.g. `--set hidden=64 --set critic_lr=1e-3` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Worker threads of the nn pool.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Run directory (default runs/TASK__ALGO__SEED).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Continue the run in --out from its checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// `host-trainer eval`: evaluate a run's networks through shield-core.
#[derive(Args, Debug, Clone)]
pub struct EvalArgs {
    /// Run directory.
    #[arg(long)]
    pub run: PathBuf,
    /// Evaluation episodes.
    #[arg(long, default_value_t = 10)]
    pub episodes: usize,
    /// Evaluate this bundle instead of the run's current networks.
    #[arg(long)]
    pub bundle: Option<PathBuf>,
    /// Evaluation seed (episode resets).
    #[arg(long, default_value_t = 12345)]
    pub seed: u64,
}

/// `host-trainer export`: write the f32 bundle of a run's current networks.
#[derive(Args, Debug, Clone)]
pub struct ExportArgs {
    /// Run directory.
    #[arg(long)]
    pub run: PathBuf,
    /// Output bundle path.
    #[arg(long)]
    pub out: PathBuf,
}

fn source_rev() -> String {
    option_env!("GIT_REV")
        .unwrap_or(concat!("host-trainer-", env!("CARGO_PKG_VERSION")))
        .to_string()
}

/// Run `train`; prints the summary path.
pub fn run_train(args: &TrainArgs) -> Result<()> {
    let mut set = args.set.clone();
    set.push(format!("algo={}", args.algo));
    set.push(format!("seed={}", args.seed));
    if let Some(t) = args.threads {
        set.push(format!("threads={t}"));
    }
    let config = TrainConfig::resolve(&args.preset, &args.task, &set)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| experiment::default_run_dir(&config));
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        let b = ProgressBar::new(config.episodes as u64);
        b.set_style(
            ProgressStyle::with_template(
                "{prefix} [{bar:30}] {pos}/{len} episodes  {msg}  ({elapsed} elapsed, ETA {eta})",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        b.set_prefix(format!(
            "{} {} seed {}",
            config.algo, config.task, config.seed
        ));
        b
    };
    let opts = TrainOptions {
        resume: args.resume,
        stop_after: None,
        source_rev: source_rev(),
    };
    let mut progress = |row: &EpisodeRow, _total: usize| {
        bar.set_position(row.episode as u64);
        bar.set_message(format!(
            "ER {:.1}  ECV {:.1}  CTV {}  λ {:.2}",
            row.eval_er, row.eval_ecv, row.ctv, row.mean_lambda
        ));
    };
    let summary = experiment::train(config, &out, &opts, &mut progress)?;
    bar.finish_and_clear();
    if !args.quiet {
        println!(
            "{}: {} episodes, {} steps, final ER {:.2}, final ECV {:.2}, CTV {}, {:.1} steps/s",
            out.display(),
            summary.episodes,
            summary.env_steps,
            summary.final_eval_er,
            summary.final_eval_ecv,
            summary.ctv,
            summary.steps_per_s
        );
    }
    Ok(())
}

/// Run `eval`; prints ER, ECV and interventions.
pub fn run_eval(args: &EvalArgs) -> Result<()> {
    let state = load_state(&args.run)?;
    let cfg = &state.config;
    let id = experiment::task_id(cfg)?;
    let mut env = tasks::make(id, EpisodeMode::Eval);
    let spec = env.spec().clone();
    let bytes = match &args.bundle {
        Some(p) => std::fs::read(p).with_context(|| format!("reading {}", p.display()))?,
        None => experiment::current_bundle(&state, &spec, &source_rev())?,
    };
    let mut rng = Seeds::new(args.seed).rng(Stream::Eval);
    let r = evaluate(
        &bytes,
        env.as_mut(),
        args.episodes,
        cfg.eval_max_steps,
        cfg.shield && cfg.certificate,
        &mut rng,
    )?;
    println!(
        "{} episodes: ER {:.3}  ECV {:.3}  line-search interventions {}",
        args.episodes, r.er, r.ecv, r.interventions
    );
    Ok(())
}

/// Run `export`.
pub fn run_export(args: &ExportArgs) -> Result<()> {
    let state = load_state(&args.run)?;
    let cfg = &state.config;
    let env = tasks::make(experiment::task_id(cfg)?, EpisodeMode::Eval);
    let spec = env.spec();
    let bytes = experiment::current_bundle(&state, spec, &source_rev())?;
    crate::checkpoint::write_atomic(&args.out, &bytes)?;
    println!(
        "{}: f32 bundle, {} bytes, {} env steps",
        args.out.display(),
        bytes.len(),
        state.env_steps
    );
    Ok(())
}
