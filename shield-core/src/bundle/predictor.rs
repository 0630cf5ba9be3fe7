//! The one-step state predictor of the `Predict` answer (format v2): `ŝ' = A·ŝ + B·a + c` in
//! observation coordinates, fitted on the host from plant episodes and stored as f32 in the fault
//! policy, so that the firmware can keep running the shield on an estimate of the state while it
//! has no trusted frame (`docs/bundle-v2.md`, section 2).
//!
//! Like the tensors, the coefficients are a byte string borrowed from the bundle and decoded with
//! `from_le_bytes` at use: a bundle in flash costs no RAM for them.

use serde::{Deserialize, Serialize};

use super::parse::le_f32;

/// The largest observation dimension a predictor is accepted for. A full `A` grows as `obs_dim²`
/// (16 components: 1 kB of f32 and 256 multiply-adds per predicted step); the tasks above it are
/// the navigation robots, whose ~60 lidar and sensor components are not a linear function of the
/// previous frame and the wheel commands, so a linear predictor would carry nothing there.
pub const MAX_PREDICT_OBS: usize = 16;

/// The most knots of a predictor's input map per action component.
pub const MAX_PREDICT_KNOTS: u8 = 16;

/// The coefficients of `ŝ' = A·ŝ + B·φ(a) + c`: `A` (`obs_dim × obs_dim`), then `B`
/// (`obs_dim × inputs`), both row-major, then `c` (`obs_dim`), then the tolerance `r`
/// (`obs_dim`, each ≥ 0): the largest one-step error of the prediction the plant is expected to
/// produce per component (0: that component is not checked against the prediction); f32 LE.
///
/// `φ(a)` is the input map: with `knots = 0` the action itself (`inputs = act_dim`, the linear
/// predictor); with `knots = K ≥ 2`, per action component `j` the `K` hat functions on knots
/// evenly spaced over `[act_low[j], act_high[j]]` (`inputs = K·act_dim`), so that `B·φ(a)` is
/// any piecewise-linear function of each component: an actuator that saturates inside its
/// command range or has a dead zone is then still predicted (see [`hat`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Predictor<'a> {
    /// Knots of the input map per action component (0: linear; else 2..=[`MAX_PREDICT_KNOTS`]).
    pub knots: u8,
    /// `4·obs_dim·(obs_dim + inputs + 2)` bytes.
    #[serde(serialize_with = "super::as_bytes")]
    pub model: &'a [u8],
}

/// The number of inputs `φ(a)` has for `act_dim` components and `knots` knots.
pub const fn predictor_inputs(act_dim: usize, knots: u8) -> usize {
    if knots == 0 {
        act_dim
    } else {
        act_dim * knots as usize
    }
}

/// The number of f32 values of a predictor for these dimensions (coefficients and tolerance).
pub const fn predictor_len(obs_dim: usize, act_dim: usize, knots: u8) -> usize {
    obs_dim * (obs_dim + predictor_inputs(act_dim, knots) + 2)
}

/// The hat functions of `a` on `knots ≥ 2` knots evenly spaced over `[low, high]`: the knot
/// `k` below `a` and the weight `f` of the one above (`φ_k = 1 − f`, `φ_{k+1} = f`, the others
/// 0), with `a` clamped into the range first. A range of zero width (or a NaN) gives `(0, 0)`.
/// The host's fit computes its features with this same function.
pub fn hat(a: f32, low: f32, high: f32, knots: u8) -> (usize, f32) {
    let last = f32::from(knots.max(2) - 1);
    let u = (a - low) / (high - low) * last;
    // Below the range, at its start, or NaN (a zero-width range).
    if u.is_nan() || u <= 0.0 {
        return (0, 0.0);
    }
    let u = if u < last { u } else { last };
    // 0 < u ≤ last < 16: the cast is exact and in range.
    let k = (u as usize).min(usize::from(knots.max(2)) - 2);
    (k, u - k as f32)
}

impl Predictor<'_> {
    /// Coefficient `k` in storage order (0 past the end: never reached after validation, which
    /// fixes the length to the bundle's dimensions).
    pub fn coefficient(&self, k: usize) -> f32 {
        self.model.get(4 * k..).map_or(0.0, le_f32)
    }

    /// The tolerance `r[i]` of a predictor for `n` components and `m` actions.
    pub fn tolerance(&self, i: usize, n: usize, m: usize) -> f32 {
        self.coefficient(n * (n + predictor_inputs(m, self.knots) + 1) + i)
    }

    /// Component `i` of `A·s + B·φ(a) + c` for `n = s.len()`, `m = a.len()` and the action
    /// bounds `low`, `high` (the header's), summed in a fixed order (`c`, then `A`'s row, then
    /// `B`'s row) so that every build gives the same bits.
    pub fn component(&self, i: usize, s: &[f32], a: &[f32], low: &[f32], high: &[f32]) -> f32 {
        let n = s.len();
        let inputs = predictor_inputs(a.len(), self.knots);
        let mut acc = self.coefficient(n * (n + inputs) + i);
        for (j, x) in s.iter().enumerate() {
            acc += self.coefficient(i * n + j) * x;
        }
        let row = n * n + i * inputs;
        let k = usize::from(self.knots);
        for (j, u) in a.iter().enumerate() {
            if k == 0 {
                acc += self.coefficient(row + j) * u;
                continue;
            }
            let (lo, hi) = (bound(low, j), bound(high, j));
            let (at, f) = hat(*u, lo, hi, self.knots);
            acc += self.coefficient(row + j * k + at) * (1.0 - f);
            acc += self.coefficient(row + j * k + at + 1) * f;
        }
        acc
    }
}

fn bound(b: &[f32], j: usize) -> f32 {
    b.get(j).copied().unwrap_or(0.0)
}
