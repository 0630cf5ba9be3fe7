//! Integer requantization, bit-exact with TFLite-Micro / CMSIS-NN.
//!
//! The host exporter turns each real multiplier `m = in_scale·w_scale[c]/out_scale` into a
//! fixed-point pair `(q, shift)` with [`quantize_multiplier`] (f64, prepare time); the device only
//! ever runs the integer functions below (see `host-trainer/README-export.md`). The rounding scheme
//! is data read from the bundle header ([`Rounding`]), never a build flag, so host and device
//! cannot silently disagree.

use serde::{Deserialize, Serialize};

/// How a 32-bit accumulator is scaled back to 8 bits.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Rounding {
    /// TFLite-Micro's default: [`srdhm`] (rounding at the 2³¹ division) followed by
    /// [`rdbpot`] (round half away from zero at the right shift). Two roundings.
    Double,
    /// One rounding: the 64-bit product `acc·q` is shifted right by `31 - shift` with
    /// round-half-up (TFLM's `TFLITE_SINGLE_ROUNDING`). Differs from `Double` on ~4% of inputs.
    Single,
}

/// Saturating rounding doubling high multiply: `round(a·b / 2³¹)`.
///
/// The only overflow case, `i32::MIN · i32::MIN`, saturates to `i32::MAX`. The division truncates
/// toward zero (not an arithmetic shift); with the sign-dependent nudge (`2³⁰` or `1 − 2³⁰`) exact
/// ties therefore round toward +∞ (0.5 → 1, −0.5 → 0), as gemmlowp's
/// `SaturatingRoundingDoublingHighMul` does.
#[inline]
pub fn srdhm(a: i32, b: i32) -> i32 {
    if a == i32::MIN && b == i32::MIN {
        return i32::MAX;
    }
    let ab = i64::from(a) * i64::from(b);
    let nudge: i64 = if ab >= 0 { 1 << 30 } else { 1 - (1 << 30) };
    // |ab + nudge| < 2^62 + 2^30 cannot overflow i64; the quotient fits i32 because only
    // MIN·MIN reaches 2^62.
    ((ab + nudge) / (1i64 << 31)) as i32
}

/// Rounding divide by a power of two: `round(x / 2^e)`, ties away from zero. `e` in `0..=31`.
#[inline]
pub fn rdbpot(x: i32, e: u32) -> i32 {
    let e = e.min(31);
    let mask: i32 = ((1i64 << e) - 1) as i32;
    let rem = x & mask;
    let thr = (mask >> 1) + i32::from(x < 0);
    (x >> e) + i32::from(rem > thr)
}

/// Scale an accumulator by the fixed-point multiplier `q·2^(shift-31)`.
///
/// `shift` must lie in `[-31, 30]` and `q >= 0`; [`crate::Bundle::parse`] checks both, so this
/// never sees other values from a parsed bundle (out-of-range shifts are clamped, not a panic).
/// Double rounding follows `MultiplyByQuantizedMultiplier` in TFLM `common.h`: the left shift
/// wraps like the C code's unsigned multiply.
#[inline]
pub fn requantize(acc: i32, q: i32, shift: i8, mode: Rounding) -> i32 {
    let shift = i32::from(shift).clamp(-31, 30);
    match mode {
        Rounding::Double => {
            let left = shift.max(0) as u32;
            let right = (-shift).max(0) as u32;
            rdbpot(srdhm(acc.wrapping_mul(1i32 << left), q), right)
        }
        Rounding::Single => {
            // total right shift 31 - shift is in 1..=62; round half up as TFLM's single rounding.
            let total = (31 - shift) as u32;
            let prod = i64::from(acc) * i64::from(q);
            let round = 1i64 << (total - 1);
            let r = (prod.wrapping_add(round)) >> total;
            r.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32
        }
    }
}

/// Host-side, prepare time: the fixed-point pair `(q, shift)` for a real multiplier `m >= 0`.
///
/// `(frac, e) = frexp(m)`, `q = round_half_away(frac·2³¹)`, `q == 2³¹ → q/2, e+1`, `e < -31 → 0`;
/// shifts above 30 saturate to the largest representable multiplier. This is what the exporter
/// stores per output channel; the device never calls it. Pure and `no_std` (uses `libm::frexp`),
/// so the exporter reuses it instead of keeping a second copy.
pub fn quantize_multiplier(m: f64) -> (i32, i8) {
    if m.is_nan() || m <= 0.0 || !m.is_finite() {
        return (0, 0);
    }
    let (frac, mut e) = libm::frexp(m);
    let mut q = libm::round(frac * 2147483648.0) as i64;
    if q == 1i64 << 31 {
        q /= 2;
        e += 1;
    }
    if e < -31 {
        return (0, 0);
    }
    if e > 30 {
        return (i32::MAX, 30);
    }
    (q as i32, e as i8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[track_caller]
    fn check(acc: i32, q: i32, shift: i8, mode: Rounding, want: i32) {
        assert_eq!(
            requantize(acc, q, shift, mode),
            want,
            "acc={acc} q={q} shift={shift} {mode:?}"
        );
    }

    #[test]
    fn srdhm_hand_cases() {
        // 2^30 * 2^30 / 2^31 = 2^29 exactly.
        assert_eq!(srdhm(1 << 30, 1 << 30), 1 << 29);
        // Only overflow: MIN*MIN saturates.
        assert_eq!(srdhm(i32::MIN, i32::MIN), i32::MAX);
        // MIN * MAX = -2^62 + 2^31 -> /2^31 = -(2^31) + 1.
        assert_eq!(srdhm(i32::MIN, i32::MAX), -i32::MAX);
        // Ties: 0.5 -> 1 but -0.5 -> 0 and -1.5 -> -1: the negative nudge is 1 - 2^30, not
        // -2^30, so with truncating division ties go up (gemmlowp behaviour, not "away").
        assert_eq!(srdhm(1, 1 << 30), 1);
        assert_eq!(srdhm(-1, 1 << 30), 0);
        assert_eq!(srdhm(-3, 1 << 30), -1);
        assert_eq!(srdhm(3, 1 << 30), 2);
        // Just below a tie: 3 * 2^29 / 2^31 = 0.75 -> 1; 1 * (2^30 - 1) / 2^31 < 0.5 -> 0.
        assert_eq!(srdhm(1, (1 << 30) - 1), 0);
        assert_eq!(srdhm(-1, (1 << 30) - 1), 0);
        assert_eq!(srdhm(0, i32::MAX), 0);
    }

    #[test]
    fn rdbpot_hand_cases() {
        assert_eq!(rdbpot(5, 1), 3); // 2.5 -> 3
        assert_eq!(rdbpot(-5, 1), -3); // -2.5 -> -3
        assert_eq!(rdbpot(6, 2), 2); // 1.5 -> 2
        assert_eq!(rdbpot(-6, 2), -2); // -1.5 -> -2
        assert_eq!(rdbpot(5, 2), 1); // 1.25 -> 1
        assert_eq!(rdbpot(-5, 2), -1);
        assert_eq!(rdbpot(7, 0), 7);
        assert_eq!(rdbpot(i32::MIN, 31), -1);
        assert_eq!(rdbpot(i32::MAX, 31), 1); // 0.99999 -> 1
        assert_eq!(rdbpot(i32::MIN, 30), -2);
    }

    #[test]
    fn requantize_double_hand_cases() {
        let half = 1 << 30; // q = 2^30 is the multiplier 0.5 at shift 0
        check(3, half, 0, Rounding::Double, 2); // 1.5 -> 2
        check(-3, half, 0, Rounding::Double, -1); // -1.5 -> -1: srdhm rounds ties up
                                                  // srdhm(5, 2^30) = round(2.5) = 3; rdbpot(3, 1) = round(1.5) = 2: double rounding gives 2
                                                  // while the exact 1.25 rounds to 1. This is the documented double-rounding artefact.
        check(5, half, -1, Rounding::Double, 2);
        check(5, half, -1, Rounding::Single, 1);
        // shift 30: acc * 2^30 wraps exactly like the C code's multiply.
        check(1, half, 30, Rounding::Double, 1 << 29);
        check(
            3,
            half,
            30,
            Rounding::Double,
            srdhm(3i32.wrapping_mul(1 << 30), half),
        );
        // shift -31: everything but the largest magnitudes rounds to 0 or +-1.
        check(i32::MAX, i32::MAX, -31, Rounding::Double, 1);
        check(i32::MIN, i32::MAX, -31, Rounding::Double, -1);
        check(1000, i32::MAX, -31, Rounding::Double, 0);
        check(i32::MIN, i32::MIN, 0, Rounding::Double, i32::MAX);
        check(0, i32::MAX, 7, Rounding::Double, 0);
    }

    #[test]
    fn requantize_single_hand_cases() {
        let half = 1 << 30;
        check(3, half, 0, Rounding::Single, 2); // 1.5 -> 2 (half up)
        check(-3, half, 0, Rounding::Single, -1); // -1.5 -> -1 (half up)
        check(i32::MIN, i32::MAX, -31, Rounding::Single, -1);
        check(i32::MAX, i32::MAX, 30, Rounding::Single, i32::MAX); // saturates
        check(1, half, 30, Rounding::Single, 1 << 29);
    }

    #[test]
    fn quantize_multiplier_round_trips() {
        assert_eq!(quantize_multiplier(0.5), (1 << 30, 0));
        assert_eq!(quantize_multiplier(1.0), (1 << 30, 1));
        assert_eq!(quantize_multiplier(0.0), (0, 0));
        assert_eq!(quantize_multiplier(f64::NAN), (0, 0));
        assert_eq!(quantize_multiplier(1e-12), (0, 0));
        // frac rounding up to 2^31 renormalises.
        let (q, s) = quantize_multiplier(0.999_999_999_9);
        assert_eq!((q, s), (1 << 30, 1));
        for &m in &[0.003_f64, 0.017, 0.25, 0.7, 1.9] {
            let (q, s) = quantize_multiplier(m);
            let back = f64::from(q) * libm::pow(2.0, f64::from(s) - 31.0);
            assert!((back - m).abs() <= m * 1e-9, "{m} -> {q} {s}");
            // applying it to an accumulator matches the real product to within rounding.
            let acc = 12_345;
            let r = requantize(acc, q, s, Rounding::Double);
            assert!((f64::from(r) - f64::from(acc) * m).abs() <= 1.0, "{m}: {r}");
        }
    }
}
