//! Is the certificate wrong, or is it right about a shield policy that cannot stop? (issue 16's
//! diagnosis: `z_beta` barely moves with the point robot's speed.)
//!
//! `cargo run --release -p host-trainer --example certificate_truth -- BUNDLE TASK SCALE OFFSET [EPISODES]`
//!
//! `SCALE` and `OFFSET` are the run's `constraint_scale` and `constraint_offset` (PointGoal 10
//! and 0.5, CarGoal 100 and 0). Prints `host_trainer::truth::table` of the states sampled along
//! `EPISODES` (default 50) evaluation episodes on the final evaluation's seed: the plant's own
//! value of `(s, π_h(s))` beside `z_beta`, and how much each moves with 0.1 m/s more towards the
//! nearest hazard. If the plant's value moves and `z_beta` does not, the DRC has not learned
//! what its own target defines; if neither moves, `π_h` (what the target follows) is the cause.

use anyhow::{anyhow, Context, Result};
use host_trainer::final_eval::FINAL_EVAL_SEED;
use host_trainer::truth::{measure, table, Scaling};
use shield_core::Bundle;
use tasks::TaskId;

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let usage = "usage: certificate_truth BUNDLE TASK SCALE OFFSET [EPISODES]";
    let path = args.next().context(usage)?;
    let task: TaskId = args
        .next()
        .context(usage)?
        .parse()
        .map_err(|e| anyhow!("{e}"))?;
    let scale: f32 = args.next().context(usage)?.parse()?;
    let offset: f32 = args.next().context(usage)?.parse()?;
    let episodes: usize = args.next().map_or(Ok(50), |s| s.parse())?;
    let bytes = std::fs::read(&path).with_context(|| format!("reading {path}"))?;
    let bundle = Bundle::parse(&bytes).map_err(|e| anyhow!("{path}: {e}"))?;
    let rows = measure(
        &bundle,
        task,
        Scaling { scale, offset },
        episodes,
        FINAL_EVAL_SEED,
    )?;
    println!("{episodes} evaluation episodes of {path}; values in training units ({scale}·h):\n");
    print!("{}", table(&rows));
    Ok(())
}
