//! Format v2's fault policy: what the bundle knows about trustworthy sensor frames (a
//! plausibility table per observation component) and what the device commands while it has no
//! trusted frame (the answer, per task).
//!
//! It travels after the v1 body (`docs/bundle-v2.md`): a v1 bundle has none, and the firmware then
//! keeps its configured behaviour. The table is a byte string borrowed from the bundle (12 bytes
//! per component, decoded at use), so a bundle in flash costs no RAM for it.

use heapless::Vec;
use serde::{Deserialize, Serialize};

use super::parse::le_f32;
use super::predictor::Predictor;
use super::MAX_ACT;

/// Bytes per observation component in [`FaultPolicy::table`]: `low`, `high`, `max_step` (f32 LE).
pub const TABLE_ENTRY_LEN: usize = 12;

/// What the device commands on a step whose frame it does not trust.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Answer {
    /// The safe default action on every untrusted step.
    SafeDefault,
    /// `π_h` on the last trusted frame for up to `frames` untrusted steps in a row, then the safe
    /// default until a frame is trusted again.
    HoldShield {
        /// The longest blind period answered by `π_h` (steps).
        frames: u16,
    },
    /// `π_h` on the last trusted frame carried forward: moved on by the change between the last
    /// two trusted frames once per blind step (clamped into the table's range), for up to
    /// `frames` untrusted steps in a row, then the safe default.
    ExtrapolateShield {
        /// The longest blind period answered by `π_h` (steps).
        frames: u16,
    },
    /// The mean of the last two commands of trusted steps, held for up to `frames` untrusted
    /// steps in a row, then the safe default (for a controller that alternates, the mean is the
    /// part that holds the plant).
    HoldMeanCommand {
        /// The longest blind period answered by the mean command (steps).
        frames: u16,
    },
    /// The shield filter (Eval) on the last trusted frame with the safe default as the proposal:
    /// the safe default where the certificate passes it there, else its line search towards
    /// `π_h`; for up to `frames` untrusted steps in a row, then the safe default.
    FilterSafeDefault {
        /// The longest blind period answered by the filter (steps).
        frames: u16,
    },
    /// The usual shield on an estimate of the state: for up to `frames` untrusted steps in a
    /// row, the last trusted frame propagated by the policy's [`Predictor`] with the actions
    /// executed since (clamped into the table's range), the main controller's proposal on that
    /// estimate and the filter (Eval) of it there; then the safe default.
    Predict {
        /// The longest blind period answered on the estimate (steps).
        frames: u16,
    },
}

impl Answer {
    /// Short name for reports and the command line.
    pub const fn name(self) -> &'static str {
        match self {
            Answer::SafeDefault => "safe-default",
            Answer::HoldShield { .. } => "hold",
            Answer::ExtrapolateShield { .. } => "extrapolate",
            Answer::FilterSafeDefault { .. } => "filter-default",
            Answer::HoldMeanCommand { .. } => "mean-command",
            Answer::Predict { .. } => "predict",
        }
    }

    /// The longest blind period answered by `π_h` (0 for the safe default).
    pub const fn frames(self) -> u16 {
        match self {
            Answer::SafeDefault => 0,
            Answer::HoldShield { frames }
            | Answer::ExtrapolateShield { frames }
            | Answer::FilterSafeDefault { frames }
            | Answer::HoldMeanCommand { frames }
            | Answer::Predict { frames } => frames,
        }
    }
}

/// Why a frame with finite values of the right length is still not trusted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Implausible {
    /// Component `index` lies outside the table's `[low, high]`.
    OutOfRange {
        /// Observation component.
        index: u8,
    },
    /// Component `index` moved more than `max_step` per step since the last trusted frame.
    Jump {
        /// Observation component.
        index: u8,
    },
}

/// The plausibility table and the answer (format v2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FaultPolicy<'a> {
    /// Per observation component, [`TABLE_ENTRY_LEN`] bytes: the lowest and highest value seen
    /// (`low ≤ high`) and the largest change from one step to the next (`max_step ≥ 0`), f32 LE.
    #[serde(serialize_with = "super::as_bytes")]
    pub table: &'a [u8],
    /// A fresh frame bit-identical to the frame before it on this many frames in a row is a stuck
    /// sensor (0: off).
    pub stuck_frames: u8,
    /// A frame with at least one and at most this many non-finite components, whose other
    /// components pass the checks, is repaired: those components take the last trusted frame's
    /// values and the frame goes through the main controller and the filter as usual, while the
    /// steps since the last trusted frame are at most `repair_frames` (0: off; the fault is
    /// counted either way).
    pub repair: u8,
    /// The longest run of repaired frames (steps since the last trusted frame).
    pub repair_frames: u16,
    /// The answer to an untrusted frame.
    pub answer: Answer,
    /// The task's safe default action (`act_dim` entries, inside the action bounds).
    pub safe_action: Vec<f32, MAX_ACT>,
    /// The state predictor, present exactly when the answer is [`Answer::Predict`]. Not part of
    /// the derived encoding: it follows the policy's last field in the bundle, and only for that
    /// answer, so every policy without it keeps its bytes.
    #[serde(skip)]
    pub predictor: Option<Predictor<'a>>,
}

impl FaultPolicy<'_> {
    /// `(low, high, max_step)` of component `i` (zeros past the table: never reached after
    /// validation, which fixes the table's length to `obs_dim` entries).
    pub fn entry(&self, i: usize) -> (f32, f32, f32) {
        let at = |k: usize| {
            self.table
                .get(i * TABLE_ENTRY_LEN + 4 * k..)
                .map_or(0.0, le_f32)
        };
        (at(0), at(1), at(2))
    }

    /// Check a finite frame: every component inside `[low, high]`, and (with a last trusted frame
    /// `blind` steps back, `blind ≥ 1`) no component further from it than `blind · max_step`.
    /// Components are checked in order, the range before the change; the first failure is
    /// reported.
    ///
    /// # Errors
    /// [`Implausible`] naming the component.
    pub fn check(&self, obs: &[f32], last: Option<(&[f32], u32)>) -> Result<(), Implausible> {
        for (i, &x) in obs.iter().enumerate() {
            let (low, high, step) = self.entry(i);
            let index = u8::try_from(i).unwrap_or(u8::MAX);
            if !(x >= low && x <= high) {
                return Err(Implausible::OutOfRange { index });
            }
            if let Some((prev, blind)) = last {
                let p = prev.get(i).copied().unwrap_or(x);
                // f32 products of a finite step and a count: exact enough, and never NaN.
                let bound = step * (blind.max(1) as f32);
                if (x - p).abs() > bound {
                    return Err(Implausible::Jump { index });
                }
            }
        }
        Ok(())
    }

    /// One predicted step: `out[i] = clamp_i((A·s + B·φ(a) + c)[i])` for `i < s.len()`, with
    /// the action bounds `act` (`(act_low, act_high)` of the header: the input map's range),
    /// where a component that comes out non-finite (only from a non-finite `a`, which the
    /// firmware never commands) keeps `clamp_i(s[i])`. Without a predictor, `out` is `s` clamped
    /// (a hold).
    pub fn predict(&self, s: &[f32], a: &[f32], act: (&[f32], &[f32]), out: &mut [f32]) {
        for (i, o) in out.iter_mut().enumerate().take(s.len()) {
            let held = s.get(i).copied().unwrap_or(0.0);
            let x = self
                .predictor
                .map_or(held, |p| p.component(i, s, a, act.0, act.1));
            *o = self.clamp(i, if x.is_finite() { x } else { held });
        }
    }

    /// The prediction check: with a predictor, every component `i` of `obs` within
    /// `blind · r[i]` of the prediction `predicted` (`r` its tolerance, `blind ≥ 1` the steps
    /// since the last trusted frame, from which `predicted` was propagated; a component whose
    /// tolerance is 0 is not checked). Without a predictor every frame passes.
    ///
    /// # Errors
    /// [`Implausible::Jump`] naming the first component further off.
    pub fn check_prediction(
        &self,
        obs: &[f32],
        predicted: &[f32],
        act_dim: usize,
        blind: u32,
    ) -> Result<(), Implausible> {
        let Some(p) = self.predictor else {
            return Ok(());
        };
        let n = obs.len();
        for (i, (x, e)) in obs.iter().zip(predicted).enumerate() {
            let r = p.tolerance(i, n, act_dim);
            if r > 0.0 && (x - e).abs() > r * (blind.max(1) as f32) {
                let index = u8::try_from(i).unwrap_or(u8::MAX);
                return Err(Implausible::Jump { index });
            }
        }
        Ok(())
    }

    /// Clamp `x` into component `i`'s range.
    pub fn clamp(&self, i: usize, x: f32) -> f32 {
        let (low, high, _) = self.entry(i);
        if x < low {
            low
        } else if x > high {
            high
        } else {
            x
        }
    }
}
