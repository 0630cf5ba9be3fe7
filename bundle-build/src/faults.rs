//! Owned fault policies (bundle format v2): the plausibility table and the answer to an
//! untrusted frame, written onto an existing bundle with its weights and margin unchanged.

use std::fmt;

use shield_core::{Answer, Bundle, BundleError, FaultPolicy, Predictor, WriteError, MAX_ACT};

use crate::owned::write_parts;

/// A fault policy the host owns (one entry per observation component).
#[derive(Clone, Debug, PartialEq)]
pub struct OwnedFaultPolicy {
    /// Lowest plausible value per component.
    pub low: Vec<f32>,
    /// Highest plausible value per component.
    pub high: Vec<f32>,
    /// Largest plausible change per step per component.
    pub max_step: Vec<f32>,
    /// Bit-identical fresh frames in a row that make a stuck sensor (0: off).
    pub stuck_frames: u8,
    /// Non-finite components repaired from the last trusted frame (0: off).
    pub repair: u8,
    /// The longest run of repaired frames.
    pub repair_frames: u16,
    /// What the device commands on an untrusted frame.
    pub answer: Answer,
    /// The task's safe default action.
    pub safe_action: Vec<f32>,
    /// With the answer `Predict`: the state predictor.
    pub predictor: Option<OwnedPredictor>,
}

/// A state predictor the host owns (`shield_core::Predictor`).
#[derive(Clone, Debug, PartialEq)]
pub struct OwnedPredictor {
    /// Knots of the input map per action component (0: linear).
    pub knots: u8,
    /// The coefficients of `ŝ' = A·ŝ + B·φ(a) + c` in storage order (`A` and `B` row-major,
    /// then `c`).
    pub coefficients: Vec<f32>,
}

impl OwnedFaultPolicy {
    /// The table in bundle encoding: per component `low`, `high`, `max_step`, f32 LE.
    pub fn table_bytes(&self) -> Vec<u8> {
        self.low
            .iter()
            .zip(&self.high)
            .zip(&self.max_step)
            .flat_map(|((l, h), s)| [l.to_le_bytes(), h.to_le_bytes(), s.to_le_bytes()])
            .flatten()
            .collect()
    }

    /// The predictor's coefficients in bundle encoding (f32 LE), if there is one.
    pub fn predictor_bytes(&self) -> Option<Vec<u8>> {
        let p = self.predictor.as_ref()?;
        Some(
            p.coefficients
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect(),
        )
    }

    /// The predictor borrowing `model` (from [`OwnedFaultPolicy::predictor_bytes`]).
    pub fn predictor_view<'m>(&self, model: Option<&'m [u8]>) -> Option<Predictor<'m>> {
        let knots = self.predictor.as_ref()?.knots;
        model.map(|model| Predictor { knots, model })
    }
}

/// Why [`with_fault_policy`] refused.
#[derive(Clone, Debug, PartialEq)]
pub enum PolicyError {
    /// The input is not a bundle.
    Parse(BundleError),
    /// More safe-action entries than a bundle holds.
    SafeAction(usize),
    /// The writer refused the parts (the parser's rules: table length, order, bounds).
    Write(WriteError),
}

impl fmt::Display for PolicyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PolicyError::Parse(e) => write!(f, "not a bundle: {e}"),
            PolicyError::SafeAction(n) => {
                write!(
                    f,
                    "safe action of {n} entries; a bundle holds at most {MAX_ACT}"
                )
            }
            PolicyError::Write(e) => write!(f, "writing the fault policy: {e}"),
        }
    }
}

impl std::error::Error for PolicyError {}

/// `bundle` with its fault policy set to `policy` (format v2), or removed with `None` (format
/// v1). Networks, header and margin are kept byte for byte in the body; the bundle gets a fresh
/// CRC from shield-core's writer, which checks the policy with the parser's rules.
///
/// # Errors
/// [`PolicyError`]: not a bundle, or a policy the parser would refuse.
pub fn with_fault_policy(
    bundle: &[u8],
    policy: Option<&OwnedFaultPolicy>,
) -> Result<Vec<u8>, PolicyError> {
    // Declared before the parts, which borrow it.
    let table = policy.map(OwnedFaultPolicy::table_bytes);
    let model = policy.and_then(OwnedFaultPolicy::predictor_bytes);
    let parsed = Bundle::parse(bundle).map_err(PolicyError::Parse)?;
    let mut parts = parsed.parts().clone();
    parts.faults = match (policy, &table) {
        (Some(p), Some(t)) => {
            let safe_action = heapless::Vec::from_slice(&p.safe_action)
                .map_err(|_| PolicyError::SafeAction(p.safe_action.len()))?;
            Some(FaultPolicy {
                table: t,
                stuck_frames: p.stuck_frames,
                repair: p.repair,
                repair_frames: p.repair_frames,
                answer: p.answer,
                safe_action,
                predictor: p.predictor_view(model.as_deref()),
            })
        }
        _ => None,
    };
    write_parts(&parts).map_err(PolicyError::Write)
}
