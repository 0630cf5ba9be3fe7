//! Element-wise activations with their backward passes.

use serde::{Deserialize, Serialize};

/// An element-wise activation applied after a [`Linear`](super::Linear) layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Activation {
    /// `max(z, 0)`.
    Relu,
    /// `tanh(z)`.
    Tanh,
    /// `z * sigmoid(z)` (also called SiLU); used by the dynamics-model ensemble.
    Swish,
    /// `z` (output layers).
    Identity,
}

impl Activation {
    /// Writes `f(z)` into `a` (`a.len() == z.len()`).
    pub fn forward(self, z: &[f32], a: &mut [f32]) {
        debug_assert_eq!(z.len(), a.len());
        match self {
            Activation::Relu => a.iter_mut().zip(z).for_each(|(a, &z)| *a = z.max(0.0)),
            Activation::Tanh => a.iter_mut().zip(z).for_each(|(a, &z)| *a = tanh_fast(z)),
            Activation::Swish => a
                .iter_mut()
                .zip(z)
                .for_each(|(a, &z)| *a = z * sigmoid_fast(z)),
            Activation::Identity => a.copy_from_slice(z),
        }
    }

    /// Applies `f` in place (for activations whose backward needs only the output).
    pub fn forward_in_place(self, a: &mut [f32]) {
        match self {
            Activation::Relu => a.iter_mut().for_each(|a| *a = a.max(0.0)),
            Activation::Tanh => a.iter_mut().for_each(|a| *a = tanh_fast(*a)),
            Activation::Swish => a.iter_mut().for_each(|a| *a *= sigmoid_fast(*a)),
            Activation::Identity => {}
        }
    }

    /// Turns `d`, the gradient with respect to the activation output `a = f(z)`, into the gradient with
    /// respect to `z`, in place.
    pub fn backward(self, z: &[f32], a: &[f32], d: &mut [f32]) {
        debug_assert!(z.len() == d.len() && a.len() == d.len());
        match self {
            // Branch-free: multiply by the 0/1 mask instead of `if`; the compiler vectorises this,
            // a branchy version was 1.5x slower in the measurement.
            Activation::Relu => d
                .iter_mut()
                .zip(a)
                .for_each(|(d, &a)| *d *= f32::from(u8::from(a > 0.0))),
            Activation::Tanh => d.iter_mut().zip(a).for_each(|(d, &a)| *d *= 1.0 - a * a),
            Activation::Swish => d.iter_mut().zip(z).for_each(|(d, &z)| {
                let s = sigmoid_fast(z);
                *d *= s * (1.0 + z * (1.0 - s));
            }),
            Activation::Identity => {}
        }
    }

    /// Forward pass for the MLP cache: writes `f(z)` into `a` and leaves in `z` what
    /// [`backward_kept`](Self::backward_kept) needs: for swish the sigmoid `s = σ(z)` (so the backward
    /// pass needs no second `exp`), for the others `z` is left as it is (and not read).
    pub(crate) fn forward_keep(self, z: &mut [f32], a: &mut [f32]) {
        match self {
            Activation::Swish => a.iter_mut().zip(z.iter_mut()).for_each(|(a, z)| {
                let s = sigmoid_fast(*z);
                *a = *z * s;
                *z = s;
            }),
            other => other.forward(z, a),
        }
    }

    /// Backward from what [`forward_keep`](Self::forward_keep) kept. For swish,
    /// `d/dz [z·s] = s + z·s·(1 − s) = s + a·(1 − s)`, which needs only `s` and `a`.
    pub(crate) fn backward_kept(self, kept: &[f32], a: &[f32], d: &mut [f32]) {
        match self {
            Activation::Swish => d
                .iter_mut()
                .zip(kept.iter().zip(a))
                .for_each(|(d, (&s, &a))| *d *= s + a * (1.0 - s)),
            other => other.backward(a, a, d),
        }
    }

    /// Whether [`backward`](Self::backward) reads the pre-activation `z` (only swish does); the
    /// others need only the output, so the cache can skip keeping `z` for them.
    pub fn needs_pre_activation(self) -> bool {
        matches!(self, Activation::Swish)
    }
}

/// The logistic function `1 / (1 + e^-z)`, written so that neither branch overflows.
pub fn sigmoid(z: f32) -> f32 {
    if z >= 0.0 {
        1.0 / (1.0 + (-z).exp())
    } else {
        let e = z.exp();
        e / (1.0 + e)
    }
}

/// Branch-free logistic function for the swish layers: `1 / (1 + e^-z)` with `z` clamped to
/// `±80` (so no subnormal or infinite intermediate) and [`exp_fast`]; relative error below 1e-6.
/// Why: libm's `expf` is a scalar call, and swish needs one per unit per row in the forward and
/// backward passes, which made the ensemble's train step exp-bound; this version vectorises.
#[inline]
pub fn sigmoid_fast(z: f32) -> f32 {
    1.0 / (1.0 + exp_fast(-z.clamp(-80.0, 80.0)))
}

/// `e^x` for `x` in `[-87, 88]` (clamped outside) in plain arithmetic, so loops over it vectorise:
/// Cephes' range reduction `x = n·ln 2 + r` (round-to-nearest by the 1.5·2²³ trick, which also
/// leaves `n` in the low mantissa bits), a degree-6 polynomial for `e^r`, and `2^n` built in the
/// exponent bits with integer operations only. Relative error below 3e-7.
#[inline]
#[allow(clippy::excessive_precision)] // Cephes' constants as published
pub fn exp_fast(x: f32) -> f32 {
    const ROUND: f32 = 12_582_912.0; // 1.5 * 2^23: adding it rounds to an integer
    const ROUND_BITS: u32 = 0x4B40_0000; // ROUND.to_bits(); (t.to_bits() - ROUND_BITS) = n
    let x = x.clamp(-87.0, 88.0);
    let t = x * std::f32::consts::LOG2_E + ROUND;
    let n = t - ROUND;
    // ln 2 split in two so that n * 0.693359375 is exact.
    let r = x - n * 0.693_359_4 - n * -2.121_944_4e-4;
    let mut p = 1.987_569_1e-4_f32;
    p = p * r + 1.398_2e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 0.5;
    let y = p * r * r + r + 1.0;
    let pow2n = f32::from_bits(t.to_bits().wrapping_sub(ROUND_BITS - 127) << 23);
    y * pow2n
}

/// Branch-free `tanh` (Cephes `tanhf` scheme) so that the tanh layers vectorise: an odd polynomial
/// for `|x| < 0.625`, `1 − 2/(e^{2|x|} + 1)` with the sign restored above, both computed and one
/// selected. Absolute error below 2e-7 (libm `tanhf` is a scalar call, 20 ns an element here).
#[inline]
#[allow(clippy::excessive_precision)] // Cephes' constants as published
pub fn tanh_fast(x: f32) -> f32 {
    let ax = x.abs().min(10.0); // tanh(10) rounds to 1 in f32
    let z = x * x;
    let small =
        ((((-5.704_988_7e-3 * z + 2.063_908_9e-2) * z - 5.373_971_6e-2) * z + 1.333_144_2e-1) * z
            - 3.333_328_2e-1)
            * z
            * x
            + x;
    let large = (1.0 - 2.0 / (exp_fast(2.0 * ax) + 1.0)).copysign(x);
    if ax < 0.625 {
        small
    } else {
        large
    }
}

/// `ln(1 + e^x)` without overflow for large `x` or loss of precision for very negative `x`.
pub fn softplus(x: f32) -> f32 {
    if x > 20.0 {
        x
    } else if x < -20.0 {
        x.exp()
    } else {
        x.exp().ln_1p()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn f64_act(act: Activation, z: f64) -> f64 {
        match act {
            Activation::Relu => z.max(0.0),
            Activation::Tanh => z.tanh(),
            Activation::Swish => z / (1.0 + (-z).exp()),
            Activation::Identity => z,
        }
    }

    /// Each backward against a central difference of the f64 function; points avoid ReLU's kink.
    #[test]
    fn backward_matches_central_difference() {
        let z: Vec<f32> = vec![-3.1, -1.2, -0.4, 0.3, 0.9, 2.5, 7.0];
        for act in [
            Activation::Relu,
            Activation::Tanh,
            Activation::Swish,
            Activation::Identity,
        ] {
            let mut a = vec![0.0; z.len()];
            act.forward(&z, &mut a);
            let mut d = vec![1.0; z.len()];
            act.backward(&z, &a, &mut d);
            for (i, &zi) in z.iter().enumerate() {
                let h = 1e-6;
                let zi = f64::from(zi);
                let fd = (f64_act(act, zi + h) - f64_act(act, zi - h)) / (2.0 * h);
                assert!(
                    (f64::from(d[i]) - fd).abs() < 1e-5,
                    "{act:?} at {zi}: {} vs {fd}",
                    d[i]
                );
                assert!((f64::from(a[i]) - f64_act(act, zi)).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn relu_backward_zero_at_and_below_zero() {
        let z = [-1.0, 0.0, 1.0];
        let mut a = [0.0; 3];
        Activation::Relu.forward(&z, &mut a);
        let mut d = [5.0; 3];
        Activation::Relu.backward(&z, &a, &mut d);
        assert_eq!(d, [0.0, 0.0, 5.0]);
    }

    #[test]
    fn fast_exp_and_sigmoid_are_accurate() {
        let mut worst = 0.0f64;
        for i in -86_990..=87_990 {
            let x = i as f32 * 1e-3;
            let want = f64::from(x).exp();
            let rel = ((f64::from(exp_fast(x)) - want) / want).abs();
            worst = worst.max(rel);
        }
        assert!(worst < 3e-7, "exp_fast worst relative error {worst}");
        for i in -20_000..=20_000 {
            let z = i as f32 * 1e-3;
            let want = 1.0 / (1.0 + (-f64::from(z)).exp());
            let rel = ((f64::from(sigmoid_fast(z)) - want) / want).abs();
            assert!(rel < 1e-6, "sigmoid_fast({z}) rel error {rel}");
        }
        for i in -12_000..=12_000 {
            let x = i as f32 * 1e-3;
            let err = (f64::from(tanh_fast(x)) - f64::from(x).tanh()).abs();
            assert!(err < 2e-7, "tanh_fast({x}) abs error {err}");
        }
        assert_eq!(tanh_fast(1e-30), 1e-30);
        assert_eq!(tanh_fast(-50.0), -1.0);
        assert_eq!(sigmoid_fast(1e4), 1.0);
        let tiny = sigmoid_fast(-1e4);
        assert!(tiny > 0.0 && tiny.is_normal(), "no subnormal: {tiny}");
    }

    #[test]
    fn sigmoid_and_softplus_are_stable() {
        assert_eq!(sigmoid(-200.0), 0.0);
        assert_eq!(sigmoid(200.0), 1.0);
        assert_eq!(softplus(100.0), 100.0);
        assert!((softplus(0.0) - std::f32::consts::LN_2).abs() < 1e-7);
        assert!(softplus(-50.0) > 0.0);
    }
}
