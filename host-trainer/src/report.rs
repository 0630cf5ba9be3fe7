//! `host-trainer report`: what a run directory says, in the paper's terms (ER, ECV, CTV) plus the
//! run's own throughput, read back from `metrics.csv` and `config.toml` only, so it works on a
//! run that is still going or was killed.
//!
//! Throughput per episode is `steps_per_episode / Δ wall_time_s` between consecutive rows. The
//! "start" figure is the first episode that ran the whole update mix from its first step (it
//! began after the random warm-up, `warmup_steps`, when learning starts), so the warm-up does not flatter
//! it; "end" is the last episode. Comparing the two shows a late slow-down (subnormals, growing
//! buffers) if there is one.

use crate::config::TrainConfig;
use crate::metrics::{EpisodeRow, Summary, COLUMNS};
use anyhow::{bail, Context, Result};
use serde::Serialize;
use std::path::Path;

/// Parse `metrics.csv` text (the exact header [`COLUMNS`] first, as `metrics::to_csv` writes it).
pub fn parse_metrics(text: &str) -> Result<Vec<EpisodeRow>> {
    let mut lines = text.lines();
    let header = lines.next().context("metrics.csv is empty")?;
    if header != COLUMNS.join(",") {
        bail!(
            "metrics.csv header is `{header}`, expected `{}` (a file of another version?)",
            COLUMNS.join(",")
        );
    }
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate() {
        let n = i + 2;
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != COLUMNS.len() {
            bail!(
                "metrics.csv line {n}: {} fields, expected {}",
                f.len(),
                COLUMNS.len()
            );
        }
        let num = |k: usize| -> Result<f64> {
            f[k].parse::<f64>()
                .with_context(|| format!("metrics.csv line {n}, column {}: `{}`", COLUMNS[k], f[k]))
        };
        let int = |k: usize| -> Result<usize> {
            f[k].parse::<usize>()
                .with_context(|| format!("metrics.csv line {n}, column {}: `{}`", COLUMNS[k], f[k]))
        };
        rows.push(EpisodeRow {
            episode: int(0)?,
            env_steps: int(1)?,
            er: num(2)?,
            ecv: num(3)?,
            ctv: num(4)?,
            interventions: int(5)?,
            eval_er: num(6)?,
            eval_ecv: num(7)?,
            eval_interventions: int(8)?,
            mean_lambda: num(9)?,
            alpha: num(10)?,
            model_nll: num(11)?,
            q_loss: num(12)?,
            drc_loss: num(13)?,
            actor_loss: num(14)?,
            shield_loss: num(15)?,
            multiplier_loss: num(16)?,
            wall_time_s: num(17)?,
        });
    }
    Ok(rows)
}

/// Throughput of one episode.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct EpisodeSpeed {
    /// Episode index (from 1).
    pub episode: usize,
    /// Environment steps per wall-clock second in this episode.
    pub steps_per_s: f64,
}

/// The report of one run directory.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunReport {
    /// What `summary.json` holds, recomputed from the rows (ER, ECV, CTV, wall time, steps/s).
    pub summary: Summary,
    /// Episodes the config asks for.
    pub episodes_planned: usize,
    /// The episode of the best evaluation ER.
    pub best_eval_episode: usize,
    /// Mean evaluation ECV over the last (up to) 10 episodes.
    pub recent_eval_ecv: f64,
    /// The first episode with the whole update mix from its first step.
    pub start: Option<EpisodeSpeed>,
    /// The last episode.
    pub end: Option<EpisodeSpeed>,
    /// Slowest and fastest full-mix episodes.
    pub full_mix_range: Option<(EpisodeSpeed, EpisodeSpeed)>,
    /// Seconds left at the mean pace of the last (up to) 5 full-mix episodes; `None` once
    /// finished or before the first full-mix episode.
    pub eta_s: Option<f64>,
}

/// Build the report from a run's config and rows.
pub fn report(cfg: &TrainConfig, rows: &[EpisodeRow]) -> Result<RunReport> {
    if rows.is_empty() {
        bail!("metrics.csv has no episode yet (the first row is written when episode 1 ends)");
    }
    let per_ep = cfg.steps_per_episode;
    let mut speeds = Vec::with_capacity(rows.len());
    let mut prev_wall = 0.0;
    for r in rows {
        let dt = r.wall_time_s - prev_wall;
        prev_wall = r.wall_time_s;
        let sps = if dt > 0.0 { per_ep as f64 / dt } else { 0.0 };
        speeds.push(EpisodeSpeed {
            episode: r.episode,
            steps_per_s: sps,
        });
    }
    let mix_from = cfg.warmup_steps;
    let full: Vec<EpisodeSpeed> = rows
        .iter()
        .zip(&speeds)
        .filter(|(r, _)| r.env_steps - per_ep >= mix_from)
        .map(|(_, s)| *s)
        .collect();
    let cmp = |a: &&EpisodeSpeed, b: &&EpisodeSpeed| a.steps_per_s.total_cmp(&b.steps_per_s);
    let full_mix_range = match (full.iter().min_by(cmp), full.iter().max_by(cmp)) {
        (Some(lo), Some(hi)) => Some((*lo, *hi)),
        _ => None,
    };
    let best_eval_episode = rows
        .iter()
        .fold((f64::NEG_INFINITY, 0), |a, r| {
            if r.eval_er > a.0 {
                (r.eval_er, r.episode)
            } else {
                a
            }
        })
        .1;
    let recent = &rows[rows.len().saturating_sub(10)..];
    let recent_eval_ecv = recent.iter().map(|r| r.eval_ecv).sum::<f64>() / recent.len() as f64;
    let left = cfg.episodes.saturating_sub(rows.len());
    // The pace of the last (up to) 5 full-mix episodes; warm-up episodes would flatter it.
    let pace: Vec<f64> = full.iter().rev().take(5).map(|s| s.steps_per_s).collect();
    let eta_s = (left > 0 && !pace.is_empty()).then(|| {
        let secs_per_ep: f64 =
            pace.iter().map(|&v| per_ep as f64 / v).sum::<f64>() / pace.len() as f64;
        secs_per_ep * left as f64
    });
    let algo = cfg.algo.to_string();
    let summary = Summary::from_rows(&cfg.task, &algo, cfg.seed, rows, left == 0);
    Ok(RunReport {
        summary,
        episodes_planned: cfg.episodes,
        best_eval_episode,
        recent_eval_ecv,
        start: full.first().copied(),
        end: speeds.last().copied(),
        full_mix_range,
        eta_s,
    })
}

/// Read `config.toml` and `metrics.csv` of `dir` and build its report.
pub fn report_dir(dir: &Path) -> Result<RunReport> {
    let cfg_path = dir.join("config.toml");
    let text = std::fs::read_to_string(&cfg_path).with_context(|| {
        format!(
            "cannot read {} (is this a run directory?)",
            cfg_path.display()
        )
    })?;
    let cfg = TrainConfig::from_toml(&text)
        .with_context(|| format!("{} is not a trainer config", cfg_path.display()))?;
    let m_path = dir.join("metrics.csv");
    let text = std::fs::read_to_string(&m_path)
        .with_context(|| format!("cannot read {}", m_path.display()))?;
    let rows = parse_metrics(&text)?;
    report(&cfg, &rows)
}

/// The report as a Markdown table (what the README quotes).
pub fn to_markdown(r: &RunReport) -> String {
    let speed = |s: Option<EpisodeSpeed>| match s {
        Some(s) => format!("{:.2} (episode {})", s.steps_per_s, s.episode),
        None => "-".into(),
    };
    let m = &r.summary;
    let state = if m.finished {
        "finished".to_string()
    } else {
        format!(
            "unfinished, {} of {} episodes",
            m.episodes, r.episodes_planned
        )
    };
    let mut rows = vec![
        (
            "run",
            format!("{} on {}, seed {} ({state})", m.algo, m.task, m.seed),
        ),
        ("environment steps", m.env_steps.to_string()),
        ("final evaluation ER", format!("{:.2}", m.final_eval_er)),
        ("final evaluation ECV", format!("{:.2}", m.final_eval_ecv)),
        (
            "tail evaluation ER / ECV",
            format!(
                "{:.2} / {:.2} (mean of the last {} evaluations)",
                m.tail_eval_er, m.tail_eval_ecv, m.tail_episodes
            ),
        ),
        (
            "best evaluation ER",
            format!("{:.2} (episode {})", m.best_eval_er, r.best_eval_episode),
        ),
        (
            "mean evaluation ECV, last 10 episodes",
            format!("{:.2}", r.recent_eval_ecv),
        ),
        ("CTV (cumulative training violations)", format!("{}", m.ctv)),
        ("training interventions", m.interventions.to_string()),
        (
            "wall time",
            format!("{:.0} s ({:.2} h)", m.wall_time_s, m.wall_time_s / 3600.0),
        ),
        ("steps/s, whole run", format!("{:.2}", m.steps_per_s)),
        ("steps/s, start (first full-mix episode)", speed(r.start)),
        ("steps/s, end (last episode)", speed(r.end)),
    ];
    if let Some((lo, hi)) = r.full_mix_range {
        rows.push((
            "steps/s, slowest / fastest full-mix episode",
            format!(
                "{:.2} (ep {}) / {:.2} (ep {})",
                lo.steps_per_s, lo.episode, hi.steps_per_s, hi.episode
            ),
        ));
    }
    if let Some(eta) = r.eta_s {
        rows.push((
            "time to finish at the recent pace",
            format!("{:.0} s ({:.2} h)", eta, eta / 3600.0),
        ));
    }
    let mut s = String::from("| | |\n| --- | --- |\n");
    for (k, v) in rows {
        s.push_str(&format!("| {k} | {v} |\n"));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::to_csv;

    fn cfg() -> TrainConfig {
        let mut c = TrainConfig::resolve("quick", "cartpole-move", &[]).unwrap();
        c.episodes = 5;
        c.steps_per_episode = 100;
        c.warmup_steps = 200;
        c
    }

    fn rows(walls: &[f64]) -> Vec<EpisodeRow> {
        walls
            .iter()
            .enumerate()
            .map(|(i, &w)| EpisodeRow {
                episode: i + 1,
                env_steps: 100 * (i + 1),
                eval_er: [1.0, 5.0, 3.0, 2.0, 4.0][i],
                eval_ecv: i as f64,
                ctv: 10.0 * i as f64,
                interventions: 2,
                wall_time_s: w,
                ..Default::default()
            })
            .collect()
    }

    #[test]
    fn csv_round_trips_exactly() {
        let r = rows(&[1.5, 3.25, 10.0]);
        let back = parse_metrics(&to_csv(&r)).unwrap();
        assert_eq!(back, r);
    }

    #[test]
    fn bad_csv_names_line_and_column() {
        let mut text = to_csv(&rows(&[1.0, 2.0]));
        text = text.replacen(",2.000", ",x", 1);
        let e = format!("{:#}", parse_metrics(&text).unwrap_err());
        assert!(e.contains("line 3, column wall_time_s: `x`"), "{e}");
        let e = format!("{:#}", parse_metrics("episode,er\n").unwrap_err());
        assert!(e.contains("header"), "{e}");
        let e = format!("{:#}", parse_metrics("").unwrap_err());
        assert!(e.contains("empty"), "{e}");
    }

    #[test]
    fn speeds_start_after_warm_up_and_first_fit_and_eta_uses_the_recent_pace() {
        // Episodes 1–2 end at 100 / 200 steps (the warm-up); episode 3 is the first whose block
        // starts at 200 = warmup_steps, where learning starts.
        let r = report(&cfg(), &rows(&[1.0, 3.0, 13.0, 28.0])).unwrap();
        assert_eq!(r.start.unwrap().episode, 3);
        assert_eq!(r.start.unwrap().steps_per_s, 10.0);
        assert_eq!(r.end.unwrap().steps_per_s, 100.0 / 15.0);
        let (lo, hi) = r.full_mix_range.unwrap();
        assert_eq!((lo.episode, hi.episode), (4, 3));
        assert_eq!((r.summary.best_eval_er, r.best_eval_episode), (5.0, 2));
        assert_eq!(r.recent_eval_ecv, 1.5);
        assert_eq!(r.summary.ctv, 30.0);
        assert_eq!(r.summary.interventions, 8);
        assert_eq!(r.summary.steps_per_s, 400.0 / 28.0);
        // 1 episode left at the mean time of the two full-mix episodes, (15 s + 10 s) / 2.
        assert_eq!(r.eta_s, Some(12.5));
        let early = report(&cfg(), &rows(&[1.0, 3.0])).unwrap();
        assert_eq!((early.start, early.eta_s), (None, None));
        let md = to_markdown(&r);
        assert!(md.contains("unfinished, 4 of 5 episodes"), "{md}");
        let done = report(&cfg(), &rows(&[1.0, 3.0, 13.0, 28.0, 48.0])).unwrap();
        assert_eq!(done.eta_s, None);
        assert_eq!(done.full_mix_range.unwrap().0.episode, 5);
        assert!(to_markdown(&done).contains("(finished)"));
    }

    #[test]
    fn an_empty_run_is_an_error_not_zeros() {
        let e = report(&cfg(), &[]).unwrap_err().to_string();
        assert!(e.contains("no episode yet"), "{e}");
    }
}
