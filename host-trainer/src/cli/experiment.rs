//! `host-trainer experiment`: run a grid of `train` processes ([`crate::grid`]), emit it as a
//! Slurm array (`--emit slurm`), or build the tables and the figure from run folders
//! (`--collect DIR`, [`crate::results`]).

use crate::grid::{self, GridSpec};
use crate::results;
use anyhow::{bail, Context, Result};
use clap::Args;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// `host-trainer experiment`: algorithms × seeds of one task, each run a `train` child process
/// in `OUT/<algo>-s<seed>`; then `OUT/results.md`, `results.csv` and `curves.png`.
#[derive(Args, Debug, Clone)]
pub struct ExperimentArgs {
    /// Task of every run.
    #[arg(long, required_unless_present = "collect")]
    pub task: Option<String>,
    /// Algorithms, comma-separated, in table order (e.g. `drpo,mbpo`).
    #[arg(long, value_delimiter = ',', required_unless_present = "collect")]
    pub algos: Vec<String>,
    /// Number of seeds: seeds 0..N of each algorithm.
    #[arg(long, required_unless_present = "collect")]
    pub seeds: Option<u64>,
    /// Preset of every run (paper, quick, deploy, or a .toml path).
    #[arg(long, required_unless_present = "collect")]
    pub preset: Option<String>,
    /// Grid folder (default results/TASK); with --collect, where the tables go (default: the
    /// collected folder).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Runs at a time (each child trains with one thread).
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// Config override passed to every run, e.g. `--set episodes=20` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Write a scheduler script for the grid instead of running it (OUT/experiment.sbatch).
    #[arg(long, value_parser = ["slurm"], conflicts_with = "collect")]
    pub emit: Option<String>,
    /// With --emit slurm: an extra `#SBATCH` option line, e.g. `--sbatch=--time=04:00:00`
    /// (repeatable).
    #[arg(long = "sbatch", value_name = "OPTION", allow_hyphen_values = true)]
    pub sbatch: Vec<String>,
    /// Build results.md, results.csv and curves.png from the run folders below DIR (made here or
    /// anywhere else); runs nothing.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["task", "algos", "seeds", "preset"])]
    pub collect: Option<PathBuf>,
    /// Print what each run needs (skip, resume, start) and its command line; run nothing.
    #[arg(long, conflicts_with_all = ["collect", "emit"])]
    pub dry_run: bool,
}

impl ExperimentArgs {
    fn grid(&self) -> Result<GridSpec> {
        let (Some(task), Some(seeds), Some(preset)) = (&self.task, self.seeds, &self.preset) else {
            bail!("--task, --algos, --seeds and --preset are required (or --collect DIR)");
        };
        let g = GridSpec {
            task: task.clone(),
            algos: self.algos.clone(),
            seeds,
            preset: preset.clone(),
            set: self.set.clone(),
            out: self
                .out
                .clone()
                .unwrap_or_else(|| Path::new("results").join(task)),
        };
        g.validate()?;
        Ok(g)
    }
}

/// Run `experiment` in the mode its arguments select. Exits with an error (code 2) when a run
/// failed, after the others ran and the tables were written from the runs that exist.
pub fn run_experiment(args: &ExperimentArgs) -> Result<()> {
    if let Some(dir) = &args.collect {
        let r = results::collect(dir, &[])?;
        return write_results(&r, args.out.as_deref().unwrap_or(dir));
    }
    let grid = args.grid()?;
    let exe = std::env::current_exe().context("locating the host-trainer executable")?;
    if args.emit.is_some() {
        let script = grid::slurm_script(&grid, &exe, &args.sbatch)?;
        std::fs::create_dir_all(&grid.out)
            .with_context(|| format!("creating {}", grid.out.display()))?;
        let path = grid.out.join("experiment.sbatch");
        crate::checkpoint::write_atomic(&path, script.as_bytes())?;
        println!(
            "{}: {} array tasks (submit with `sbatch {}` from this directory; then \
             `host-trainer experiment --collect {}`)",
            path.display(),
            grid.runs().len(),
            path.display(),
            grid.out.display()
        );
        return Ok(());
    }
    if !args.sbatch.is_empty() {
        bail!("--sbatch only goes with --emit slurm");
    }
    let plan = grid::plan(&grid)?;
    // A fresh start rewrites config.toml; a finished or resumed run keeps the config it has.
    for p in plan.iter().filter(|p| !p.config_diff.is_empty()) {
        let what = match p.action() {
            None => "finished: skipped",
            Some(true) => "killed: resumed",
            Some(false) => continue,
        };
        eprintln!(
            "warning: {} ({what} with its own config) differs from these arguments' config: {} \
             (use another --out for a new grid)",
            p.run.dir.display(),
            p.config_diff.join(", ")
        );
    }
    if args.dry_run {
        for p in &plan {
            let what = match p.action() {
                None => "skip (finished)",
                Some(true) => "resume",
                Some(false) => "start",
            };
            let cmd = match p.action() {
                None => String::new(),
                Some(resume) => format!(
                    ": {} {}",
                    exe.display(),
                    grid.train_args(&p.run, resume)
                        .iter()
                        .map(|w| grid::shell_quote(w))
                        .collect::<Vec<_>>()
                        .join(" ")
                ),
            };
            println!("{} seed {}: {what}{cmd}", p.run.algo, p.run.seed);
        }
        return Ok(());
    }
    let n = plan.len();
    let todo = plan.iter().filter(|p| p.action().is_some()).count();
    println!(
        "{}: {n} runs ({} finished, {todo} to run, {} at a time)",
        grid.out.display(),
        n - todo,
        args.jobs.max(1).min(todo.max(1))
    );
    let start = Instant::now();
    let mut k = 0;
    let outcomes = grid::run_grid(&grid, &plan, &exe, args.jobs, &mut |r| {
        k += 1;
        let line = grid::progress_line(k, n, r);
        if matches!(r.outcome, grid::Outcome::Failed(_)) {
            eprintln!("{line}");
        } else {
            println!("{line}");
        }
    });
    let failed: Vec<&grid::RunResult> = outcomes
        .iter()
        .filter(|r| matches!(r.outcome, grid::Outcome::Failed(_)))
        .collect();
    println!(
        "grid done in {:.0} s: {} of {n} runs finished",
        start.elapsed().as_secs_f64(),
        n - failed.len()
    );
    let runs = grid
        .runs()
        .iter()
        .filter(|r| r.dir.join("summary.json").is_file())
        .map(|r| results::load_run(&r.dir))
        .collect::<Result<Vec<_>>>()?;
    if !runs.is_empty() {
        let r = results::aggregate(runs, &grid.algos)?;
        write_results(&r, &grid.out)?;
    }
    if !failed.is_empty() {
        let list: Vec<String> = failed
            .iter()
            .map(|r| {
                format!(
                    "{} seed {} (log: {})",
                    r.run.algo,
                    r.run.seed,
                    grid::log_path(&r.run.dir).display()
                )
            })
            .collect();
        bail!(
            "{} of {n} runs failed: {}; rerun the same command to retry them (finished runs are skipped)",
            failed.len(),
            list.join(", ")
        );
    }
    Ok(())
}

fn write_results(r: &results::GridResults, dir: &Path) -> Result<()> {
    let paths = results::write_all(r, dir)?;
    let names: Vec<String> = paths.iter().map(|p| p.display().to_string()).collect();
    println!("{}", names.join(", "));
    Ok(())
}
