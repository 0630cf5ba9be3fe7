//! The int8 quantizer core (TensorFlow Lite Micro / CMSIS-NN scheme; `host-trainer/README-export.md`):
//!
//! - weights int8, symmetric (zero point 0), one scale per output channel `s_w,c = max|W_c|/127`
//!   (raised on near-dead channels, see [`MIN_MULTIPLIER`]);
//! - activations int8, one scale and zero point per tensor covering an f32 range
//!   ([`TensorQuant::covering`]);
//! - bias i32 in units of `s_in·s_w,c`;
//! - requantizing layers: per channel `(q, shift) = quantize_multiplier(s_in·s_w,c / s_out)` (f64,
//!   shield-core's own function, so host and device share one definition);
//! - dequantizing (final) layers: `scale[c] = s_in·s_w,c` in f32.
//!
//! The activation ranges are the caller's: host-trainer takes them from a plant sample or a run's
//! buffers, shield-core's tests from random inputs.

use std::fmt;

use shield_core::quantize_multiplier;

use crate::owned::{OwnedLayer, OwnedNet, OwnedOut, OwnedTensors};

/// Activation ranges are the sample's `[min(lo, 0), max(hi, 0)]` times this factor: states the
/// sample did not visit (e.g. an aggressive controller pushing past the constraint) saturate
/// less, at the cost of 20 % resolution.
pub const HEADROOM: f32 = 1.25;
/// Smallest activation range kept (a tensor constant on the sample gets this span, so its scale
/// stays positive and its multipliers representable).
pub const MIN_SPAN: f32 = 1e-3;
/// Smallest requantization multiplier `s_in·s_w,c / s_out` a channel gets (`2⁻³¹`; below `2⁻³²`
/// `quantize_multiplier` returns 0 and the channel would output a constant, ignoring its bias).
/// Channels under it have their weight scale raised (reported in [`LayerMeta::floored`]).
pub const MIN_MULTIPLIER: f64 = 1.0 / 2_147_483_648.0;

/// Scale and zero point of one int8 tensor: `x ≈ scale·(q − zero)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TensorQuant {
    /// Real value of one step.
    pub scale: f32,
    /// Integer that represents 0.0 exactly.
    pub zero: i8,
}

impl TensorQuant {
    /// Asymmetric parameters for `[lo, hi]`: 0 is included, the span widened by [`HEADROOM`] and
    /// at least [`MIN_SPAN`], 256 levels from -128 to 127.
    pub fn covering(lo: f32, hi: f32) -> TensorQuant {
        let lo = lo.min(0.0) * HEADROOM;
        let hi = hi.max(0.0) * HEADROOM;
        let span = (hi - lo).max(MIN_SPAN);
        let scale = span / 255.0;
        // lo <= 0, so -lo/scale is in [0, 255] and the zero point in [-128, 127].
        let zero = (-128.0 - f64::from(lo) / f64::from(scale))
            .round()
            .clamp(-128.0, 127.0) as i8;
        TensorQuant { scale, zero }
    }
}

/// One f32 layer to quantize: weights row-major `[n_out][n_in]`, bias, ReLU.
#[derive(Clone, Copy, Debug)]
pub struct F32Weights<'a> {
    /// Inputs.
    pub n_in: usize,
    /// Outputs.
    pub n_out: usize,
    /// ReLU after the layer.
    pub relu: bool,
    /// Weights.
    pub w: &'a [f32],
    /// Bias.
    pub b: &'a [f32],
}

/// The real-valued parameters behind one int8 layer (for error bounds and reports).
#[derive(Clone, Debug, PartialEq)]
pub struct LayerMeta {
    /// Input tensor.
    pub input: TensorQuant,
    /// Weight scale per output channel.
    pub w_scales: Vec<f32>,
    /// Channels whose weight scale was raised above `max|W_c|/127` (see [`MIN_MULTIPLIER`]):
    /// near-dead channels whose weights are far below the layer's output resolution.
    pub floored: Vec<usize>,
    /// Output tensor (`None`: the layer dequantizes to f32).
    pub output: Option<TensorQuant>,
    /// f32 output range `[lo, hi]` the layer was quantized for (before [`HEADROOM`]).
    pub range: (f32, f32),
}

/// Why a layer could not be quantized.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LayerError {
    /// `s_in·s_w,c / s_out >= 2³⁰`: not representable as `(q, shift)` with `shift <= 30`.
    MultiplierOverflow {
        /// Output channel.
        channel: usize,
        /// The real multiplier.
        multiplier: f64,
    },
    /// `s_in·s_w,c` is zero or not finite in f32 (dequantizing layer).
    DequantScale {
        /// Output channel.
        channel: usize,
    },
}

impl fmt::Display for LayerError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LayerError::MultiplierOverflow {
                channel,
                multiplier,
            } => write!(
                f,
                "channel {channel}: multiplier {multiplier:e} >= 2^30 is not representable"
            ),
            LayerError::DequantScale { channel } => write!(
                f,
                "channel {channel}: dequantization scale s_in*s_w is zero or not finite in f32"
            ),
        }
    }
}

impl std::error::Error for LayerError {}

/// Quantize one layer (of [`quantize_network`]) whose input tensor is `input`; `output`: the int8 output tensor of a
/// requantizing layer, `None` for a layer that dequantizes to f32.
///
/// `s_w,c = max|W_c|/127`, raised where needed so that (a) the requantization multiplier is at
/// least [`MIN_MULTIPLIER`] (`output` given) and (b) the bias fits the accumulator bound
/// `n·127·255 + |bias| < 2³¹`. Both only bite on channels whose weights are negligible next to the
/// output resolution; raising the scale costs at most `s_w/2` per weight, which is then below
/// `MIN_MULTIPLIER·s_out/s_in`, i.e. far under one output LSB per input LSB.
///
/// # Errors
/// [`LayerError`]: a multiplier or dequantization scale that is not representable.
fn quantize_layer(
    l: &F32Weights<'_>,
    input: TensorQuant,
    output: Option<TensorQuant>,
    range: (f32, f32),
) -> Result<(OwnedLayer, LayerMeta), LayerError> {
    let mut w = Vec::with_capacity(l.n_in * l.n_out);
    let mut b = Vec::with_capacity(4 * l.n_out);
    let mut scales = Vec::with_capacity(l.n_out);
    let mut floored = Vec::new();
    // Largest |bias| the parser accepts for this width: n·127·255 + |bias| < 2³¹.
    let limit = ((1i64 << 31) - 1 - (l.n_in as i64) * 127 * 255) as f64;
    let s_in = f64::from(input.scale);
    // Slack so that rounding the raised scale to f32 never lands below the floor.
    let up = 1.0 + 1e-6;
    for (c, (row, &bc)) in l.w.chunks_exact(l.n_in.max(1)).zip(l.b).enumerate() {
        let max_abs = row.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        // An all-zero row is exact at any scale; 1.0 keeps the multiplier ordinary.
        let natural = if max_abs > 0.0 { max_abs / 127.0 } else { 1.0 };
        let floor_m = output.map_or(0.0, |o| MIN_MULTIPLIER * f64::from(o.scale) / s_in);
        let floor_b = f64::from(bc.abs()) / (s_in * limit);
        let floor = floor_m.max(floor_b) * up;
        let sw = if f64::from(natural) < floor {
            floored.push(c);
            floor as f32
        } else {
            natural
        };
        scales.push(sw);
        let sw64 = f64::from(sw);
        w.extend(row.iter().map(|&v| {
            let q = (f64::from(v) / sw64).round().clamp(-127.0, 127.0);
            (q as i8) as u8
        }));
        // |bc| / (s_in·sw) <= limit / up by the floor, so this fits the accumulator bound.
        let bq = (f64::from(bc) / (s_in * sw64)).round();
        b.extend((bq as i32).to_le_bytes());
    }
    let out = match output {
        None => OwnedOut::Dequant {
            scale: dequant_scales(input, &scales)?,
        },
        Some(o) => {
            let (q, shift) = multipliers(input, &scales, o)?;
            OwnedOut::Requant {
                q,
                shift,
                out_zero: o.zero,
            }
        }
    };
    let layer = OwnedLayer {
        n_in: l.n_in as u16,
        n_out: l.n_out as u16,
        relu: l.relu,
        t: OwnedTensors::I8 {
            w,
            b,
            in_zero: input.zero,
            out,
        },
    };
    let meta = LayerMeta {
        input,
        w_scales: scales,
        floored,
        output,
        range,
    };
    Ok((layer, meta))
}

/// Per-channel `s_in·s_w,c` (f32 LE bytes) of a dequantizing layer.
fn dequant_scales(input: TensorQuant, w_scales: &[f32]) -> Result<Vec<u8>, LayerError> {
    let mut scale = Vec::with_capacity(4 * w_scales.len());
    for (c, sw) in w_scales.iter().enumerate() {
        let s = input.scale * sw;
        if !(s.is_finite() && s > 0.0) {
            return Err(LayerError::DequantScale { channel: c });
        }
        scale.extend(s.to_le_bytes());
    }
    Ok(scale)
}

/// Per-channel `(q, shift)` of `s_in·s_w,c / s_out` as bundle bytes.
fn multipliers(
    input: TensorQuant,
    w_scales: &[f32],
    out: TensorQuant,
) -> Result<(Vec<u8>, Vec<u8>), LayerError> {
    let mut q = Vec::with_capacity(4 * w_scales.len());
    let mut shift = Vec::with_capacity(w_scales.len());
    for (c, &sw) in w_scales.iter().enumerate() {
        let m = f64::from(input.scale) * f64::from(sw) / f64::from(out.scale);
        if m >= f64::from(1u32 << 30) {
            return Err(LayerError::MultiplierOverflow {
                channel: c,
                multiplier: m,
            });
        }
        // m >= MIN_MULTIPLIER (the weight-scale floor), so q > 0 and shift >= -30.
        let (qm, s) = quantize_multiplier(m);
        q.extend(qm.to_le_bytes());
        shift.push(s as u8);
    }
    Ok((q, shift))
}

/// A quantized network and how it was made.
#[derive(Clone, Debug, PartialEq)]
pub struct QuantizedNet {
    /// The int8 network.
    pub net: OwnedNet,
    /// Per layer, input first.
    pub meta: Vec<LayerMeta>,
    /// Output tensor of the last requantizing layer (the trunk's feeds the heads); the input
    /// tensor when no layer requantizes.
    pub out: TensorQuant,
}

/// A layer of [`quantize_network`] that could not be quantized.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NetError {
    /// Layer (0-based).
    pub layer: usize,
    /// Why.
    pub error: LayerError,
}

/// Quantize a network whose input tensor is `input`, layer `i`'s f32 output taking values in
/// `ranges[i]` (`[lo, hi]`): every layer requantizes to [`TensorQuant::covering`] its range (from
/// 0 for a ReLU layer), except the last when `dequant_last` (heads and policies), which
/// dequantizes to f32.
///
/// # Errors
/// [`NetError`]: the first layer whose multiplier or dequantization scale is not representable
/// (see [`LayerError`]).
pub fn quantize_network(
    layers: &[F32Weights<'_>],
    input: TensorQuant,
    ranges: &[(f32, f32)],
    dequant_last: bool,
) -> Result<QuantizedNet, NetError> {
    let count = layers.len();
    let mut cur = input;
    let mut owned = Vec::with_capacity(count);
    let mut meta = Vec::with_capacity(count);
    for (li, (l, &(lo, hi))) in layers.iter().zip(ranges).enumerate() {
        let last = li + 1 == count;
        let output = (!(last && dequant_last))
            .then(|| TensorQuant::covering(if l.relu { 0.0 } else { lo }, hi));
        let (layer, m) = quantize_layer(l, cur, output, (lo, hi))
            .map_err(|error| NetError { layer: li, error })?;
        owned.push(layer);
        meta.push(m);
        cur = output.unwrap_or(cur);
    }
    Ok(QuantizedNet {
        net: OwnedNet {
            input_scale: input.scale,
            input_zero: input.zero,
            layers: owned,
        },
        meta,
        out: cur,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn covering_includes_zero_and_widens_by_the_headroom() {
        let t = TensorQuant::covering(0.5, 2.0);
        assert_eq!(t.zero, -128);
        assert_eq!(t.scale, 2.0 * HEADROOM / 255.0);
        let t = TensorQuant::covering(-1.0, 1.0);
        assert_eq!(t.zero, -1); // −128 + 127.5 = −0.5 rounds away from zero
        let c = TensorQuant::covering(0.0, 0.0);
        assert_eq!(c.scale, MIN_SPAN / 255.0);
    }

    #[test]
    fn a_layer_quantizes_per_channel_and_floors_dead_channels() {
        let w = [1.27f32, -0.635, 1e-12, 0.0];
        let b = [0.1f32, 0.0];
        let l = F32Weights {
            n_in: 2,
            n_out: 2,
            relu: true,
            w: &w,
            b: &b,
        };
        let input = TensorQuant::covering(0.0, 1.0);
        let out = TensorQuant::covering(0.0, 10.0);
        let (layer, meta) = quantize_layer(&l, input, Some(out), (0.0, 8.0)).unwrap();
        let OwnedTensors::I8 { w: qw, out: o, .. } = &layer.t else {
            panic!("int8 layer expected")
        };
        assert_eq!(qw[..2], [127u8, (-64i8) as u8]);
        assert_eq!(meta.w_scales[0], 1.27 / 127.0);
        assert_eq!(
            meta.floored,
            vec![1],
            "channel 1's natural multiplier is below 2^-31"
        );
        assert!(matches!(o, OwnedOut::Requant { .. }));
        // Dequantizing: scale = s_in·s_w per channel; a zero input scale is refused.
        let zero_in = TensorQuant {
            scale: 0.0,
            zero: 0,
        };
        assert_eq!(
            quantize_layer(&l, zero_in, None, (0.0, 8.0)).unwrap_err(),
            LayerError::DequantScale { channel: 0 }
        );
        // A multiplier >= 2^30 is refused, naming the channel.
        let tiny_out = TensorQuant {
            scale: 1e-30,
            zero: 0,
        };
        assert!(matches!(
            quantize_layer(&l, input, Some(tiny_out), (0.0, 8.0)).unwrap_err(),
            LayerError::MultiplierOverflow { channel: 0, .. }
        ));
    }
}
