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
    /// Algorithm id (`host-trainer algos` lists them).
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
    /// Evaluate the folder's final bundle (`bundle-f32.bin`) on the standard paired episodes
    /// and write `final-eval.json`, as a finished run does; needs only `config.toml` and the
    /// bundle, so runs whose checkpoints an older build wrote work too.
    #[arg(long, conflicts_with_all = ["bundle", "episodes", "seed"])]
    pub final_eval: bool,
}

/// `host-trainer export`: write the f32 bundle of a run's current networks.
#[derive(Args, Debug, Clone)]
pub struct ExportArgs {
    /// Run directory.
    #[arg(long)]
    pub run: PathBuf,
    /// Output bundle path (int8: the export report is written beside it as `NAME.export.json`).
    #[arg(long)]
    pub out: PathBuf,
    /// `f32`: the run's current networks as they are. `int8`: quantized with activation ranges
    /// and an int8 margin calibrated on the run's buffers, measured on held-out episodes
    /// (README-export.md, "Calibrated int8 export").
    #[arg(long, default_value = "f32", value_parser = ["f32", "int8"])]
    pub precision: String,
    /// int8: the f32 bundle to quantize (e.g. the certified one, margin included) instead of the
    /// run's current networks.
    #[arg(long, value_name = "F32.bin")]
    pub bundle: Option<PathBuf>,
    /// int8: states drawn from each of the run's buffers (real, virtual, coverage).
    #[arg(long, default_value_t = 4096)]
    pub calibration: usize,
    /// int8: held-out state-action pairs from evaluation episodes (at least).
    #[arg(long, default_value_t = 10_000)]
    pub held_out: usize,
    /// int8: closed-loop evaluation episodes of each precision.
    #[arg(long, default_value_t = 10)]
    pub episodes: usize,
    /// int8: seed of every draw.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// int8: refuse (write nothing, exit 1) below this switch-decision or chosen-k agreement.
    #[arg(long, default_value_t = 0.995)]
    pub min_agreement: f64,
    /// int8: refuse above this many held-out pairs the f32 bundle rejects and the int8 one passes.
    #[arg(long, default_value_t = 0)]
    pub max_unsafe_passes: usize,
    /// int8: share of each tensor's calibration values its range covers (1: min to max; lower
    /// saturates outliers for finer resolution elsewhere).
    #[arg(long, default_value_t = 1.0)]
    pub range_coverage: f64,
    /// int8: also write every held-out pair (observation, action, both certificates, both
    /// decisions) to this CSV, for studies of the precision (`tools/python/precision_study.py`).
    #[arg(long, value_name = "PAIRS.csv")]
    pub held_out_csv: Option<PathBuf>,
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
            "{}: {} episodes, {} steps, final ER {:.2}, final ECV {:.2}, tail ER {:.2} (last {}), CTV {}, {:.1} steps/s",
            out.display(),
            summary.episodes,
            summary.env_steps,
            summary.final_eval_er,
            summary.final_eval_ecv,
            summary.tail_eval_er,
            summary.tail_episodes,
            summary.ctv,
            summary.steps_per_s
        );
    }
    Ok(())
}

/// Run `eval`; prints ER, ECV and interventions.
pub fn run_eval(args: &EvalArgs) -> Result<()> {
    if args.final_eval {
        let fe = crate::final_eval::write_final_eval(&args.run)?;
        println!(
            "{}: {} episodes (seed {}): ER {:.3}  ECV {:.3}  episodes with a violation {}  \
             line-search interventions {}",
            crate::final_eval::final_eval_path(&args.run).display(),
            fe.episodes,
            fe.seed,
            fe.er,
            fe.ecv,
            fe.violating_episodes,
            fe.interventions
        );
        return Ok(());
    }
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
        "{} episodes: ER {:.3}  ECV {:.3}  episodes with a violation {}  line-search \
         interventions {}",
        args.episodes, r.er, r.ecv, r.violating_episodes, r.interventions
    );
    Ok(())
}

/// Run `export`: `Ok(true)` when written, `Ok(false)` when an int8 export was refused (nothing
/// written; the caller exits 1).
pub fn run_export(args: &ExportArgs) -> Result<bool> {
    if args.precision == "f32" && args.bundle.is_some() {
        anyhow::bail!("--bundle is for --precision int8 (an f32 export writes the run's networks)");
    }
    let state = load_state(&args.run)?;
    let cfg = &state.config;
    let env = tasks::make(experiment::task_id(cfg)?, EpisodeMode::Eval);
    let spec = env.spec();
    let f32_bytes = match &args.bundle {
        Some(p) => std::fs::read(p).with_context(|| format!("reading {}", p.display()))?,
        None => experiment::current_bundle(&state, spec, &source_rev())?,
    };
    if args.precision == "f32" {
        crate::checkpoint::write_atomic(&args.out, &f32_bytes)?;
        println!(
            "{}: f32 bundle, {} bytes, {} env steps",
            args.out.display(),
            f32_bytes.len(),
            state.env_steps
        );
        return Ok(true);
    }
    let opts = crate::calibrate::CalibrateOptions {
        per_buffer: args.calibration,
        held_out: args.held_out,
        episodes: args.episodes,
        seed: args.seed,
        min_agreement: args.min_agreement,
        max_unsafe_passes: args.max_unsafe_passes,
        range_coverage: args.range_coverage,
    };
    crate::calibrate::check_options(&opts)?;
    let (bytes, report, rows) = crate::calibrate::calibrated_int8_rows(&f32_bytes, &state, &opts)?;
    print!("{}", crate::calibrate::render(&report));
    if let Some(p) = &args.held_out_csv {
        // Written even when the export is refused: the pairs explain the refusal.
        crate::checkpoint::write_atomic(p, crate::calibrate::held_out_csv(&rows).as_bytes())?;
        println!("{}: {} held-out pairs", p.display(), rows.len());
    }
    if report.refused.is_some() {
        eprintln!(
            "export refused: nothing written (lower --min-agreement or raise --max-unsafe-passes to accept)"
        );
        return Ok(false);
    }
    let json = serde_json::to_string_pretty(&report)?;
    crate::checkpoint::write_atomic(&args.out, &bytes)?;
    crate::checkpoint::write_atomic(&report_path(&args.out), json.as_bytes())?;
    println!(
        "{}: int8 bundle, {} bytes, margin {}, crc {}; report {}",
        args.out.display(),
        bytes.len(),
        report.margin,
        report.int8_crc,
        report_path(&args.out).display()
    );
    Ok(true)
}

/// `weights/NAME.bin` → `weights/NAME.export.json`.
pub fn report_path(out: &std::path::Path) -> PathBuf {
    out.with_extension("export.json")
}
