//! The bisection line search (format v3's [`crate::LineSearchRule::Bisection`]).
//!
//! The scan tries `k = 1, (N−1)/N, …, 0` in order and takes the first candidate that passes. When
//! the candidates that pass form an interval containing `k = 0` (in candidate index `i`, `k =
//! (N − i)/N`: every `i ≥ m` passes and every `i < m` fails), the scan's answer is the interval's
//! end `m`, and bisection finds it with `⌈log₂ N⌉` certificates instead of up to `N`:
//!
//! - invariant: candidate `lo` fails (`lo = 0`, the proposal, failed before this runs) and
//!   candidate `hi` passes or is `N` and not yet evaluated;
//! - `mid = lo + (hi − lo)/2` passes → `hi = mid`, else `lo = mid`, until `hi = lo + 1`;
//! - then `hi` is the answer if it was seen to pass; if `hi = N` was never evaluated it is
//!   evaluated now, and the answer is it if it passes, else `a_h` with its certificate (what the
//!   scan returns when nothing passes).
//!
//! Whatever the certificate does along the segment, the answer is a candidate that was seen to
//! pass or the `a_h` fallback: never a candidate that failed.

/// The outcome of [`bisect`] in candidate indices.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bisected {
    /// The winning candidate's index `i` (`k = (N − i)/N`) and certificate; `None`: `a_h`.
    pub winner: Option<(u8, f32)>,
    /// Certificate of the last candidate evaluated (the one reported with the `a_h` fallback:
    /// always candidate `N`'s then, as in the scan).
    pub last_z: f32,
    /// Certificates evaluated (the proposal's, evaluated before, not counted).
    pub evaluated: u8,
}

/// Bisection over candidates `1..=n` (candidate 0, the proposal, has failed). `z_of(i)` is the
/// certificate of candidate `i`, `passes(z)` the threshold test. At most `⌈log₂ n⌉ + 1` calls of
/// `z_of`, each with `1 ≤ i ≤ n`.
pub fn bisect(n: u8, mut z_of: impl FnMut(u8) -> f32, passes: impl Fn(f32) -> bool) -> Bisected {
    let (mut lo, mut hi) = (0u8, n);
    let mut hi_z: Option<f32> = None; // certificate of `hi` once it was seen to pass
    let mut last_z = f32::NAN;
    let mut evaluated = 0u8;
    while hi.saturating_sub(lo) > 1 {
        let mid = lo + (hi - lo) / 2;
        let z = z_of(mid);
        evaluated = evaluated.saturating_add(1);
        last_z = z;
        if passes(z) {
            hi = mid;
            hi_z = Some(z);
        } else {
            lo = mid;
        }
    }
    if let Some(z) = hi_z {
        return Bisected {
            winner: Some((hi, z)),
            last_z,
            evaluated,
        };
    }
    // `hi` is still `n` (k = 0), never evaluated.
    let z = z_of(n);
    evaluated = evaluated.saturating_add(1);
    Bisected {
        winner: if passes(z) { Some((n, z)) } else { None },
        last_z: z,
        evaluated,
    }
}

/// The most certificates [`bisect`] evaluates for resolution `n`, plus the proposal's: the
/// worst-case `candidates` of an Eval decision under bisection (6 for `n = 10`, against the
/// scan's `n + 1 = 11`).
pub const fn worst_candidates(n: u8) -> u8 {
    // ⌈log₂ n⌉ midpoints at most (n ≥ 1), one evaluation of k = 0, the proposal.
    let mut mids = 0u8;
    let mut span = 1u16;
    while span < n as u16 {
        span *= 2;
        mids += 1;
    }
    mids + 2
}
