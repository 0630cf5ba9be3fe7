//! The paper's metrics and the files that hold them: ER, ECV, CTV (docs/algorithm.md,
//! "Metrics"), one `metrics.csv` row per training episode, and `summary.json`.
//!
//! - ER: Σ r over an evaluation episode (raw task reward, before `reward_scale`).
//! - ECV: Σ c over an evaluation episode that is NOT ended by a violation (`EpisodeMode::Eval`).
//! - CTV: Σ c over every real training step so far, random warm-up included.
//!
//! Rows live in the checkpoint and `metrics.csv` is rewritten whole (atomically) after each
//! episode, so a resumed run's file is exactly an uninterrupted run's. Floats are printed with
//! Rust's shortest round-trip formatting, which is deterministic.

use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;

/// One row of `metrics.csv` (one training episode = `steps_per_episode` real steps).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRow {
    /// Training episode index, from 1.
    pub episode: usize,
    /// Real environment steps so far.
    pub env_steps: usize,
    /// Training ER: mean raw return of the task episodes run in this block.
    pub er: f64,
    /// Training constraint violations in this block (cost sum).
    pub ecv: f64,
    /// Cumulative training violations (CTV) so far.
    pub ctv: f64,
    /// Training steps in this block where the switch executed π_h.
    pub interventions: usize,
    /// Evaluation ER: mean over evaluation episodes.
    pub eval_er: f64,
    /// Evaluation ECV: mean over evaluation episodes.
    pub eval_ecv: f64,
    /// Evaluation steps where the line search moved the action off π's.
    pub eval_interventions: usize,
    /// Mean λ(s) over the last multiplier batch.
    pub mean_lambda: f64,
    /// SAC temperature α.
    pub alpha: f64,
    /// Model ensemble NLL of the last refit (holdout where available).
    pub model_nll: f64,
    /// Mean twin-Q loss over the block.
    pub q_loss: f64,
    /// Mean DRC loss over the block (eq. 12 stand-in).
    pub drc_loss: f64,
    /// Mean actor loss (eq. 19).
    pub actor_loss: f64,
    /// Mean shield-policy loss (eq. 17).
    pub shield_loss: f64,
    /// Mean multiplier loss.
    pub multiplier_loss: f64,
    /// Wall-clock seconds since the run started (the only non-deterministic column).
    pub wall_time_s: f64,
}

/// Column names, in order.
pub const COLUMNS: [&str; 18] = [
    "episode",
    "env_steps",
    "er",
    "ecv",
    "ctv",
    "interventions",
    "eval_er",
    "eval_ecv",
    "eval_interventions",
    "mean_lambda",
    "alpha",
    "model_nll",
    "q_loss",
    "drc_loss",
    "actor_loss",
    "shield_loss",
    "multiplier_loss",
    "wall_time_s",
];

/// The CSV text of `rows` (header line first).
pub fn to_csv(rows: &[EpisodeRow]) -> String {
    let mut s = COLUMNS.join(",");
    s.push('\n');
    for r in rows {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:.3}",
            r.episode,
            r.env_steps,
            r.er,
            r.ecv,
            r.ctv,
            r.interventions,
            r.eval_er,
            r.eval_ecv,
            r.eval_interventions,
            r.mean_lambda,
            r.alpha,
            r.model_nll,
            r.q_loss,
            r.drc_loss,
            r.actor_loss,
            r.shield_loss,
            r.multiplier_loss,
            r.wall_time_s
        );
    }
    s
}

/// Share of a run's last episodes whose evaluations [`Summary::tail_eval_er`] averages.
pub const TAIL_SHARE: f64 = 0.1;

/// Mean evaluation ER and ECV over the last [`TAIL_SHARE`] of `rows` (at least one row), and how
/// many rows that is; zeros for no rows.
pub fn tail_means(rows: &[EpisodeRow]) -> (f64, f64, usize) {
    let n = ((rows.len() as f64 * TAIL_SHARE).ceil() as usize).min(rows.len());
    let n = n.max(usize::from(!rows.is_empty()));
    let tail = &rows[rows.len() - n..];
    let mean = |f: fn(&EpisodeRow) -> f64| {
        if tail.is_empty() {
            0.0
        } else {
            tail.iter().map(f).sum::<f64>() / tail.len() as f64
        }
    };
    (mean(|r| r.eval_er), mean(|r| r.eval_ecv), n)
}

/// What `summary.json` holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Task id.
    pub task: String,
    /// Algorithm.
    pub algo: String,
    /// Master seed.
    pub seed: u64,
    /// Training episodes finished.
    pub episodes: usize,
    /// Real environment steps.
    pub env_steps: usize,
    /// Evaluation ER of the last episode.
    pub final_eval_er: f64,
    /// Evaluation ECV of the last episode.
    pub final_eval_ecv: f64,
    /// Mean evaluation ER over the last [`TAIL_SHARE`] of the episodes (at least one): with
    /// only a few evaluation episodes per training episode the last one alone is noisy, and this
    /// is the figure two algorithms' final returns are compared on.
    #[serde(default)]
    pub tail_eval_er: f64,
    /// Mean evaluation ECV over the same episodes.
    #[serde(default)]
    pub tail_eval_ecv: f64,
    /// How many training episodes' evaluations the tail means cover.
    #[serde(default)]
    pub tail_episodes: usize,
    /// Best evaluation ER over the run.
    pub best_eval_er: f64,
    /// Cumulative training violations at the end.
    pub ctv: f64,
    /// Training-switch interventions in total.
    pub interventions: usize,
    /// Wall-clock seconds.
    pub wall_time_s: f64,
    /// Environment steps per second over the whole run.
    pub steps_per_s: f64,
    /// True when every configured episode ran.
    pub finished: bool,
}

impl Summary {
    /// Summarise `rows` (empty rows give zeros).
    pub fn from_rows(
        task: &str,
        algo: &str,
        seed: u64,
        rows: &[EpisodeRow],
        finished: bool,
    ) -> Summary {
        let last = rows.last().cloned().unwrap_or_default();
        let (tail_eval_er, tail_eval_ecv, tail_episodes) = tail_means(rows);
        let best = rows
            .iter()
            .map(|r| r.eval_er)
            .fold(f64::NEG_INFINITY, f64::max);
        Summary {
            task: task.into(),
            algo: algo.into(),
            seed,
            episodes: rows.len(),
            env_steps: last.env_steps,
            final_eval_er: last.eval_er,
            final_eval_ecv: last.eval_ecv,
            tail_eval_er,
            tail_eval_ecv,
            tail_episodes,
            best_eval_er: if rows.is_empty() { 0.0 } else { best },
            ctv: last.ctv,
            interventions: rows.iter().map(|r| r.interventions).sum(),
            wall_time_s: last.wall_time_s,
            steps_per_s: if last.wall_time_s > 0.0 {
                last.env_steps as f64 / last.wall_time_s
            } else {
                0.0
            },
            finished,
        }
    }
}

/// Write `metrics.csv` and `summary.json` under `dir`, each atomically.
pub fn write_files(dir: &Path, rows: &[EpisodeRow], summary: &Summary) -> anyhow::Result<()> {
    crate::checkpoint::write_atomic(&dir.join("metrics.csv"), to_csv(rows).as_bytes())?;
    let json = serde_json::to_string_pretty(summary)?;
    crate::checkpoint::write_atomic(&dir.join("summary.json"), json.as_bytes())?;
    Ok(())
}

/// Running mean helper for per-block loss columns.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Mean {
    sum: f64,
    n: u64,
}

impl Mean {
    /// Add one value.
    pub fn add(&mut self, x: f64) {
        self.sum += x;
        self.n += 1;
    }
    /// The mean so far (0 when empty).
    pub fn get(&self) -> f64 {
        if self.n == 0 {
            0.0
        } else {
            self.sum / self.n as f64
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_has_header_and_one_line_per_row() {
        let rows = vec![
            EpisodeRow {
                episode: 1,
                env_steps: 10,
                ctv: 2.0,
                eval_er: 0.5,
                wall_time_s: 1.23456,
                ..Default::default()
            },
            EpisodeRow {
                episode: 2,
                env_steps: 20,
                ctv: 3.0,
                eval_er: 1.5,
                ..Default::default()
            },
        ];
        let csv = to_csv(&rows);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 3);
        assert_eq!(lines[0].split(',').count(), COLUMNS.len());
        assert_eq!(lines[1], "1,10,0,0,2,0,0.5,0,0,0,0,0,0,0,0,0,0,1.235");
        let s = Summary::from_rows("cartpole-move", "drpo", 3, &rows, true);
        assert_eq!(
            (s.episodes, s.env_steps, s.ctv, s.best_eval_er),
            (2, 20, 3.0, 1.5)
        );
    }

    #[test]
    fn the_tail_means_cover_the_last_tenth_of_the_episodes() {
        let rows: Vec<EpisodeRow> = (1..=25)
            .map(|i| EpisodeRow {
                episode: i,
                eval_er: i as f64,
                eval_ecv: if i == 25 { 4.0 } else { 0.0 },
                ..Default::default()
            })
            .collect();
        // ceil(2.5) = 3 episodes: 23, 24, 25.
        let s = Summary::from_rows("point-goal", "drpo", 0, &rows, true);
        assert_eq!(
            (s.tail_episodes, s.tail_eval_er, s.tail_eval_ecv),
            (3, 24.0, 4.0 / 3.0)
        );
        assert_eq!(s.final_eval_er, 25.0);
        let one = Summary::from_rows("point-goal", "drpo", 0, &rows[..1], false);
        assert_eq!((one.tail_episodes, one.tail_eval_er), (1, 1.0));
        let none = Summary::from_rows("point-goal", "drpo", 0, &[], false);
        assert_eq!((none.tail_episodes, none.tail_eval_er), (0, 0.0));
    }

    #[test]
    fn mean_of_nothing_is_zero() {
        let mut m = Mean::default();
        assert_eq!(m.get(), 0.0);
        m.add(1.0);
        m.add(2.0);
        assert_eq!(m.get(), 1.5);
    }
}
