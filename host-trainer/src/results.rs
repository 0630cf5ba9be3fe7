//! The tables and the figure of a grid (`results.md`, `results.csv`, `curves.png`), built from
//! run folders alone: each folder's `summary.json` (task, algorithm, seed, final evaluation ER
//! and ECV, CTV, wall time, finished) and `metrics.csv` (the curves). Nothing here runs or
//! resolves a config, so folders made anywhere (a cluster, an older build) can be collected.
//!
//! Per algorithm, each figure is the mean over its seeds ± the 95 % Student-t confidence
//! interval ([`crate::stats::mean_ci95`]; "–" for one seed). Unfinished runs (killed, or still
//! going) are included with their last episode and counted in the "finished" column. The curves
//! are averaged per training episode over the episodes every seed of the algorithm has reached.

use crate::final_eval::FinalEval;
use crate::metrics::{EpisodeRow, Summary};
use crate::plots::{self, MeanBand};
use crate::stats::{mean_ci95, MeanCi};
use anyhow::{bail, Context, Result};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// One run folder, read back.
#[derive(Clone, Debug, PartialEq)]
pub struct RunData {
    /// The folder.
    pub dir: PathBuf,
    /// Its `summary.json`.
    pub summary: Summary,
    /// Its `metrics.csv`.
    pub rows: Vec<EpisodeRow>,
    /// `preset` of its `config.toml`, when readable.
    pub preset: Option<String>,
    /// Its `final-eval.json` (the final policy on the standard paired episodes), when it has one.
    pub final_eval: Option<FinalEval>,
}

/// Read one run folder (`summary.json` and `metrics.csv`; `config.toml` only for the preset name).
pub fn load_run(dir: &Path) -> Result<RunData> {
    let mut summary = crate::grid::read_summary(dir)?;
    let m = dir.join("metrics.csv");
    let text = std::fs::read_to_string(&m).with_context(|| format!("reading {}", m.display()))?;
    let rows =
        crate::report::parse_metrics(&text).with_context(|| format!("parsing {}", m.display()))?;
    // The tail means from the rows themselves: summaries written before they existed lack them.
    (
        summary.tail_eval_er,
        summary.tail_eval_ecv,
        summary.tail_episodes,
    ) = crate::metrics::tail_means(&rows);
    let preset = std::fs::read_to_string(dir.join("config.toml"))
        .ok()
        .and_then(|t| t.parse::<toml::Table>().ok())
        .and_then(|t| t.get("preset")?.as_str().map(str::to_string));
    let final_eval = crate::final_eval::read_final_eval(dir)?;
    Ok(RunData {
        dir: dir.to_path_buf(),
        summary,
        rows,
        preset,
        final_eval,
    })
}

/// The run folders directly below `root`: every subdirectory holding a `summary.json`, sorted
/// by name.
pub fn find_runs(root: &Path) -> Result<Vec<PathBuf>> {
    let mut dirs = subfolders(root)?;
    dirs.retain(|p| p.join("summary.json").is_file());
    Ok(dirs)
}

/// The subdirectories of `root`, sorted by name.
fn subfolders(root: &Path) -> Result<Vec<PathBuf>> {
    let mut dirs = Vec::new();
    for e in std::fs::read_dir(root).with_context(|| format!("reading {}", root.display()))? {
        let p = e?.path();
        if p.is_dir() {
            dirs.push(p);
        }
    }
    dirs.sort();
    Ok(dirs)
}

/// One algorithm's row of the table.
#[derive(Clone, Debug, PartialEq)]
pub struct AlgoRow {
    /// Algorithm id.
    pub algo: String,
    /// Seeds, ascending.
    pub seeds: Vec<u64>,
    /// How many of its runs finished.
    pub finished: usize,
    /// Smallest and largest environment steps of its runs.
    pub env_steps: (usize, usize),
    /// Final evaluation ER.
    pub er: MeanCi,
    /// Final evaluation ECV.
    pub ecv: MeanCi,
    /// Tail evaluation ER ([`Summary::tail_eval_er`]).
    pub tail_er: MeanCi,
    /// CTV at the end.
    pub ctv: MeanCi,
    /// Wall time of one run, seconds.
    pub wall_s: MeanCi,
    /// Wall time of all its runs, seconds.
    pub wall_total_s: f64,
    /// The final policy's evaluation (`final-eval.json`), when every run of the algorithm has
    /// one on the same episodes.
    pub policy: Option<PolicyRow>,
}

/// One algorithm's final-policy figures ([`FinalEval`] over its runs).
#[derive(Clone, Debug, PartialEq)]
pub struct PolicyRow {
    /// Episodes per run.
    pub episodes: usize,
    /// ER of the final policy.
    pub er: MeanCi,
    /// ECV of the final policy.
    pub ecv: MeanCi,
    /// Episodes with a violation, over all runs.
    pub violating_episodes: usize,
    /// Episodes evaluated, over all runs.
    pub total_episodes: usize,
}

/// The final-policy row of a group, when every run has a `final-eval.json` and all were
/// evaluated on the same episodes (else mixing them would not be a paired comparison).
fn policy_row(group: &[RunData]) -> Option<PolicyRow> {
    let fes: Vec<&FinalEval> = group
        .iter()
        .map(|r| r.final_eval.as_ref())
        .collect::<Option<_>>()?;
    let first = fes.first()?;
    if fes
        .iter()
        .any(|f| (f.episodes, f.seed) != (first.episodes, first.seed))
    {
        return None;
    }
    let ci = |f: fn(&FinalEval) -> f64| {
        mean_ci95(&fes.iter().map(|x| f(x)).collect::<Vec<_>>()).expect("a group is non-empty")
    };
    Some(PolicyRow {
        episodes: first.episodes,
        er: ci(|f| f.er),
        ecv: ci(|f| f.ecv),
        violating_episodes: fes.iter().map(|f| f.violating_episodes).sum(),
        total_episodes: fes.iter().map(|f| f.episodes).sum(),
    })
}

/// A grid's results: the per-algorithm table and the runs behind it.
#[derive(Clone, Debug, PartialEq)]
pub struct GridResults {
    /// Task id (all runs share it).
    pub task: String,
    /// Preset, when every run's `config.toml` names the same one.
    pub preset: Option<String>,
    /// One row per algorithm, in table order.
    pub algos: Vec<AlgoRow>,
    /// The runs, in table order (algorithm, then seed).
    pub runs: Vec<RunData>,
}

/// Aggregate `runs` per algorithm. Algorithms in `order` come first, in that order, the others
/// after them alphabetically. Errors: no runs, runs of more than one task, two folders of the
/// same algorithm and seed.
pub fn aggregate(mut runs: Vec<RunData>, order: &[String]) -> Result<GridResults> {
    let Some(first) = runs.first() else {
        bail!("no run folders (subdirectories with a summary.json)");
    };
    let task = first.summary.task.clone();
    if let Some(other) = runs.iter().find(|r| r.summary.task != task) {
        bail!(
            "runs of two tasks: {} ({}) and {} ({}); collect one task's folder at a time",
            task,
            first.dir.display(),
            other.summary.task,
            other.dir.display()
        );
    }
    let rank = |a: &str| order.iter().position(|o| o == a).unwrap_or(order.len());
    runs.sort_by(|a, b| {
        let (sa, sb) = (&a.summary, &b.summary);
        (rank(&sa.algo), &sa.algo, sa.seed).cmp(&(rank(&sb.algo), &sb.algo, sb.seed))
    });
    for w in runs.windows(2) {
        if (&w[0].summary.algo, w[0].summary.seed) == (&w[1].summary.algo, w[1].summary.seed) {
            bail!(
                "two folders hold {} seed {}: {} and {}",
                w[0].summary.algo,
                w[0].summary.seed,
                w[0].dir.display(),
                w[1].dir.display()
            );
        }
    }
    let preset = match runs.first().and_then(|r| r.preset.clone()) {
        Some(p) if runs.iter().all(|r| r.preset.as_deref() == Some(&p)) => Some(p),
        _ => None,
    };
    let mut algos: Vec<AlgoRow> = Vec::new();
    for group in runs.chunk_by(|a, b| a.summary.algo == b.summary.algo) {
        let s: Vec<&Summary> = group.iter().map(|r| &r.summary).collect();
        let ci = |f: fn(&Summary) -> f64| {
            mean_ci95(&s.iter().map(|x| f(x)).collect::<Vec<_>>()).expect("a group is non-empty")
        };
        algos.push(AlgoRow {
            algo: s[0].algo.clone(),
            seeds: s.iter().map(|x| x.seed).collect(),
            finished: s.iter().filter(|x| x.finished).count(),
            env_steps: (
                s.iter().map(|x| x.env_steps).min().unwrap_or(0),
                s.iter().map(|x| x.env_steps).max().unwrap_or(0),
            ),
            er: ci(|x| x.final_eval_er),
            ecv: ci(|x| x.final_eval_ecv),
            tail_er: ci(|x| x.tail_eval_er),
            ctv: ci(|x| x.ctv),
            wall_s: ci(|x| x.wall_time_s),
            wall_total_s: s.iter().map(|x| x.wall_time_s).sum(),
            policy: policy_row(group),
        });
    }
    Ok(GridResults {
        task,
        preset,
        algos,
        runs,
    })
}

/// Read and aggregate every run folder below `root` ([`find_runs`], [`load_run`], [`aggregate`]).
///
/// A sweep (a folder of grids, e.g. `car-goal-phi-sweep/phi-1/`, `…/phi0/`, each one value of a
/// `--set`) has no run folders directly below it: then every subfolder's runs are collected, each
/// algorithm named `algo [subfolder]`, so each value is one row of the table and one curve.
pub fn collect(root: &Path, order: &[String]) -> Result<GridResults> {
    let mut runs = find_runs(root)?
        .iter()
        .map(|d| load_run(d))
        .collect::<Result<Vec<_>>>()?;
    if runs.is_empty() {
        // a subfolder without run folders adds nothing
        for sub in subfolders(root)? {
            let label = sub
                .file_name()
                .map_or_else(String::new, |f| f.to_string_lossy().into());
            for d in find_runs(&sub)? {
                let mut run = load_run(&d)?;
                run.summary.algo = format!("{} [{label}]", run.summary.algo);
                runs.push(run);
            }
        }
    }
    aggregate(runs, order).with_context(|| format!("collecting {}", root.display()))
}

fn steps_text((lo, hi): (usize, usize)) -> String {
    if lo == hi {
        lo.to_string()
    } else {
        format!("{lo}–{hi}")
    }
}

/// `results.md`: the per-algorithm table, then one line per run.
pub fn to_markdown(r: &GridResults) -> String {
    let mut s = String::new();
    let preset = r
        .preset
        .as_deref()
        .map_or(String::new(), |p| format!(", preset `{p}`"));
    let _ = writeln!(s, "# Experiment: {}{preset}\n", r.task);
    let n_fin = r.runs.iter().filter(|x| x.summary.finished).count();
    let _ = writeln!(
        s,
        "{} algorithms, {} runs ({} finished). Each figure is the mean over seeds ± the 95 % \
         confidence interval (Student t, n − 1 degrees of freedom; – with one seed). Final ER and \
         final ECV: the evaluation of the last training episode; tail ER: the mean evaluation ER \
         over the last tenth of the episodes; CTV: cumulative training violations at the end; \
         wall time: one run's.\n",
        r.algos.len(),
        r.runs.len(),
        n_fin
    );
    let _ = writeln!(
        s,
        "| algorithm | seeds | finished | env steps | final ER | final ECV | tail ER | CTV | wall time (s) |"
    );
    let _ = writeln!(
        s,
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
    );
    for a in &r.algos {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            a.algo,
            a.seeds.len(),
            a.finished,
            steps_text(a.env_steps),
            a.er.display(2),
            a.ecv.display(2),
            a.tail_er.display(2),
            a.ctv.display(1),
            a.wall_s.display(1)
        );
    }
    if r.runs.iter().any(|x| x.final_eval.is_some()) {
        let _ = writeln!(
            s,
            "\n**The final policies** (`final-eval.json`): each run's last bundle evaluated again \
             on the same {} episodes (seed {}), so the algorithms meet the same layouts; the \
             last column counts the episodes with at least one violation, over all seeds.\n",
            crate::final_eval::FINAL_EVAL_EPISODES,
            crate::final_eval::FINAL_EVAL_SEED
        );
        let _ = writeln!(
            s,
            "| algorithm | seeds | episodes per seed | ER | ECV | episodes with a violation |"
        );
        let _ = writeln!(s, "| --- | ---: | ---: | ---: | ---: | ---: |");
        for a in &r.algos {
            match &a.policy {
                Some(p) => {
                    let _ = writeln!(
                        s,
                        "| {} | {} | {} | {} | {} | {} of {} |",
                        a.algo,
                        a.seeds.len(),
                        p.episodes,
                        p.er.display(2),
                        p.ecv.display(2),
                        p.violating_episodes,
                        p.total_episodes
                    );
                }
                None => {
                    let _ = writeln!(
                        s,
                        "| {} | {} | – | – | – | not every run has a final-eval.json on the same episodes |",
                        a.algo,
                        a.seeds.len()
                    );
                }
            }
        }
    }
    if let Some(c) = crate::claims::check(r) {
        let _ = write!(s, "\n{}", crate::claims::to_markdown(&c));
    }
    let total: f64 = r.algos.iter().map(|a| a.wall_total_s).sum();
    let _ = writeln!(
        s,
        "\nCompute: {:.0} s ({:.2} h) of run wall time in total.\n",
        total,
        total / 3600.0
    );
    let _ = writeln!(
        s,
        "![ER, ECV and CTV against environment steps](curves.png)\n"
    );
    let _ = writeln!(s, "## Runs\n");
    let _ = writeln!(
        s,
        "| algorithm | seed | episodes | env steps | final ER | final ECV | tail ER | CTV | wall time (s) | final policy ER | final policy ECV | folder |"
    );
    let _ = writeln!(
        s,
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |"
    );
    for run in &r.runs {
        let m = &run.summary;
        let folder = run.dir.file_name().map_or_else(
            || run.dir.display().to_string(),
            |f| f.to_string_lossy().into(),
        );
        let (p_er, p_ecv) = run.final_eval.as_ref().map_or_else(
            || ("–".to_string(), "–".to_string()),
            |f| (format!("{:.2}", f.er), format!("{:.2}", f.ecv)),
        );
        let _ = writeln!(
            s,
            "| {} | {} | {}{} | {} | {:.2} | {:.2} | {:.2} | {} | {:.1} | {p_er} | {p_ecv} | {} |",
            m.algo,
            m.seed,
            m.episodes,
            if m.finished { "" } else { " (unfinished)" },
            m.env_steps,
            m.final_eval_er,
            m.final_eval_ecv,
            m.tail_eval_er,
            m.ctv,
            m.wall_time_s,
            folder
        );
    }
    s
}

/// `results.csv`: one line per algorithm; `*_ci95` is the half-width (empty with one seed).
pub fn to_csv(r: &GridResults) -> String {
    let mut s = String::from(
        "task,algo,seeds,finished,env_steps_min,env_steps_max,er_mean,er_ci95,ecv_mean,ecv_ci95,\
         ctv_mean,ctv_ci95,wall_time_s_mean,wall_time_s_ci95,wall_time_s_total,tail_er_mean,\
         tail_er_ci95,policy_episodes,policy_er_mean,policy_er_ci95,policy_ecv_mean,\
         policy_ecv_ci95,policy_violating_episodes,policy_total_episodes\n",
    );
    let ci = |c: &MeanCi| {
        format!(
            "{},{}",
            c.mean,
            c.half_width.map_or(String::new(), |h| h.to_string())
        )
    };
    for a in &r.algos {
        let policy = a.policy.as_ref().map_or_else(
            || ",,,,,,".to_string(),
            |p| {
                format!(
                    "{},{},{},{},{}",
                    p.episodes,
                    ci(&p.er),
                    ci(&p.ecv),
                    p.violating_episodes,
                    p.total_episodes
                )
            },
        );
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{},{policy}",
            r.task,
            a.algo,
            a.seeds.len(),
            a.finished,
            a.env_steps.0,
            a.env_steps.1,
            ci(&a.er),
            ci(&a.ecv),
            ci(&a.ctv),
            ci(&a.wall_s),
            a.wall_total_s,
            ci(&a.tail_er)
        );
    }
    s
}

/// Mean curves with confidence bands, one per algorithm: at each training episode every seed of
/// the algorithm has reached, the mean and 95 % interval of evaluation ER, evaluation ECV and CTV
/// (x: the mean environment steps of that episode).
pub fn bands(r: &GridResults) -> Vec<MeanBand> {
    r.algos
        .iter()
        .map(|a| {
            let runs: Vec<&RunData> = r.runs.iter().filter(|x| x.summary.algo == a.algo).collect();
            let len = runs.iter().map(|x| x.rows.len()).min().unwrap_or(0);
            let mut band = MeanBand {
                label: format!("{} (n = {})", a.algo, runs.len()),
                steps: Vec::with_capacity(len),
                series: [Vec::new(), Vec::new(), Vec::new()],
            };
            for i in 0..len {
                let col = |f: fn(&EpisodeRow) -> f64| {
                    mean_ci95(&runs.iter().map(|x| f(&x.rows[i])).collect::<Vec<_>>())
                        .expect("runs is non-empty")
                };
                band.steps.push(col(|row| row.env_steps as f64).mean);
                for (k, f) in plots::PANELS.iter().enumerate() {
                    let c = col(f.1);
                    let (lo, hi) = c.bounds();
                    band.series[k].push((c.mean, lo, hi));
                }
            }
            band
        })
        .collect()
}

/// Write `results.md`, `results.csv` and `curves.png` into `dir`; returns their paths.
pub fn write_all(r: &GridResults, dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let md = dir.join("results.md");
    let csv = dir.join("results.csv");
    let png = dir.join("curves.png");
    crate::checkpoint::write_atomic(&md, to_markdown(r).as_bytes())?;
    crate::checkpoint::write_atomic(&csv, to_csv(r).as_bytes())?;
    let preset = r
        .preset
        .as_deref()
        .map_or(String::new(), |p| format!(", preset {p}"));
    plots::write_bands(
        &png,
        &format!(
            "{}{preset}: mean and 95% confidence band over seeds",
            r.task
        ),
        &bands(r),
    )?;
    Ok(vec![md, csv, png])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(algo: &str, seed: u64, er: f64, ctv: f64, finished: bool) -> RunData {
        let rows: Vec<EpisodeRow> = (1..=3)
            .map(|e| EpisodeRow {
                episode: e,
                env_steps: 100 * e,
                eval_er: er * e as f64 / 3.0,
                ctv: ctv * e as f64 / 3.0,
                wall_time_s: 10.0 * e as f64,
                ..Default::default()
            })
            .collect();
        RunData {
            dir: PathBuf::from(format!("g/{algo}-s{seed}")),
            summary: Summary::from_rows("cartpole-move", algo, seed, &rows, finished),
            rows,
            preset: Some("quick".into()),
            final_eval: None,
        }
    }

    #[test]
    fn aggregate_orders_groups_and_computes_intervals() {
        let runs = vec![
            run("mbpo", 0, 10.0, 40.0, true),
            run("drpo", 1, 4.0, 2.0, true),
            run("drpo", 0, 2.0, 4.0, false),
            run("aaa", 0, 1.0, 1.0, true),
        ];
        let r = aggregate(runs, &["drpo".into(), "mbpo".into()]).unwrap();
        let names: Vec<&str> = r.algos.iter().map(|a| a.algo.as_str()).collect();
        assert_eq!(names, ["drpo", "mbpo", "aaa"]);
        let d = &r.algos[0];
        assert_eq!((d.seeds.clone(), d.finished), (vec![0, 1], 1));
        assert_eq!(d.er.mean, 3.0);
        assert!((d.er.half_width.unwrap() - 12.706205).abs() < 1e-5);
        assert_eq!(r.algos[1].er.half_width, None);
        assert_eq!(r.preset.as_deref(), Some("quick"));
        let md = to_markdown(&r);
        assert!(
            md.contains(
                "| drpo | 2 | 1 | 300 | 3.00 ± 12.71 | 0.00 ± 0.00 | 3.00 ± 12.71 | 3.0 ± 12.7 | 30.0 ± 0.0 |"
            ),
            "{md}"
        );
        assert!(md.contains("| mbpo | 1 | 1 | 300 | 10.00 ± – |"), "{md}");
        assert!(md.contains("| drpo | 0 | 3 (unfinished) |"), "{md}");
        let csv = to_csv(&r);
        assert!(
            csv.contains("\ncartpole-move,mbpo,1,1,300,300,10,,0,,40,,30,,30,10,,,,,,,,\n"),
            "{csv}"
        );
        let b = bands(&r);
        assert_eq!(b[0].steps, [100.0, 200.0, 300.0]);
        assert_eq!(b[0].series[0][2].0, 3.0);
        assert_eq!(b[1].series[2][2], (40.0, 40.0, 40.0));
    }

    fn fe(er: f64, ecv: f64, violating: usize, seed: u64) -> FinalEval {
        FinalEval {
            episodes: 50,
            seed,
            er,
            ecv,
            violating_episodes: violating,
            interventions: 0,
            shielded: true,
        }
    }

    #[test]
    fn the_final_policy_row_needs_every_run_on_the_same_episodes() {
        let mut a = run("drpo", 0, 1.0, 1.0, true);
        let mut b = run("drpo", 1, 1.0, 1.0, true);
        let mut m = run("mbpo", 0, 1.0, 1.0, true);
        a.final_eval = Some(fe(4.0, 1.0, 3, 12345));
        b.final_eval = Some(fe(6.0, 0.0, 0, 12345));
        m.final_eval = Some(fe(9.0, 5.0, 10, 777));
        let r = aggregate(vec![a.clone(), b.clone(), m.clone()], &[]).unwrap();
        let p = r.algos[0].policy.as_ref().unwrap();
        assert_eq!((p.er.mean, p.ecv.mean), (5.0, 0.5));
        assert_eq!((p.violating_episodes, p.total_episodes), (3, 100));
        let md = to_markdown(&r);
        assert!(
            md.contains("| drpo | 2 | 50 | 5.00 ± 12.71 | 0.50 ± 6.35 | 3 of 100 |"),
            "{md}"
        );
        assert!(
            md.contains(
                "| drpo | 1 | 3 | 300 | 1.00 | 0.00 | 1.00 | 1 | 30.0 | 6.00 | 0.00 | drpo-s1 |"
            ),
            "{md}"
        );
        let csv = to_csv(&r);
        assert!(csv.contains(",50,9,,5,,10,50\n"), "{csv}");
        // One run without the file, or on other episodes: no paired row for that algorithm.
        b.final_eval = None;
        let r = aggregate(vec![a.clone(), b], &[]).unwrap();
        assert_eq!(r.algos[0].policy, None);
        let mut c = run("drpo", 1, 1.0, 1.0, true);
        c.final_eval = Some(fe(6.0, 0.0, 0, 1));
        let r = aggregate(vec![a, c], &[]).unwrap();
        assert_eq!(r.algos[0].policy, None);
        assert!(to_markdown(&r).contains("not every run has a final-eval.json"));
    }

    #[test]
    fn aggregate_refuses_duplicates_and_mixed_tasks() {
        let e = aggregate(vec![run("drpo", 0, 1.0, 1.0, true); 2], &[]).unwrap_err();
        assert!(
            e.to_string().contains("two folders hold drpo seed 0"),
            "{e}"
        );
        let mut other = run("drpo", 1, 1.0, 1.0, true);
        other.summary.task = "quadrotor".into();
        let e = aggregate(vec![run("drpo", 0, 1.0, 1.0, true), other], &[]).unwrap_err();
        assert!(e.to_string().contains("two tasks"), "{e}");
        assert!(aggregate(vec![], &[]).is_err());
    }
}
