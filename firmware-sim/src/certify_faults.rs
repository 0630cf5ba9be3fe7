//! The fault part of `certify`: every sensor and actuator fault kind × durations × the
//! campaign's episodes, each run with the shield at the certified δ and compared with the same
//! episode without the fault. An episode's *extra violations* are its violating steps with the
//! fault minus those without (never below 0).
//!
//! Where a fault starts and which component it hits are drawn from the episode's seed, the kind
//! and the duration (SplitMix64, no global state), so the fault part is a pure function of the
//! campaign seed like the rest. The fault begins at a step in `1..L` (`L` the steps the episode
//! ran without it), so every fault lands inside the episode and after at least one frame the
//! firmware could trust. `flip` is not part of it: a flipped image is refused at boot (its slot's
//! CRC), which the flash tests cover; there is no episode to compare.

use anyhow::{Context as _, Result};
use tasks::TaskId;

use crate::certify::{name_hash, run_episode, splitmix64, Episode, FamilySpec, Key, Progress};
use crate::controllers::ControllerFactory;
use crate::faults::FaultSpec;
use crate::flash::Flash;
use crate::sil::Start;

/// The fault kinds of the campaign, in report order.
pub const KINDS: [&str; 6] = ["nan", "inf", "dropout", "stuck", "noise", "saturate"];

/// The default durations, in frames (control steps).
pub const DURATIONS: [usize; 3] = [1, 4, 16];

/// The longest fault that must cost no extra violation (the target).
pub const TARGET_FRAMES: usize = 4;

/// Which faults to run.
#[derive(Clone, Debug, PartialEq)]
pub struct FaultCampaign {
    /// Kinds, from [`KINDS`].
    pub kinds: Vec<&'static str>,
    /// Durations in frames, each ≥ 1.
    pub durations: Vec<usize>,
}

impl Default for FaultCampaign {
    fn default() -> Self {
        FaultCampaign {
            kinds: KINDS.to_vec(),
            durations: DURATIONS.to_vec(),
        }
    }
}

/// One faulty episode.
#[derive(Clone, Debug, PartialEq)]
pub struct FaultRun {
    /// Index into the certificate's episodes (the same episode without the fault).
    pub episode: usize,
    /// Fault kind.
    pub kind: &'static str,
    /// Duration in frames.
    pub frames: usize,
    /// The injected spec (`--faults` syntax: replay it with `run`).
    pub spec: String,
    /// Steps run.
    pub steps: usize,
    /// Violating steps with the fault.
    pub violations: f64,
    /// Violating steps with the fault minus without (≥ 0).
    pub extra: f64,
    /// Faults the firmware detected in the episode (over kinds).
    pub detected: u64,
}

/// The fault campaign's result.
#[derive(Clone, Debug, PartialEq)]
pub struct FaultTable {
    /// The campaign run.
    pub campaign: FaultCampaign,
    /// Every run, kind-major then duration then episode.
    pub runs: Vec<FaultRun>,
}

/// Sums over one kind and duration.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Cell {
    /// Faulty episodes.
    pub episodes: usize,
    /// Of them, with extra violations.
    pub with_extra: usize,
    /// Extra violating steps in total.
    pub extra: f64,
    /// Of them, where the firmware detected a fault.
    pub detected: usize,
}

impl FaultTable {
    /// The sums of `kind` at `frames`.
    pub fn cell(&self, kind: &str, frames: usize) -> Cell {
        let mut c = Cell::default();
        for r in self
            .runs
            .iter()
            .filter(|r| r.kind == kind && r.frames == frames)
        {
            c.episodes += 1;
            c.with_extra += usize::from(r.extra > 0.0);
            c.extra += r.extra;
            c.detected += usize::from(r.detected > 0);
        }
        c
    }

    /// Whether no fault of up to [`TARGET_FRAMES`] frames costs an extra violation.
    pub fn target_met(&self) -> bool {
        self.runs
            .iter()
            .all(|r| r.frames > TARGET_FRAMES || r.extra == 0.0)
    }
}

/// Where the fault of `kind` and `frames` starts in an episode of `steps` steps with `seed`, and
/// the component it hits: a pure function of the four.
pub fn placement(
    seed: u64,
    kind: &str,
    frames: usize,
    steps: usize,
    obs_dim: usize,
) -> (usize, usize) {
    let h = splitmix64(splitmix64(seed ^ name_hash(kind)) ^ frames as u64);
    let start = if steps > 1 {
        1 + (h % (steps as u64 - 1)) as usize
    } else {
        0
    };
    let component = ((h >> 32) % obs_dim.max(1) as u64) as usize;
    (start, component)
}

/// The `--faults` spec of one faulty episode (the kind's default parameters: noise σ = 1,
/// saturation to 0.2 of the half-range).
pub fn spec_text(kind: &str, start: usize, frames: usize, component: usize) -> String {
    let end = start + frames;
    match kind {
        "nan" | "inf" => format!("{kind}:obs={component}@{start}..{end}"),
        _ => format!("{kind}@{start}..{end}"),
    }
}

/// A fault policy in words, e.g. `answer hold (π_h on the last trusted frame for up to 4
/// frames, then the safe default [0]); stuck after 1 repeated frame`.
pub fn describe_policy(p: &shield_core::FaultPolicy<'_>) -> String {
    let safe = p
        .safe_action
        .iter()
        .map(|a| a.to_string())
        .collect::<Vec<_>>()
        .join(", ");
    let answer = match p.answer {
        shield_core::Answer::SafeDefault => format!("the safe default [{safe}]"),
        shield_core::Answer::HoldShield { frames } => format!(
            "π_h on the last trusted frame for up to {frames} frames, then the safe default [{safe}]"
        ),
        shield_core::Answer::ExtrapolateShield { frames } => format!(
            "π_h on the last trusted frame carried forward for up to {frames} frames, then the safe default [{safe}]"
        ),
        shield_core::Answer::HoldMeanCommand { frames } => format!(
            "the mean of the last two trusted steps' commands for up to {frames} frames, then the safe default [{safe}]"
        ),
        shield_core::Answer::FilterSafeDefault { frames } => format!(
            "the filter on the last trusted frame with the safe default [{safe}] as the proposal for up to {frames} frames, then the safe default"
        ),
        shield_core::Answer::Predict { frames } => format!(
            "the main controller and the filter on the state predicted from the last trusted frame and the executed actions for up to {frames} frames, then the safe default [{safe}]"
        ),
    };
    format!(
        "answer {} ({answer}); stuck after {} repeated frame(s); frames with up to {} non-finite components repaired from the last trusted frame for up to {} frames",
        p.answer.name(),
        p.stuck_frames,
        p.repair,
        p.repair_frames
    )
}

/// What the campaign runs on.
pub struct Campaign<'c> {
    /// The bundle flashed at the δ being checked.
    pub flash: &'c Flash,
    /// The plant.
    pub task: TaskId,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Step cap.
    pub max_steps: Option<usize>,
    /// The families, indexed as the episodes'.
    pub families: &'c [FamilySpec],
}

impl<'c> Campaign<'c> {
    /// The campaign on `flash` (a bundle flashed at the δ being checked).
    pub fn new(
        flash: &'c Flash,
        task: TaskId,
        obs_dim: usize,
        max_steps: Option<usize>,
        families: &'c [FamilySpec],
    ) -> Self {
        Campaign {
            flash,
            task,
            obs_dim,
            max_steps,
            families,
        }
    }
}

/// The episode a faulty run is compared with: the same episode at δ without the fault.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Baseline {
    /// Index into the campaign's families.
    pub family: usize,
    /// Start set.
    pub start: Start,
    /// Plant / controller seed.
    pub seed: u64,
    /// Steps it ran at δ (the fault lands inside them).
    pub steps: usize,
    /// Its violating steps at δ.
    pub violations: f64,
}

impl From<&Episode> for Baseline {
    fn from(e: &Episode) -> Self {
        Baseline {
            family: e.family,
            start: e.start,
            seed: e.seed,
            steps: e.with.steps,
            violations: e.with.violations,
        }
    }
}

/// The faulty run that failed a margin in calibration: the first fault of up to
/// [`TARGET_FRAMES`] frames that cost a calibration episode an extra violation at that δ.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FaultStop {
    /// Index into the certificate's episodes.
    pub episode: usize,
    /// Fault kind.
    pub kind: &'static str,
    /// Duration in frames.
    pub frames: usize,
    /// Its extra violating steps.
    pub extra: f64,
}

/// Run one fault of `kind` and `frames` on episode `index` (compared with `b`).
fn run_fault(
    c: &Campaign<'_>,
    index: usize,
    b: &Baseline,
    kind: &'static str,
    frames: usize,
    factories: &mut [Box<dyn ControllerFactory + '_>],
) -> Result<FaultRun> {
    let (start, component) = placement(b.seed, kind, frames, b.steps, c.obs_dim);
    let spec = spec_text(kind, start, frames, component);
    let faults: FaultSpec = spec.parse().with_context(|| format!("fault spec {spec}"))?;
    let key = Key {
        task: c.task,
        start: b.start,
        seed: b.seed,
        max_steps: c.max_steps,
    };
    let factory = factories
        .get_mut(b.family)
        .context("the episode's family")?;
    let (r, detected, _) = run_episode(c.flash, key, factory.as_mut(), true, false, &faults)
        .with_context(|| {
            let name = c.families.get(b.family).map_or("?", |f| f.name.as_str());
            format!(
                "{name} from {} (seed {}) with {spec}",
                b.start.name(),
                b.seed
            )
        })?;
    Ok(FaultRun {
        episode: index,
        kind,
        frames,
        spec,
        steps: r.steps,
        violations: r.violations,
        extra: (r.violations - b.violations).max(0.0),
        detected: detected.all,
    })
}

/// Run every kind × duration on every episode, reusing the runs in `done` (the calibration
/// check's, made on the same flash at the same δ: the same runs, so not run twice).
///
/// # Errors
/// A run that fails (a controller process that exited).
pub fn run_campaign(
    c: &Campaign<'_>,
    campaign: &FaultCampaign,
    episodes: &[Episode],
    done: &[FaultRun],
    factories: &mut [Box<dyn ControllerFactory + '_>],
    progress: &mut dyn Progress,
) -> Result<FaultTable> {
    let n = campaign.kinds.len() * campaign.durations.len() * episodes.len();
    progress.phase("faults, shield at δ", n.saturating_sub(done.len()) as u64);
    let mut runs = Vec::with_capacity(n);
    for &kind in &campaign.kinds {
        for &frames in &campaign.durations {
            for (i, e) in episodes.iter().enumerate() {
                let reused = done
                    .iter()
                    .find(|r| r.episode == i && r.kind == kind && r.frames == frames);
                if let Some(r) = reused {
                    runs.push(r.clone());
                    continue;
                }
                runs.push(run_fault(
                    c,
                    i,
                    &Baseline::from(e),
                    kind,
                    frames,
                    factories,
                )?);
                progress.episode();
            }
        }
    }
    Ok(FaultTable {
        campaign: campaign.clone(),
        runs,
    })
}

/// The calibration half's fault check at one δ: every kind × duration of up to
/// [`TARGET_FRAMES`] frames on each of `episodes` (index into the certificate's episodes, and
/// the episode at δ without the fault), until the first run with an extra violation. The run that
/// stopped the previous δ (`first`) goes first: it is the likeliest to fail again.
///
/// Returns the runs made and the stop (`None`: the whole check ran clean, and the runs are
/// every short fault on the half).
///
/// # Errors
/// A run that fails (a controller process that exited).
pub fn calibration_check(
    c: &Campaign<'_>,
    campaign: &FaultCampaign,
    episodes: &[(usize, Baseline)],
    first: Option<FaultStop>,
    factories: &mut [Box<dyn ControllerFactory + '_>],
    progress: &mut dyn Progress,
) -> Result<(Vec<FaultRun>, Option<FaultStop>)> {
    let mut plan: Vec<(&'static str, usize, usize)> = Vec::new();
    for &kind in &campaign.kinds {
        for &frames in campaign.durations.iter().filter(|&&d| d <= TARGET_FRAMES) {
            for (pos, _) in episodes.iter().enumerate() {
                plan.push((kind, frames, pos));
            }
        }
    }
    if let Some(f) = first {
        let hit = plan
            .iter()
            .position(|&(k, d, pos)| k == f.kind && d == f.frames && episodes[pos].0 == f.episode);
        if let Some(at) = hit {
            let p = plan.remove(at);
            plan.insert(0, p);
        }
    }
    progress.phase(
        &format!("faults of up to {TARGET_FRAMES} frames on the calibration half"),
        plan.len() as u64,
    );
    let mut runs = Vec::with_capacity(plan.len());
    for (kind, frames, pos) in plan {
        let (index, b) = &episodes[pos];
        let r = run_fault(c, *index, b, kind, frames, factories)?;
        progress.episode();
        if r.extra > 0.0 {
            let stop = FaultStop {
                episode: *index,
                kind,
                frames,
                extra: r.extra,
            };
            runs.push(r);
            return Ok((runs, Some(stop)));
        }
        runs.push(r);
    }
    Ok((runs, None))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn placement_is_a_pure_function_inside_the_episode() {
        for seed in 0..200u64 {
            for &frames in &DURATIONS {
                let (s, c) = placement(seed, "nan", frames, 50, 7);
                assert_eq!((s, c), placement(seed, "nan", frames, 50, 7));
                assert!((1..50).contains(&s), "{s}");
                assert!(c < 7);
            }
        }
        // One-step episodes put the fault on step 0; other kinds, other draws.
        assert_eq!(placement(3, "stuck", 4, 1, 4).0, 0);
        let a: Vec<_> = (0..20).map(|s| placement(s, "nan", 4, 1000, 4)).collect();
        let b: Vec<_> = (0..20).map(|s| placement(s, "noise", 4, 1000, 4)).collect();
        assert_ne!(a, b);
    }

    #[test]
    fn specs_parse_and_hit_the_window() {
        assert_eq!(spec_text("nan", 5, 4, 2), "nan:obs=2@5..9");
        assert_eq!(spec_text("dropout", 5, 1, 2), "dropout@5..6");
        for kind in KINDS {
            let s: FaultSpec = spec_text(kind, 10, 16, 1).parse().unwrap();
            assert_eq!(s.faults.len(), 1);
            assert_eq!(s.faults[0].model.name(), kind);
        }
    }
}
