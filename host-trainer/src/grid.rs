//! The experiment grid (`host-trainer experiment`): algorithms × seeds of one task and preset,
//! each run a separate `host-trainer train` process in its own folder `OUT/<algo>-s<seed>`.
//!
//! [`plan`] decides, from the run folders alone, what each run needs: nothing (its
//! `summary.json` says `finished = true`), `--resume` (a `checkpoint.bin` is there but the run is
//! not finished: it was killed), or a fresh start. [`run_grid`] executes exactly the plan's
//! [`PlannedRun::action`]s, at most `jobs` children at a time, and reports each result as it
//! arrives; [`slurm_script`] writes the same grid as an sbatch array with the same command lines
//! and the same skip / resume rule in shell. The tables and the figure are [`crate::results`].

use crate::config::{Algo, TrainConfig};
use crate::metrics::Summary;
use anyhow::{bail, Context, Result};
use std::collections::VecDeque;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{mpsc, Mutex};
use std::time::{Duration, Instant};

/// One grid: `algos × seeds 0..seeds` of `task` under `preset` (plus `--set` overrides), in `out`.
#[derive(Clone, Debug, PartialEq)]
pub struct GridSpec {
    /// Task id.
    pub task: String,
    /// Algorithm ids, in table order.
    pub algos: Vec<String>,
    /// Number of seeds: seeds `0..seeds`.
    pub seeds: u64,
    /// Preset name or path, passed to every `train`.
    pub preset: String,
    /// `KEY=VALUE` overrides, passed to every `train` as `--set`.
    pub set: Vec<String>,
    /// The grid folder: one run folder per (algorithm, seed) below it.
    pub out: PathBuf,
}

/// One run of a grid.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RunSpec {
    /// Algorithm id.
    pub algo: String,
    /// Master seed.
    pub seed: u64,
    /// Run folder (`OUT/<algo>-s<seed>`).
    pub dir: PathBuf,
}

/// The folder name of a run inside its grid folder: `<algo>-s<seed>`.
pub fn run_dir_name(algo: &str, seed: u64) -> String {
    format!("{algo}-s{seed}")
}

impl GridSpec {
    /// Check the grid before anything runs: at least one algorithm and one seed, no algorithm
    /// twice, and every algorithm's config resolves (known task, algorithm, preset and keys), so
    /// a typo fails here instead of in every child.
    pub fn validate(&self) -> Result<()> {
        if self.algos.is_empty() {
            bail!("--algos is empty");
        }
        if self.seeds == 0 {
            bail!("--seeds must be at least 1");
        }
        for (i, a) in self.algos.iter().enumerate() {
            if self.algos[..i].contains(a) {
                bail!("algorithm {a:?} is listed twice in --algos");
            }
            a.parse::<Algo>()?;
            let mut set = self.set.clone();
            set.push(format!("algo={a}"));
            TrainConfig::resolve(&self.preset, &self.task, &set)
                .with_context(|| format!("the config of {a} on {}", self.task))?;
        }
        Ok(())
    }

    /// Every run, algorithm-major (all seeds of the first algorithm first).
    pub fn runs(&self) -> Vec<RunSpec> {
        self.algos
            .iter()
            .flat_map(|a| {
                (0..self.seeds).map(move |seed| RunSpec {
                    algo: a.clone(),
                    seed,
                    dir: self.out.join(run_dir_name(a, seed)),
                })
            })
            .collect()
    }

    /// The arguments of the child `host-trainer` for `run` (program name excluded):
    /// `train --task T --algo A --seed S --preset P --quiet --threads 1 --out DIR [--set k=v]…
    /// [--resume]`.
    pub fn train_args(&self, run: &RunSpec, resume: bool) -> Vec<String> {
        self.args_with(
            &run.algo,
            &run.seed.to_string(),
            &run.dir.to_string_lossy(),
            resume,
        )
    }

    /// [`GridSpec::train_args`] with the run's fields given as words (the Slurm script passes
    /// placeholders for its shell variables).
    fn args_with(&self, algo: &str, seed: &str, dir: &str, resume: bool) -> Vec<String> {
        let mut a: Vec<String> = [
            "train",
            "--task",
            &self.task,
            "--algo",
            algo,
            "--seed",
            seed,
            "--preset",
            &self.preset,
            "--quiet",
            "--threads",
            "1",
            "--out",
            dir,
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        for kv in &self.set {
            a.push("--set".into());
            a.push(kv.clone());
        }
        if resume {
            a.push("--resume".into());
        }
        a
    }
}

/// What a run folder holds, as far as the grid is concerned.
#[derive(Clone, Debug, PartialEq)]
pub enum RunState {
    /// Nothing usable: start the run.
    Fresh,
    /// A checkpoint and no finished summary: the run was killed; continue it with `--resume`.
    Resume,
    /// `summary.json` says `finished = true`: skip the run.
    Finished(Summary),
}

/// The state of `run`'s folder. A `summary.json` of another task, algorithm or seed is an error
/// (the folder belongs to another grid), as is one that does not parse.
pub fn run_state(task: &str, run: &RunSpec) -> Result<RunState> {
    let summary_path = run.dir.join("summary.json");
    if summary_path.exists() {
        let s = read_summary(&run.dir)?;
        if s.task != task || s.algo != run.algo || s.seed != run.seed {
            bail!(
                "{} holds {} on {} seed {}, not {} on {task} seed {}",
                run.dir.display(),
                s.algo,
                s.task,
                s.seed,
                run.algo,
                run.seed
            );
        }
        if s.finished {
            return Ok(RunState::Finished(s));
        }
    }
    if crate::checkpoint::checkpoint_path(&run.dir).exists() {
        Ok(RunState::Resume)
    } else {
        Ok(RunState::Fresh)
    }
}

/// Read and parse `dir/summary.json`.
pub fn read_summary(dir: &Path) -> Result<Summary> {
    let p = dir.join("summary.json");
    let text = std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", p.display()))
}

/// One run of the plan and what it needs.
#[derive(Clone, Debug, PartialEq)]
pub struct PlannedRun {
    /// The run.
    pub run: RunSpec,
    /// Its folder's state.
    pub state: RunState,
    /// Config keys whose value in the folder's `config.toml` differs from what the grid's
    /// arguments resolve to (`key: folder → grid`). A finished run is still skipped and a killed
    /// one resumes with its own config, so the caller warns about these.
    pub config_diff: Vec<String>,
}

impl PlannedRun {
    /// `None`: nothing to do (finished). `Some(resume)`: spawn a child, with `--resume` when
    /// `resume`.
    pub fn action(&self) -> Option<bool> {
        match self.state {
            RunState::Finished(_) => None,
            RunState::Resume => Some(true),
            RunState::Fresh => Some(false),
        }
    }
}

/// The plan of `grid`: every run with its folder's state, in [`GridSpec::runs`] order. The
/// runner spawns a child for exactly the runs whose [`PlannedRun::action`] is `Some`.
pub fn plan(grid: &GridSpec) -> Result<Vec<PlannedRun>> {
    grid.runs()
        .into_iter()
        .map(|run| {
            let state = run_state(&grid.task, &run)?;
            let config_diff = config_diff(grid, &run)?;
            Ok(PlannedRun {
                run,
                state,
                config_diff,
            })
        })
        .collect()
}

/// The keys of `run`'s `config.toml` whose values differ from the config `train` would resolve
/// from the grid's arguments (empty when the folder has no `config.toml`). Keys present on one
/// side only (derived fields, keys of another version) are not compared.
pub fn config_diff(grid: &GridSpec, run: &RunSpec) -> Result<Vec<String>> {
    let path = run.dir.join("config.toml");
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(Vec::new());
    };
    let have: toml::Table = text
        .parse()
        .with_context(|| format!("parsing {}", path.display()))?;
    // The overrides in the order `train` appends them.
    let mut set = grid.set.clone();
    set.push(format!("algo={}", run.algo));
    set.push(format!("seed={}", run.seed));
    set.push("threads=1".into());
    let want: toml::Table = TrainConfig::resolve(&grid.preset, &grid.task, &set)?
        .to_toml()?
        .parse()?;
    Ok(want
        .iter()
        .filter_map(|(k, w)| {
            let h = have.get(k)?;
            (h != w).then(|| format!("{k}: {h} → {w}"))
        })
        .collect())
}

/// How one run of [`run_grid`] ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    /// Finished before this invocation; no child was spawned.
    Skipped(Summary),
    /// The child exited 0 and its `summary.json` says finished.
    Done {
        /// The run's summary.
        summary: Summary,
        /// Whether the child continued a checkpoint.
        resumed: bool,
        /// Wall time of the child process.
        elapsed: Duration,
    },
    /// The child could not start, exited nonzero, or left an unfinished run.
    Failed(String),
}

/// One run's result.
#[derive(Clone, Debug, PartialEq)]
pub struct RunResult {
    /// The run.
    pub run: RunSpec,
    /// How it ended.
    pub outcome: Outcome,
}

/// The progress line of a result: `[k/n] algo seed S: ER …, ECV …, CTV …, wall … s (DIR)`.
pub fn progress_line(k: usize, n: usize, r: &RunResult) -> String {
    let head = format!("[{k}/{n}] {} seed {}", r.run.algo, r.run.seed);
    let figures = |s: &Summary| {
        format!(
            "ER {:.2}, ECV {:.2}, CTV {}, wall {:.0} s",
            s.final_eval_er, s.final_eval_ecv, s.ctv, s.wall_time_s
        )
    };
    match &r.outcome {
        Outcome::Skipped(s) => format!(
            "{head}: already finished, skipped ({}) ({})",
            figures(s),
            r.run.dir.display()
        ),
        Outcome::Done {
            summary,
            resumed,
            elapsed,
        } => format!(
            "{head}: {}{} ({:.0} s in this process) ({})",
            if *resumed { "resumed, " } else { "" },
            figures(summary),
            elapsed.as_secs_f64(),
            r.run.dir.display()
        ),
        Outcome::Failed(why) => format!("{head}: FAILED ({}): {why}", r.run.dir.display()),
    }
}

/// The log file of a run's child (stdout and stderr, appended across attempts).
pub fn log_path(run_dir: &Path) -> PathBuf {
    run_dir.join("train.log")
}

/// Run the plan: report every finished run as skipped first, then spawn `exe` with
/// [`GridSpec::train_args`] for each run whose [`PlannedRun::action`] is `Some`, at most `jobs`
/// at a time, each child's output appended to its [`log_path`]. `on_result` is called on this
/// thread once per run, as results arrive; a failed child does not stop the others. Returns the
/// results in plan order.
pub fn run_grid(
    grid: &GridSpec,
    plan: &[PlannedRun],
    exe: &Path,
    jobs: usize,
    on_result: &mut dyn FnMut(&RunResult),
) -> Vec<RunResult> {
    let mut results: Vec<Option<RunResult>> = vec![None; plan.len()];
    let mut queue = VecDeque::new();
    for (i, p) in plan.iter().enumerate() {
        match (&p.state, p.action()) {
            (RunState::Finished(s), _) => {
                let r = RunResult {
                    run: p.run.clone(),
                    outcome: Outcome::Skipped(s.clone()),
                };
                on_result(&r);
                results[i] = Some(r);
            }
            (_, Some(resume)) => queue.push_back((i, resume)),
            (_, None) => unreachable!("only finished runs have no action"),
        }
    }
    let workers = jobs.max(1).min(queue.len());
    let queue = Mutex::new(queue);
    let (tx, rx) = mpsc::channel::<(usize, RunResult)>();
    std::thread::scope(|scope| {
        for _ in 0..workers {
            let tx = tx.clone();
            let queue = &queue;
            scope.spawn(move || loop {
                let next = queue.lock().map(|mut q| q.pop_front()).unwrap_or(None);
                let Some((i, resume)) = next else { break };
                let run = plan[i].run.clone();
                let outcome = match run_child(grid, &run, exe, resume) {
                    Ok((summary, elapsed)) => Outcome::Done {
                        summary,
                        resumed: resume,
                        elapsed,
                    },
                    Err(e) => Outcome::Failed(format!("{e:#}")),
                };
                if tx.send((i, RunResult { run, outcome })).is_err() {
                    break;
                }
            });
        }
        drop(tx);
        for (i, r) in rx {
            on_result(&r);
            results[i] = Some(r);
        }
    });
    results.into_iter().flatten().collect()
}

/// Spawn one child and wait for it; its summary when it finished the run.
fn run_child(
    grid: &GridSpec,
    run: &RunSpec,
    exe: &Path,
    resume: bool,
) -> Result<(Summary, Duration)> {
    std::fs::create_dir_all(&run.dir).with_context(|| format!("creating {}", run.dir.display()))?;
    let args = grid.train_args(run, resume);
    let log_file = log_path(&run.dir);
    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_file)
        .with_context(|| format!("opening {}", log_file.display()))?;
    writeln!(log, "# {} {}", exe.display(), args.join(" "))?;
    let start = Instant::now();
    let mut cmd = Command::new(exe);
    cmd.args(&args)
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log);
    let status = spawn_and_wait(&mut cmd).with_context(|| format!("starting {}", exe.display()))?;
    let elapsed = start.elapsed();
    if !status.success() {
        bail!(
            "`train` {status}; last lines of {}:\n{}",
            log_file.display(),
            tail(&log_file, 12)
        );
    }
    let summary = read_summary(&run.dir)?;
    if !summary.finished {
        bail!(
            "`train` exited 0 but {} says unfinished ({} episodes)",
            run.dir.join("summary.json").display(),
            summary.episodes
        );
    }
    Ok((summary, elapsed))
}

/// Spawn and wait, retrying a spawn that failed with ETXTBSY (Linux: the executable was just
/// written and another thread's fork still holds it open for writing).
fn spawn_and_wait(cmd: &mut Command) -> std::io::Result<std::process::ExitStatus> {
    const ETXTBSY: i32 = 26;
    let mut tries = 0;
    loop {
        match cmd.spawn() {
            Ok(mut child) => return child.wait(),
            Err(e) if e.raw_os_error() == Some(ETXTBSY) && tries < 20 => {
                tries += 1;
                std::thread::sleep(Duration::from_millis(50));
            }
            Err(e) => return Err(e),
        }
    }
}

/// The last `n` lines of a text file, indented (empty when unreadable).
fn tail(path: &Path, n: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..]
        .iter()
        .map(|l| format!("    {l}\n"))
        .collect()
}

/// `s` as one shell word: unchanged when it is made of safe characters, else single-quoted.
pub fn shell_quote(s: &str) -> String {
    let safe = !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "_-./=:,+@%".contains(c));
    if safe {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

/// An sbatch array script for `grid`: array task `i` is run `i` of [`GridSpec::runs`]
/// (`#SBATCH --array=0-(n−1)`), running `exe` (overridable by `$HOST_TRAINER`) with the same
/// [`GridSpec::train_args`] as [`run_grid`], skipping a finished run, adding `--resume` when a
/// checkpoint exists, writing into the same run folders (paths relative to the submission
/// directory) and Slurm's own log to `OUT/slurm-<job>_<task>.out`. `extra` lines are added as
/// `#SBATCH <extra>` (e.g. `--time=04:00:00`, `--partition=cpu`).
pub fn slurm_script(grid: &GridSpec, exe: &Path, extra: &[String]) -> Result<String> {
    let runs = grid.runs();
    if runs.is_empty() {
        bail!("the grid has no runs");
    }
    let out = grid.out.to_string_lossy();
    if out.chars().any(char::is_whitespace) {
        bail!("--out {out:?} has whitespace, which #SBATCH lines cannot carry");
    }
    let mut s = String::new();
    let _ = writeln!(s, "#!/bin/bash");
    let _ = writeln!(
        s,
        "# Written by `host-trainer experiment --emit slurm`: {} runs of {} (preset {}),",
        runs.len(),
        grid.task,
        grid.preset
    );
    let _ = writeln!(
        s,
        "# algorithms {} x seeds 0..{}. Submit from the directory the paths are relative to:",
        grid.algos.join(","),
        grid.seeds
    );
    let _ = writeln!(s, "#   sbatch {out}/experiment.sbatch");
    let _ = writeln!(
        s,
        "# then `host-trainer experiment --collect {out}` builds the tables and the figure."
    );
    let _ = writeln!(
        s,
        "#SBATCH --job-name={}",
        shell_quote(&format!("ht-{}", grid.task))
    );
    let _ = writeln!(s, "#SBATCH --array=0-{}", runs.len() - 1);
    let _ = writeln!(s, "#SBATCH --ntasks=1");
    let _ = writeln!(s, "#SBATCH --cpus-per-task=1");
    let _ = writeln!(s, "#SBATCH --output={out}/slurm-%A_%a.out");
    for e in extra {
        if e.contains('\n') {
            bail!("--sbatch {e:?} spans lines");
        }
        let _ = writeln!(s, "#SBATCH {e}");
    }
    let _ = writeln!(s, "set -euo pipefail");
    let _ = writeln!(
        s,
        "HOST_TRAINER=\"${{HOST_TRAINER:-{}}}\"",
        shell_quote(&exe.to_string_lossy())
    );
    let _ = writeln!(s, "case \"${{SLURM_ARRAY_TASK_ID:?not an array task}}\" in");
    for (i, r) in runs.iter().enumerate() {
        let _ = writeln!(
            s,
            "  {i}) algo={} seed={} out={} ;;",
            shell_quote(&r.algo),
            r.seed,
            shell_quote(&r.dir.to_string_lossy())
        );
    }
    let _ = writeln!(
        s,
        "  *) echo \"array task $SLURM_ARRAY_TASK_ID is not in the grid (0-{})\" >&2; exit 2 ;;",
        runs.len() - 1
    );
    let _ = writeln!(s, "esac");
    let _ = writeln!(
        s,
        "if [ -f \"$out/summary.json\" ] && grep -q '\"finished\": true' \"$out/summary.json\"; then"
    );
    let _ = writeln!(s, "  echo \"$out: already finished, skipped\"");
    let _ = writeln!(s, "  exit 0");
    let _ = writeln!(s, "fi");
    // The runner's command line, the run's fields replaced by the shell variables set above.
    const ALGO: &str = "\u{1}algo";
    const SEED: &str = "\u{1}seed";
    const OUT: &str = "\u{1}out";
    let words: Vec<String> = grid
        .args_with(ALGO, SEED, OUT, false)
        .iter()
        .map(|w| match w.as_str() {
            ALGO => "\"$algo\"".to_string(),
            SEED => "\"$seed\"".to_string(),
            OUT => "\"$out\"".to_string(),
            _ => shell_quote(w),
        })
        .collect();
    let cmd = format!("\"$HOST_TRAINER\" {}", words.join(" "));
    let _ = writeln!(s, "if [ -f \"$out/checkpoint.bin\" ]; then");
    let _ = writeln!(s, "  exec {cmd} --resume");
    let _ = writeln!(s, "else");
    let _ = writeln!(s, "  exec {cmd}");
    let _ = writeln!(s, "fi");
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(out: &str) -> GridSpec {
        GridSpec {
            task: "cartpole-move".into(),
            algos: vec!["drpo".into(), "mbpo".into()],
            seeds: 3,
            preset: "quick".into(),
            set: vec!["episodes=2".into(), "note=it's".into()],
            out: PathBuf::from(out),
        }
    }

    #[test]
    fn runs_are_algorithm_major_in_their_own_folders() {
        let g = grid("results/cartpole-move");
        let runs = g.runs();
        assert_eq!(runs.len(), 6);
        assert_eq!(
            (runs[4].algo.as_str(), runs[4].seed),
            ("mbpo", 1),
            "{runs:?}"
        );
        assert_eq!(runs[4].dir, PathBuf::from("results/cartpole-move/mbpo-s1"));
        let a = g.train_args(&runs[4], false);
        assert_eq!(
            a.join(" "),
            "train --task cartpole-move --algo mbpo --seed 1 --preset quick --quiet --threads 1 \
             --out results/cartpole-move/mbpo-s1 --set episodes=2 --set note=it's"
        );
        let mut r = a.clone();
        r.push("--resume".into());
        assert_eq!(g.train_args(&runs[4], true), r);
    }

    #[test]
    fn validation_names_the_problem() {
        let mut g = grid("x");
        g.set.clear();
        g.validate().unwrap();
        g.algos.push("drpo".into());
        assert!(g.validate().unwrap_err().to_string().contains("twice"));
        g.algos = vec!["nope".into()];
        assert!(format!("{:#}", g.validate().unwrap_err()).contains("unknown algorithm"));
        g.algos = vec!["drpo".into()];
        g.seeds = 0;
        assert!(g.validate().unwrap_err().to_string().contains("--seeds"));
    }

    #[test]
    fn shell_quoting() {
        assert_eq!(shell_quote("results/a-s0"), "results/a-s0");
        assert_eq!(shell_quote("it's"), r"'it'\''s'");
        assert_eq!(shell_quote("a b"), "'a b'");
        assert_eq!(shell_quote(""), "''");
    }

    #[test]
    fn slurm_script_has_one_array_task_per_run_and_the_runner_command_line() {
        let g = grid("results/cartpole-move");
        let s = slurm_script(
            &g,
            Path::new("/opt/ht/host-trainer"),
            &["--time=01:00:00".into()],
        )
        .unwrap();
        assert!(s.contains("#SBATCH --array=0-5\n"), "{s}");
        assert!(s.contains("#SBATCH --time=01:00:00\n"));
        assert!(s.contains("  4) algo=mbpo seed=1 out=results/cartpole-move/mbpo-s1 ;;\n"));
        assert!(s.contains(
            "exec \"$HOST_TRAINER\" train --task cartpole-move --algo \"$algo\" --seed \"$seed\" \
             --preset quick --quiet --threads 1 --out \"$out\" --set episodes=2 \
             --set 'note=it'\\''s' --resume\n"
        ));
        assert!(s.contains("HOST_TRAINER=\"${HOST_TRAINER:-/opt/ht/host-trainer}\""));
    }
}
