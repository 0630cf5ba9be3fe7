//! The plausibility table of a bundle, derived from the plant: the range of each observation
//! component and the largest change from one step to the next, over the frames the plant produced
//! under the certification campaign's controllers (every family, both start sets, with the
//! shield at the bundle's margin and without it), then widened by a slack. Used to give an
//! existing bundle its fault policy without retraining (`firmware-sim plausibility`).
//!
//! The episodes use the campaign's seeds of a *derivation seed* (default 1, certification's is
//! 0), so the episodes that certify a bundle are not those its table was read from.
//!
//! The same transitions (frame, action the plant received, next frame) fit the `predict`
//! answer's one-step predictor ([`crate::predictor_fit`]).

use anyhow::{bail, Result};
use bundle_build::{with_fault_policy, OwnedFaultPolicy};
use shield_core::{Answer, Bundle, MAX_PREDICT_OBS};

use crate::certify::{
    episode_seed, factory, families, flash_for, run_episode, CertifyConfig, Key, START_SETS,
};
use crate::faults::FaultSpec;
use crate::predictor_fit::{FitResult, LinearFit};

/// How the table is derived.
#[derive(Clone, Debug, PartialEq)]
pub struct DeriveConfig {
    /// Episodes per family and start set (each run with and without the shield).
    pub episodes: usize,
    /// Derivation seed (the campaign seeds of [`episode_seed`]).
    pub seed: u64,
    /// Cap on steps per episode (`None`: the task's length).
    pub max_steps: Option<usize>,
    /// Each side of the range grows by this share of its span.
    pub pad: f32,
    /// The largest change seen is multiplied by this.
    pub step_factor: f32,
    /// Knots of the predictor's input map per action component (0: linear in the action).
    pub knots: u8,
}

impl Default for DeriveConfig {
    fn default() -> Self {
        DeriveConfig {
            episodes: 8,
            seed: 1,
            max_steps: None,
            pad: 0.1,
            step_factor: 1.5,
            knots: 0,
        }
    }
}

/// What the plant produced, per observation component, and the table made from it.
#[derive(Clone, Debug, PartialEq)]
pub struct Derived {
    /// Smallest value seen.
    pub seen_low: Vec<f32>,
    /// Largest value seen.
    pub seen_high: Vec<f32>,
    /// Largest change between consecutive frames seen.
    pub seen_step: Vec<f32>,
    /// The table's low (widened).
    pub low: Vec<f32>,
    /// The table's high (widened).
    pub high: Vec<f32>,
    /// The table's max step (widened).
    pub max_step: Vec<f32>,
    /// Episodes run.
    pub episodes: usize,
    /// Frames seen.
    pub frames: u64,
    /// The step factor the table was widened with (the predictor's tolerance gets it too).
    pub step_factor: f32,
    /// The one-step predictor's fit over the same episodes' transitions (`None` above
    /// [`MAX_PREDICT_OBS`] components: not kept).
    pub fit: Option<LinearFit>,
}

/// The absolute floor of every widening: a component that never moved still gets this much room
/// (relative to its size), so float noise in a constant component is not a fault.
fn floor(v: f32) -> f32 {
    1e-4 * v.abs().max(1.0)
}

/// Widen what was seen: each side by `pad · span` (at least [`floor`]), the step by
/// `step_factor` (plus the floor).
pub fn widen(low: f32, high: f32, step: f32, cfg: &DeriveConfig) -> (f32, f32, f32) {
    let span = high - low;
    let lo = low - (cfg.pad * span).max(floor(low));
    let hi = high + (cfg.pad * span).max(floor(high));
    let st = cfg.step_factor * step + floor(high.abs().max(low.abs()));
    (lo, hi, st)
}

/// Derive the table of `bundle` (any fault policy it carries is set aside for the runs).
///
/// # Errors
/// Not a bundle, an unknown task, no frames, or a run that fails.
pub fn derive(bundle: &[u8], cfg: &DeriveConfig) -> Result<Derived> {
    let plain = with_fault_policy(bundle, None)?;
    let parsed = Bundle::parse(&plain).map_err(|e| anyhow::anyhow!("not a bundle: {e}"))?;
    let task = crate::sil::bundle_task(&parsed).map_err(|e| anyhow::anyhow!("{e}"))?;
    let n = usize::from(parsed.header().obs_dim);
    let h = parsed.header();
    let mut fit =
        (n <= MAX_PREDICT_OBS).then(|| LinearFit::new(n, (&h.act_low, &h.act_high), cfg.knots));
    let (fams, _) = families(&parsed, &CertifyConfig::default());
    let flash = flash_for(&plain)?;
    let none = FaultSpec::default();
    let mut low = vec![f32::INFINITY; n];
    let mut high = vec![f32::NEG_INFINITY; n];
    let mut step = vec![0.0f32; n];
    let (mut episodes, mut frames) = (0, 0u64);
    for f in &fams {
        let mut fac = factory(&f.member, &parsed);
        for &start in &START_SETS {
            for i in 0..cfg.episodes {
                let key = Key {
                    task,
                    start,
                    seed: episode_seed(cfg.seed, &f.name, start, i),
                    max_steps: cfg.max_steps,
                };
                for shield in [true, false] {
                    let (r, _, _) = run_episode(&flash, key, fac.as_mut(), shield, true, &none)?;
                    episodes += 1;
                    for (t, a) in r.executed.iter().enumerate() {
                        if let (Some(fit), Some((s, _)), Some((next, _))) =
                            (fit.as_mut(), r.frames.get(t), r.frames.get(t + 1))
                        {
                            fit.add(s, a, next);
                        }
                    }
                    let mut prev: Option<&[f32]> = None;
                    for (obs, _) in &r.frames {
                        frames += 1;
                        for (j, &x) in obs.iter().enumerate().take(n) {
                            low[j] = low[j].min(x);
                            high[j] = high[j].max(x);
                            if let Some(p) = prev {
                                step[j] = step[j].max((x - p[j]).abs());
                            }
                        }
                        prev = Some(obs);
                    }
                }
            }
        }
    }
    if frames == 0 {
        bail!("no frame was produced: nothing to derive a table from");
    }
    let mut d = Derived {
        seen_low: low.clone(),
        seen_high: high.clone(),
        seen_step: step.clone(),
        low: Vec::with_capacity(n),
        high: Vec::with_capacity(n),
        max_step: Vec::with_capacity(n),
        episodes,
        frames,
        step_factor: cfg.step_factor,
        fit,
    };
    for j in 0..n {
        let (lo, hi, st) = widen(low[j], high[j], step[j], cfg);
        d.low.push(lo);
        d.high.push(hi);
        d.max_step.push(st);
    }
    Ok(d)
}

impl Derived {
    /// The predictor fitted on the transitions (for the answer `predict`).
    ///
    /// # Errors
    /// More than [`MAX_PREDICT_OBS`] observation components, or a fit that fails.
    pub fn predictor(&self) -> Result<FitResult> {
        let n = self.low.len();
        match &self.fit {
            Some(fit) => fit.solve(),
            None => bail!(
                "the answer predict is for at most {MAX_PREDICT_OBS} observation components; this bundle has {n}"
            ),
        }
    }

    /// The fault policy with this table (and, for the answer `predict`, the fitted predictor).
    ///
    /// # Errors
    /// The predictor's ([`Derived::predictor`]).
    pub fn policy(
        &self,
        answer: Answer,
        stuck_frames: u8,
        repair: (u8, u16),
        safe_action: Vec<f32>,
    ) -> Result<OwnedFaultPolicy> {
        let predictor = match answer {
            // The tolerance widened like `max_step` (× the step factor, plus the floor).
            Answer::Predict { .. } => {
                let floors: Vec<f32> = (0..self.low.len())
                    .map(|i| floor(self.low[i].abs().max(self.high[i].abs())))
                    .collect();
                Some(self.predictor()?.with_tolerance(self.step_factor, &floors))
            }
            _ => None,
        };
        Ok(OwnedFaultPolicy {
            low: self.low.clone(),
            high: self.high.clone(),
            max_step: self.max_step.clone(),
            stuck_frames,
            repair: repair.0,
            repair_frames: repair.1,
            answer,
            safe_action,
            predictor,
        })
    }

    /// The table as Markdown, one row per component named by the task.
    pub fn markdown(&self, names: &[String]) -> String {
        let mut s = String::from(
            "| component | seen low | seen high | seen max step | table low | table high | table max step |\n|---|---:|---:|---:|---:|---:|---:|\n",
        );
        for j in 0..self.low.len() {
            let name = names.get(j).map_or("?", |n| n.as_str());
            s.push_str(&format!(
                "| {j} {name} | {} | {} | {} | {} | {} | {} |\n",
                self.seen_low[j],
                self.seen_high[j],
                self.seen_step[j],
                self.low[j],
                self.high[j],
                self.max_step[j]
            ));
        }
        s
    }
}

/// Parse an answer: `safe-default`, `hold:N`, `extrapolate:N`, `mean-command:N`,
/// `filter-default:N` or `predict:N` (N frames, ≥ 1).
///
/// # Errors
/// What is wrong with it.
pub fn parse_answer(s: &str) -> std::result::Result<Answer, String> {
    let frames = |n: &str| {
        n.parse::<u16>()
            .ok()
            .filter(|n| *n >= 1)
            .ok_or_else(|| format!("answer '{s}': frames must be a whole number in 1..=65535"))
    };
    match s.split_once(':') {
        None if s == "safe-default" => Ok(Answer::SafeDefault),
        Some(("hold", n)) => Ok(Answer::HoldShield { frames: frames(n)? }),
        Some(("extrapolate", n)) => Ok(Answer::ExtrapolateShield { frames: frames(n)? }),
        Some(("filter-default", n)) => Ok(Answer::FilterSafeDefault { frames: frames(n)? }),
        Some(("mean-command", n)) => Ok(Answer::HoldMeanCommand { frames: frames(n)? }),
        Some(("predict", n)) => Ok(Answer::Predict { frames: frames(n)? }),
        _ => Err(format!(
            "unknown answer '{s}'; known: safe-default, hold:N, extrapolate:N, mean-command:N, filter-default:N, predict:N"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn answers_parse_and_bad_ones_say_why() {
        assert_eq!(parse_answer("safe-default"), Ok(Answer::SafeDefault));
        assert_eq!(parse_answer("hold:4"), Ok(Answer::HoldShield { frames: 4 }));
        assert_eq!(
            parse_answer("extrapolate:16"),
            Ok(Answer::ExtrapolateShield { frames: 16 })
        );
        assert_eq!(parse_answer("predict:8"), Ok(Answer::Predict { frames: 8 }));
        assert_eq!(
            parse_answer("hold:0").unwrap_err(),
            "answer 'hold:0': frames must be a whole number in 1..=65535"
        );
        assert!(parse_answer("pray")
            .unwrap_err()
            .starts_with("unknown answer 'pray'"));
    }

    #[test]
    fn widening_keeps_room_around_what_was_seen() {
        let cfg = DeriveConfig::default();
        assert_eq!(widen(-1.0, 1.0, 0.5, &cfg), (-1.2, 1.2, 0.75 + 1e-4));
        // A constant component still gets the floor on both sides and in its step.
        let (lo, hi, st) = widen(3.0, 3.0, 0.0, &cfg);
        assert!(lo < 3.0 && hi > 3.0 && st > 0.0);
        assert_eq!((lo, hi), (3.0 - 3e-4, 3.0 + 3e-4));
    }
}
