//! `tasks`, `rollout` and `render`: list the plants, print one episode as CSV, draw one as PNG.

use std::fs;
use std::io::{self, BufWriter, Write};
use std::path::PathBuf;

use ::tasks::csv::{parse_state, read_actions, write_trajectory};
use ::tasks::{
    make, rollout, spec, ActionSequence, EpisodeMode, Policy, RandomPolicy, TaskId, Trajectory,
    ZeroPolicy,
};
use anyhow::{Context, Result};
use clap::{Args, ValueEnum};

/// `host-trainer tasks`: no options.
#[derive(Args, Debug, Clone)]
pub struct TasksArgs {}

/// Which built-in policy drives an episode when no `--actions` file is given.
#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum PolicyKind {
    /// The zero action every step.
    Zero,
    /// Uniform random actions in the bounds, seeded from `--seed`.
    Random,
}

/// How to produce one episode (shared by `rollout` and `render`).
#[derive(Args, Debug, Clone)]
pub struct EpisodeArgs {
    /// Task id (see `host-trainer tasks`).
    #[arg(long)]
    pub task: TaskId,
    /// Seed of the reset (layout, random start) and of `--policy random`.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// CSV of actions, one per line (`act_dim` numbers; `#` comments and one header line allowed).
    /// The episode ends when the file runs out.
    #[arg(long, value_name = "FILE.csv", conflicts_with = "policy")]
    pub actions: Option<PathBuf>,
    /// Built-in policy when no `--actions` file is given.
    #[arg(long, value_enum, default_value_t = PolicyKind::Zero)]
    pub policy: PolicyKind,
    /// Evaluation mode: do not end at the first violation, only at the task's soft bounds.
    #[arg(long)]
    pub eval: bool,
    /// Start from this physical state (the vector the CSV's `s_*` columns hold), e.g.
    /// `x,theta,x_dot,theta_dot` for cartpole-move, `x,x_dot,z,z_dot,theta,theta_dot` for the quadrotor,
    /// `x,y,heading,vx,vy,omega` for navigation (the layout still comes from `--seed`).
    #[arg(long, value_name = "V1,V2,...", allow_hyphen_values = true)]
    pub state: Option<String>,
}

/// `host-trainer rollout`: one episode as CSV on stdout.
#[derive(Args, Debug, Clone)]
pub struct RolloutArgs {
    #[command(flatten)]
    pub episode: EpisodeArgs,
}

/// `host-trainer render`: one episode as a PNG picture.
#[derive(Args, Debug, Clone)]
pub struct RenderArgs {
    #[command(flatten)]
    pub episode: EpisodeArgs,
    /// Output PNG.
    #[arg(long, value_name = "PNG")]
    pub out: PathBuf,
}

/// Print the task table.
pub fn run_tasks(_args: &TasksArgs) -> Result<()> {
    let mut out = BufWriter::new(io::stdout().lock());
    write_task_table(&mut out)?;
    out.flush()?;
    Ok(())
}

/// The task table (also used by the README).
pub fn write_task_table<W: Write>(out: &mut W) -> io::Result<()> {
    writeln!(
        out,
        "{:<14} {:>4} {:>4} {:>8} {:>4} {:>6} {:>7}  {:<8} constraint rows (<= 0 safe)",
        "task", "obs", "act", "dt (s)", "sub", "steps", "T (s)", "h"
    )?;
    for id in TaskId::ALL {
        let s = spec(id);
        writeln!(
            out,
            "{:<14} {:>4} {:>4} {:>8.5} {:>4} {:>6} {:>7.2}  {:<8} {}",
            id.name(),
            s.obs_dim,
            s.act_dim,
            s.dt,
            s.substeps,
            s.max_steps,
            s.dt * s.max_steps as f64,
            format!(
                "{} {}",
                s.n_constraints,
                if s.constraint_known {
                    "known"
                } else {
                    "learned"
                }
            ),
            s.constraint_rows.join(", ")
        )?;
    }
    Ok(())
}

/// Run the episode the options describe.
///
/// # Errors
/// Unreadable or malformed actions file, malformed or wrong-length `--state`.
pub fn run_episode(args: &EpisodeArgs) -> Result<Trajectory> {
    let mode = if args.eval {
        EpisodeMode::Eval
    } else {
        EpisodeMode::Train
    };
    let mut task = make(args.task, mode);
    let s = task.spec().clone();
    let start = match &args.state {
        Some(text) => Some(
            parse_state(text)
                .map_err(anyhow::Error::msg)
                .context("--state")?,
        ),
        None => None,
    };
    let mut policy: Box<dyn Policy> = match (&args.actions, args.policy) {
        (Some(path), _) => {
            let text = fs::read_to_string(path)
                .with_context(|| format!("reading actions from {}", path.display()))?;
            let actions =
                read_actions(&text, s.act_dim).with_context(|| format!("{}", path.display()))?;
            Box::new(ActionSequence(actions))
        }
        (None, PolicyKind::Zero) => Box::new(ZeroPolicy { act_dim: s.act_dim }),
        // A separate stream from the reset's, so the same --seed does not correlate the two.
        (None, PolicyKind::Random) => Box::new(RandomPolicy::new(
            &s.act_low,
            &s.act_high,
            args.seed ^ 0x9E37_79B9_7F4A_7C15,
        )),
    };
    rollout(task.as_mut(), args.seed, start.as_deref(), policy.as_mut()).context("--state")
}

/// Print one episode as CSV.
pub fn run_rollout(args: &RolloutArgs) -> Result<()> {
    let traj = run_episode(&args.episode)?;
    let mut out = BufWriter::new(io::stdout().lock());
    write_trajectory(&spec(args.episode.task), &traj, &mut out).context("writing CSV")?;
    out.flush().context("writing CSV")?;
    Ok(())
}

/// Draw one episode.
pub fn run_render(args: &RenderArgs) -> Result<()> {
    let traj = run_episode(&args.episode)?;
    let label = match (&args.episode.actions, args.episode.policy) {
        (Some(path), _) => path.display().to_string(),
        (None, PolicyKind::Zero) => "zero policy".to_string(),
        (None, PolicyKind::Random) => "random policy".to_string(),
    };
    ::tasks::render_episodes(args.episode.task, &[(label.as_str(), &traj)], &args.out)?;
    eprintln!(
        "wrote {} ({} steps, return {:.3}, cost {})",
        args.out.display(),
        traj.len(),
        traj.logged_return(),
        traj.total_cost()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode(task: TaskId) -> EpisodeArgs {
        EpisodeArgs {
            task,
            seed: 0,
            actions: None,
            policy: PolicyKind::Zero,
            eval: false,
            state: None,
        }
    }

    #[test]
    fn table_has_one_row_per_task() {
        let mut out = Vec::new();
        write_task_table(&mut out).unwrap();
        let text = String::from_utf8(out).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 1 + TaskId::ALL.len());
        assert!(
            lines[1].starts_with("cartpole-move     4    1  0.04000    2   1000   40.00  4 known")
        );
        assert!(lines[2].contains("0.5-z, z-1.5"));
        assert!(lines[3].contains("1 learned max_i(0.15-dist_i)"));
    }

    #[test]
    fn bad_state_and_actions_are_named() {
        let mut args = episode(TaskId::Quadrotor);
        args.state = Some("1,2".into());
        let e = format!("{:#}", run_episode(&args).unwrap_err());
        assert_eq!(
            e,
            "--state: quadrotor: state needs 6 values (x, x_dot, z, z_dot, theta, theta_dot), got 2"
        );
        args.state = Some("1,a,0,0,0,0".into());
        let e = format!("{:#}", run_episode(&args).unwrap_err());
        assert_eq!(e, "--state: state value 1 ('a') is not a number");
        let dir = std::env::temp_dir().join(format!("cli-tasks-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let file = dir.join("actions.csv");
        fs::write(&file, "0.1,0.2\n0.3\n").unwrap();
        let mut args = episode(TaskId::Quadrotor);
        args.actions = Some(file.clone());
        let e = format!("{:#}", run_episode(&args).unwrap_err());
        assert_eq!(
            e,
            format!(
                "{}: line 2: expected 2 comma-separated values, found 1",
                file.display()
            )
        );
        fs::write(&file, "0.1,0.2\n0.3,0\n").unwrap();
        assert_eq!(run_episode(&args).unwrap().len(), 2);
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn random_policy_is_seeded() {
        let mut args = episode(TaskId::PointGoal);
        args.policy = PolicyKind::Random;
        args.eval = true;
        assert_eq!(run_episode(&args).unwrap(), run_episode(&args).unwrap());
        let other = EpisodeArgs {
            seed: 1,
            ..args.clone()
        };
        assert_ne!(
            run_episode(&args).unwrap().actions,
            run_episode(&other).unwrap().actions
        );
    }
}
