//! `quantize`: turn an f32 bundle into an int8 bundle (`host_trainer::quantize`).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use shield_core::Bundle;
use tasks::TaskId;

use crate::checkpoint::write_atomic;
use crate::quantize::{agreement, quantize_bundle, QuantizeOptions, DEFAULT_SAMPLES, DEFAULT_SEED};

/// Held-out states on which the int8 decisions are compared with the f32 ones.
const AGREEMENT_STATES: usize = 1000;

/// `host-trainer quantize --bundle IN.bin --out OUT.bin [--task T --samples N --seed S]`.
#[derive(Args, Debug, Clone)]
pub struct QuantizeArgs {
    /// f32 bundle to quantize.
    #[arg(long, value_name = "IN.bin")]
    pub bundle: PathBuf,
    /// Where to write the int8 bundle (atomically).
    #[arg(long, value_name = "OUT.bin")]
    pub out: PathBuf,
    /// Task whose plant generates the activation-range sample (default: the bundle's task).
    #[arg(long)]
    pub task: Option<TaskId>,
    /// Observations in the activation-range sample.
    #[arg(long, default_value_t = DEFAULT_SAMPLES)]
    pub samples: usize,
    /// Seed of the sample.
    #[arg(long, default_value_t = DEFAULT_SEED)]
    pub seed: u64,
}

/// Quantize, write, print one line per layer (scales and zero points) and the size.
pub fn run_quantize(args: &QuantizeArgs) -> Result<()> {
    let input =
        std::fs::read(&args.bundle).with_context(|| format!("read {}", args.bundle.display()))?;
    let opts = QuantizeOptions {
        task: args.task,
        samples: args.samples,
        seed: args.seed,
    };
    let q = quantize_bundle(&input, &opts)
        .with_context(|| format!("quantize {}", args.bundle.display()))?;
    // The writer validated the parts; parse once more so what we report is what the device reads.
    let parsed = Bundle::parse(&q.bytes).context("the written int8 bundle does not parse")?;
    write_atomic(&args.out, &q.bytes)?;
    println!(
        "sample: {} observations of {} (seed {}), actions uniform in the bounds",
        q.samples, q.task, args.seed
    );
    println!("net\tlayer\tin_scale\tin_zero\tout_scale\tout_zero\tf32 range\tfloored channels");
    for n in &q.nets {
        for (i, l) in n.layers.iter().enumerate() {
            let (os, oz) = l
                .output
                .map_or(("dequant".to_string(), "-".to_string()), |o| {
                    (format!("{:.4e}", o.scale), o.zero.to_string())
                });
            println!(
                "{}\t{i}\t{:.4e}\t{}\t{os}\t{oz}\t[{:.4}, {:.4}]\t{:?}",
                n.net.name(),
                l.input.scale,
                l.input.zero,
                l.range.0,
                l.range.1,
                l.floored
            );
        }
    }
    let original = Bundle::parse(&input).context("the input bundle does not parse")?;
    let held_out = args.seed.wrapping_add(1);
    let a = agreement(&original, &parsed, q.task, AGREEMENT_STATES, held_out)
        .context("compare int8 and f32 decisions")?;
    let pct = |k: usize| 100.0 * k as f64 / a.states as f64;
    println!(
        "int8 vs f32 on {} held-out states (sample seed {held_out}), Eval filter: same branch {:.1} %, same k {:.1} %, \
         certificate clear of the threshold by more than its int8 error {:.1} %; |z_i8 - z_f32| median {:.4}, 95th percentile {:.4}, max {:.4}; max |action diff| {:.4}",
        a.states,
        pct(a.same_branch),
        pct(a.same_k),
        pct(a.clear),
        a.dz_p50_p95.0,
        a.dz_p50_p95.1,
        a.max_dz,
        a.max_da
    );
    println!(
        "{}: int8 bundle ({:?} rounding, margin {} kept), {} bytes (f32: {} bytes), crc {:08x}",
        args.out.display(),
        parsed.header().rounding,
        parsed.header().margin,
        q.bytes.len(),
        input.len(),
        parsed.crc()
    );
    Ok(())
}
