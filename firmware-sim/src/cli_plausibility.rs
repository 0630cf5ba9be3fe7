//! `firmware-sim plausibility`: give an existing bundle its fault policy (format v2) without
//! retraining: the plausibility table derived from the plant ([`crate::plausibility`]) and the
//! chosen answer, written onto a copy with weights and margin unchanged.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use clap::Args;
use shield_core::{Answer, Bundle};

use crate::files::{locate_bundle, read, write};
use crate::plausibility::{derive, parse_answer, DeriveConfig};

/// `plausibility` arguments.
#[derive(Args, Debug)]
pub struct PlausibilityArgs {
    /// The bundle (v1 or v2; a policy it carries is replaced).
    #[arg(long)]
    pub bundle: PathBuf,
    /// Where to write the copy with the fault policy.
    #[arg(long, value_name = "OUT.bin")]
    pub out: PathBuf,
    /// The answer to an untrusted frame: `safe-default`, `hold:N` (π_h on the last trusted frame
    /// for up to N frames), `extrapolate:N` (on it carried forward), `mean-command:N`,
    /// `filter-default:N` or `predict:N` (the shield on the frame predicted by a linear model
    /// fitted on the same episodes), then the safe default.
    #[arg(long, default_value = "hold:4", value_parser = parse_answer)]
    pub answer: Answer,
    /// Bit-identical fresh frames in a row that make a stuck sensor (0: off).
    #[arg(long, default_value_t = 1)]
    pub stuck_frames: u8,
    /// A frame with up to this many non-finite components is repaired from the last trusted
    /// frame and goes through the usual path (0: off).
    #[arg(long, default_value_t = 0)]
    pub repair: u8,
    /// The longest run of repaired frames.
    #[arg(long, default_value_t = 4)]
    pub repair_frames: u16,
    /// The safe default action, comma-separated (default: zero, clamped into the bounds).
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub safe_action: Option<Vec<f32>>,
    /// Episodes per family and start set the table is read from (with and without the shield).
    #[arg(long, default_value_t = 8)]
    pub episodes: usize,
    /// Derivation seed (certification's default is 0: other episodes).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Cap on steps per episode (default: the task's length).
    #[arg(long)]
    pub max_steps: Option<usize>,
    /// Each side of a range grows by this share of its span.
    #[arg(long, default_value_t = 0.1)]
    pub pad: f32,
    /// The largest change seen is multiplied by this.
    #[arg(long, default_value_t = 1.5)]
    pub step_factor: f32,
    /// With `predict:N`: knots per action component of the predictor's input map, evenly spaced
    /// over the action bounds (0: linear in the action; 2..=16: piecewise linear, for an
    /// actuator that saturates or has a dead zone inside its command range).
    #[arg(long, default_value_t = 0)]
    pub predict_knots: u8,
}

/// Run `plausibility`: print the table, write the copy.
///
/// # Errors
/// Tool failures: I/O, a bundle that does not parse, a policy the writer refuses.
pub fn plausibility(a: &PlausibilityArgs) -> anyhow::Result<ExitCode> {
    let path = locate_bundle(&a.bundle)?;
    let bytes = read(&path)?;
    let parsed = Bundle::parse(&bytes).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let h = parsed.header();
    let safe = match &a.safe_action {
        Some(s) => s.clone(),
        None => h
            .act_low
            .iter()
            .zip(h.act_high.iter())
            .map(|(lo, hi)| 0.0f32.clamp(*lo, *hi))
            .collect(),
    };
    let cfg = DeriveConfig {
        episodes: a.episodes,
        seed: a.seed,
        max_steps: a.max_steps,
        pad: a.pad,
        step_factor: a.step_factor,
        knots: a.predict_knots,
    };
    if !(cfg.pad.is_finite()
        && cfg.pad >= 0.0
        && cfg.step_factor.is_finite()
        && cfg.step_factor >= 1.0)
    {
        anyhow::bail!("--pad must be >= 0 and --step-factor >= 1 (both finite)");
    }
    let task = crate::sil::bundle_task(&parsed).map_err(|e| anyhow::anyhow!("{e}"))?;
    let d = derive(&bytes, &cfg)
        .with_context(|| format!("deriving the table of {}", path.display()))?;
    let policy = d.policy(a.answer, a.stuck_frames, (a.repair, a.repair_frames), safe)?;
    let out = bundle_build::with_fault_policy(&bytes, Some(&policy))?;
    let crc = Bundle::parse(&out)
        .map_err(|e| anyhow::anyhow!("{e}"))?
        .crc();
    write(&a.out, &out)?;
    println!(
        "{task}: plausibility table from {} episodes ({} frames), seed {}, pad {}, step factor {}:\n",
        d.episodes, d.frames, cfg.seed, cfg.pad, cfg.step_factor
    );
    let names = tasks::spec(task).obs_names;
    print!("{}", d.markdown(&names));
    if matches!(a.answer, Answer::Predict { .. }) {
        print!(
            "\n{}",
            crate::predictor_fit::markdown(&d.predictor()?, &names)
        );
    }
    eprintln!(
        "wrote {}: {} with the fault policy (format v2, answer {} {} frames, stuck after {}, repair {}), {} bytes, CRC {crc:#010x}",
        a.out.display(),
        path.display(),
        a.answer.name(),
        a.answer.frames(),
        a.stuck_frames,
        a.repair,
        out.len()
    );
    Ok(ExitCode::SUCCESS)
}
