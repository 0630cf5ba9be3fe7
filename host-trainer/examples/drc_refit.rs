//! Can the DRC learn what its target defines from a run's own data? (issue 16's diagnosis.)
//!
//! `cargo run --release -p host-trainer --example drc_refit -- RUN_DIR UPDATES VARIANT [EPISODES]`
//!
//! Loads `RUN_DIR`'s checkpoint and, with π, π_h, λ, the model and every buffer frozen, runs
//! `UPDATES` critic updates (twin Q and the DRC, batches drawn as in training: 10 % real / 90 %
//! model rows, the coverage rows joined to the DRC's), `continue` (the run's DRC and optimiser)
//! or a variant of flags joined by `+`: `fresh` (new DRC weights), `nowd` (an optimiser without
//! weight decay), `real` (batches from the real buffer alone, no coverage rows), `real=R` (a real share `R` of
//! every batch, coverage rows kept). Then measures
//! the bundle of the result against the plant (`host_trainer::truth`), on the same states for
//! every variant: since π_h is held, the plant's values are the same targets for all of them.

use anyhow::{anyhow, bail, Context, Result};
use host_trainer::buffer::sample_mixed;
use host_trainer::experiment::{current_bundle, load_state, task_id};
use host_trainer::final_eval::FINAL_EVAL_SEED;
use host_trainer::nn::Pool;
use host_trainer::seeds::{Seeds, Stream};
use host_trainer::truth::{measure, table, Scaling};
use shield_core::Bundle;

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let usage =
        "usage: drc_refit RUN_DIR UPDATES continue|FLAG[+FLAG…] (fresh, nowd, real, real=R) [EPISODES]";
    let run = std::path::PathBuf::from(args.next().context(usage)?);
    let updates: usize = args.next().context(usage)?.parse()?;
    let variant = args.next().context(usage)?;
    let episodes: usize = args.next().map_or(Ok(20), |s| s.parse())?;
    let mut state = load_state(&run)?;
    let cfg = state.config.clone();
    let spec = tasks::spec(task_id(&cfg)?);
    let mut rng = Seeds::new(cfg.seed).rng(Stream::Update);
    // VARIANT: `continue`, or any of `fresh`, `nowd`, `real`, `real=R` joined by `+`
    let flags: Vec<&str> = variant.split('+').collect();
    let mut real_ratio = cfg.real_ratio;
    let mut coverage_on = true;
    for f in &flags {
        match *f {
            "continue" | "fresh" | "nowd" => {}
            // the real buffer alone, no coverage rows (are the model's rows the problem?)
            "real" => (real_ratio, coverage_on) = (1.0, false),
            r if r.starts_with("real=") => real_ratio = r[5..].parse()?,
            other => bail!("unknown variant flag {other:?}; {usage}"),
        }
    }
    let has = |f: &str| flags.contains(&f);
    let weight_decay = if has("nowd") { 0.0 } else { cfg.weight_decay };
    if has("fresh") || has("nowd") {
        state
            .agent
            .restart_certificate(weight_decay, has("fresh"), &mut rng);
    }
    let pool = Pool::new(1);
    let cover_rows = if !coverage_on {
        0
    } else {
        (cfg.batch_size as f32 * cfg.coverage_share).round() as usize
    };
    let t0 = std::time::Instant::now();
    let mut drc_loss = 0.0;
    for i in 0..updates {
        let batch = sample_mixed(
            &state.real,
            &state.virt,
            cfg.batch_size,
            real_ratio,
            &mut rng,
        );
        let coverage = (cover_rows > 0 && !state.cover.is_empty())
            .then(|| state.cover.sample(cover_rows, &mut rng));
        let s = state
            .agent
            .update_critics_held(&batch, coverage.as_ref(), &mut rng, &pool);
        drc_loss += f64::from(s.drc_loss);
        if (i + 1) % 5000 == 0 {
            eprintln!("{} updates, mean DRC loss {:.3}", i + 1, drc_loss / 5000.0);
            drc_loss = 0.0;
        }
    }
    eprintln!("{updates} updates in {:.1} s", t0.elapsed().as_secs_f64());
    let bytes = current_bundle(&state, &spec, "drc_refit")?;
    let bundle = Bundle::parse(&bytes).map_err(|e| anyhow!("{e}"))?;
    let s = Scaling {
        scale: cfg.constraint_scale,
        offset: cfg.constraint_offset,
    };
    let rows = measure(&bundle, task_id(&cfg)?, s, episodes, FINAL_EVAL_SEED)?;
    println!(
        "{} after {updates} held updates, variant {variant}:\n",
        run.display()
    );
    print!("{}", table(&rows));
    Ok(())
}
