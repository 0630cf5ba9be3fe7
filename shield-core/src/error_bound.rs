//! Worst-case error of the int8 path against the f32 networks it was quantized from.
//!
//! Used by the tests of both the runtime (`shield-core/tests/quantization_error.rs`) and the
//! quantizer (`host-trainer/tests/quantize.rs`), so the derivation lives in one place.
//!
//! # The per-layer bound
//! Per int8 layer, with f32 weights `W`, bias `b`, the f32 reference input `x`, the int8 input
//! dequantized `x̂ = s_in·(q − z_in)` and a bound `e_j ≥ |x_j − x̂_j|` on the input error, the
//! dequantized output `ŷ_c` (requantizing layers `s_out·(q_out − z_out)`, the last layer of a head
//! or policy `acc·s_in·s_w,c`) satisfies `|ŷ_c − y_c| ≤ E_c` with `y_c = act(W_c·x + b_c)`:
//!
//! ```text
//! E_c = Σ_j |W_cj|·e_j               input error (ReLU and clamp are 1-Lipschitz)
//!     + (s_w,c / 2)·Σ_j |x̂_j|        weight rounding, |W − Ŵ| ≤ s_w/2 per channel
//!     + s_in·s_w,c / 2               bias rounding
//!     + s_out                        double rounding ≤ 1 output LSB (requantizing layers)
//!     + 2⁻³⁰·A_c                     multiplier rounding, q ≥ 2³⁰, A_c ≥ |accumulator| (real)
//!     + dist(y_c, [lo, hi])          saturation outside the int8 range (0 with calibrated inputs)
//!     + (n + 4)·2⁻²⁴·A'_c            the f32 reference's own rounding (γ_n of an n-term dot
//!                                    product, plus bias, activation and scale products)
//! ```
//! with `A_c = Σ_j (|W_cj| + s_w,c)·|x̂_j| + |b_c| + s_in·s_w,c` and `A'_c` the same sum over
//! `|x̂_j| + e_j` (a bound on the f32 input's magnitude). It starts from `e_j = |x_j − x̂_j|` at
//! the network input (input rounding ≤ s_in/2).
//!
//! # The certificate bound
//! With `E_μ,r` and `E_l,r` the bounds of the two heads' outputs and `σ̂_r` the int8 σ:
//! `|Z_int8 − Z_f32| ≤ max_r (E_μ,r + |Φ⁻¹(β)|·min(σ̂_r·e^{E_l,r}, e^{log σ_max})·E_l,r) + 10⁻⁴·(1 + |Z|)`
//! (the soft clamp is 1-Lipschitz and caps σ at `e^{log σ_max}`; `|eᵃ − eᵇ| ≤ e^{max(a,b)}·|a − b|`;
//! the max over rows is 1-Lipschitz; the last term covers the f32 rounding of the reference
//! certificate itself).

use crate::bundle::Header;
use crate::certificate::soft_clamp;

/// Output quantization of a requantizing layer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OutputQuant {
    /// Output scale `s_out`.
    pub scale: f32,
    /// Output zero point `z_out`.
    pub zero: i32,
}

/// One output channel of an int8 layer, described by its f32 original and its quantization.
#[derive(Clone, Copy, Debug)]
pub struct Channel<'a> {
    /// The f32 weight row `W_c` (length `n_in`).
    pub w: &'a [f32],
    /// The f32 bias `b_c`.
    pub b: f32,
    /// The channel's weight scale `s_w,c`.
    pub w_scale: f32,
    /// The layer's input scale `s_in`.
    pub in_scale: f32,
    /// `Some` for a requantizing layer, `None` for a float-output last layer.
    pub output: Option<OutputQuant>,
    /// Whether the layer applies ReLU (its int8 range then starts at 0).
    pub relu: bool,
}

/// `E_c` of the module docs: the bound on `|ŷ_c − y_c|` given the dequantized input `x_hat`, its
/// error bound `e_in` (same length as `w`) and the f32 reference output `y`.
pub fn channel(c: &Channel<'_>, x_hat: &[f64], e_in: &[f64], y: f64) -> f64 {
    let sw = f64::from(c.w_scale);
    let s_in = f64::from(c.in_scale);
    let (mut prop, mut sum_abs, mut a_c, mut a_ref) = (0.0, 0.0, 0.0, 0.0);
    for ((&w, &x), &e) in c.w.iter().zip(x_hat).zip(e_in) {
        let w = f64::from(w.abs());
        prop += w * e;
        sum_abs += x.abs();
        a_c += (w + sw) * x.abs();
        a_ref += (w + sw) * (x.abs() + e);
    }
    let tail = f64::from(c.b.abs()) + s_in * sw;
    a_c += tail;
    a_ref += tail;
    let (lsb, sat) = match c.output {
        Some(o) => {
            let s_out = f64::from(o.scale);
            let hi = s_out * (127.0 - f64::from(o.zero));
            let lo = if c.relu {
                0.0
            } else {
                s_out * (-128.0 - f64::from(o.zero))
            };
            (s_out, (y - hi).max(0.0) + (lo - y).max(0.0))
        }
        None => (0.0, 0.0),
    };
    let n = c.w.len() as f64;
    prop + 0.5 * sw * sum_abs
        + 0.5 * s_in * sw
        + lsb
        + pow2(-30) * a_c
        + sat
        + (n + 4.0) * pow2(-24) * a_ref
}

/// The certificate bound of the module docs: `mu_err[r]` and `log_sigma_err[r]` bound the two
/// heads' outputs per row, `log_sigma_q` is the int8 path's (unclamped) log σ head output and
/// `z_f32` the reference certificate.
pub fn z_beta(
    h: &Header,
    mu_err: &[f64],
    log_sigma_err: &[f64],
    log_sigma_q: &[f32],
    z_f32: f32,
) -> f64 {
    let sigma_cap = libm::exp(f64::from(h.log_std_max));
    let mut bound = 0.0f64;
    for ((&em, &el), &lq) in mu_err.iter().zip(log_sigma_err).zip(log_sigma_q) {
        let l = soft_clamp(lq, h.log_std_min, h.log_std_max);
        let sigma = libm::exp(f64::from(l));
        let e_sigma = (sigma * libm::exp(el)).min(sigma_cap) * el;
        bound = bound.max(em + f64::from(h.phi_inv_beta.abs()) * e_sigma);
    }
    bound + 1e-4 * (1.0 + f64::from(z_f32.abs()))
}

/// `2^e` exactly, without `powi` (not in `core`).
fn pow2(e: i32) -> f64 {
    libm::ldexp(1.0, e)
}

#[cfg(test)]
mod tests {
    use super::*;

    // Dyadic scales, so every term is exact in f64 and the comparisons can be exact too.
    const S: f32 = 1.0 / 128.0;

    #[test]
    fn a_float_layer_with_exact_inputs_has_only_rounding_terms() {
        // One weight 0.5 quantized with s_w = 2⁻⁷, input exactly 2 (no input error).
        let c = Channel {
            w: &[0.5],
            b: 0.0,
            w_scale: S,
            in_scale: 0.125,
            output: None,
            relu: false,
        };
        let (sw, s_in) = (f64::from(S), 0.125);
        let a_c = (0.5 + sw) * 2.0 + s_in * sw;
        let want = 0.5 * sw * 2.0 + 0.5 * s_in * sw + a_c * (pow2(-30) + 5.0 * pow2(-24));
        assert_eq!(channel(&c, &[2.0], &[0.0], 1.0), want);
    }

    #[test]
    fn input_error_propagates_through_the_weight_magnitudes() {
        let c = Channel {
            w: &[0.5, -2.0],
            b: 0.25,
            w_scale: S,
            in_scale: 0.125,
            output: None,
            relu: false,
        };
        let exact = channel(&c, &[1.0, 1.0], &[0.0, 0.0], 0.0);
        let noisy = channel(&c, &[1.0, 1.0], &[0.25, 0.5], 0.0);
        // Σ|W|·e = 0.125 + 1, plus the reference-rounding term's share of the input error.
        let extra_ref =
            6.0 * pow2(-24) * ((0.5 + f64::from(S)) * 0.25 + (2.0 + f64::from(S)) * 0.5);
        assert_eq!(noisy - exact, 1.125 + extra_ref);
    }

    #[test]
    fn saturation_counts_the_distance_outside_the_int8_range() {
        let c = Channel {
            w: &[1.0],
            b: 0.0,
            w_scale: S,
            in_scale: 0.125,
            output: Some(OutputQuant {
                scale: S,
                zero: -128,
            }),
            relu: true,
        };
        // Range [0, 255·2⁻⁷ = 1.9921875]; y = 2.5 is 0.5078125 above it, y = −1 is 1 below.
        let inside = channel(&c, &[1.0], &[0.0], 1.0);
        assert_eq!(channel(&c, &[1.0], &[0.0], 2.5) - inside, 0.5078125);
        assert_eq!(channel(&c, &[1.0], &[0.0], -1.0) - inside, 1.0);
    }
}
