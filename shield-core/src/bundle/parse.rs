//! `Bundle::parse`: framing, CRC, postcard decode, then every semantic check, once.
//!
//! After this succeeds the evaluators may index tensors without checks failing: all byte counts,
//! shapes, ranges and the accumulator bound were proven here.

use super::{
    faults::{Answer, FaultPolicy, TABLE_ENTRY_LEN},
    predictor::{predictor_len, Predictor, MAX_PREDICT_KNOTS, MAX_PREDICT_OBS},
    rule::LineSearchRule,
    Bundle, BundleParts, Header, I8Output, Network, Precision, Tensors, CRC_LEN, FORMAT_V1,
    FORMAT_V2, FORMAT_VERSION, MAGIC, MAX_ACT, MAX_LAYERS, MAX_OBS, MAX_ROWS, MAX_WIDTH,
    PREAMBLE_LEN,
};
use crate::crc::crc32;
use crate::error::{BundleError as E, Field, NetId, Tensor};

/// Total length (preamble + body + CRC) that the preamble of `bytes` declares.
///
/// Use it to cut a bundle out of a larger flash region before [`Bundle::parse`], which insists on
/// the exact slice.
///
/// # Errors
/// [`E::TooShort`], [`E::BadMagic`], [`E::UnsupportedVersion`].
pub fn bundle_len(bytes: &[u8]) -> Result<usize, E> {
    let (magic, version, body_len) = match (bytes.get(0..4), bytes.get(4..6), bytes.get(6..10)) {
        (Some(m), Some(v), Some(l)) if bytes.len() >= PREAMBLE_LEN + CRC_LEN => (m, v, l),
        _ => {
            return Err(E::TooShort {
                len: sat_u32(bytes.len()),
            })
        }
    };
    if magic != MAGIC {
        return Err(E::BadMagic);
    }
    let version = u16::from_le_bytes([v_at(version, 0), v_at(version, 1)]);
    if !(FORMAT_V1..=FORMAT_VERSION).contains(&version) {
        return Err(E::UnsupportedVersion { found: version });
    }
    let body_len = u32::from_le_bytes([
        v_at(body_len, 0),
        v_at(body_len, 1),
        v_at(body_len, 2),
        v_at(body_len, 3),
    ]);
    // usize is at least 32 bits on every target we build; saturate rather than wrap on 16-bit.
    Ok((body_len as usize).saturating_add(PREAMBLE_LEN + CRC_LEN))
}

fn v_at(b: &[u8], i: usize) -> u8 {
    b.get(i).copied().unwrap_or(0)
}

fn sat_u32(n: usize) -> u32 {
    u32::try_from(n).unwrap_or(u32::MAX)
}

impl<'a> Bundle<'a> {
    /// Parse and validate a bundle borrowed from `bytes` (typically flash). Weight tensors stay
    /// in `bytes`; only the header and small layer descriptors are copied.
    ///
    /// # Errors
    /// One [`crate::BundleError`] variant per failed check, in this order: framing (size, magic,
    /// version, length, CRC), decode, header, then each network (trunk, μ head, log-σ head,
    /// shield, main) layer by layer.
    #[inline(never)]
    pub fn parse(bytes: &'a [u8]) -> Result<Bundle<'a>, E> {
        let total = bundle_len(bytes)?;
        if total > bytes.len() {
            return Err(E::Truncated {
                declared: sat_u32(total),
                available: sat_u32(bytes.len()),
            });
        }
        if total < bytes.len() {
            return Err(E::TrailingBytes {
                extra: sat_u32(bytes.len() - total),
            });
        }
        let (content, crc_bytes) = bytes
            .split_at_checked(total - CRC_LEN)
            .ok_or(E::TooShort { len: 0 })?;
        let stored = u32::from_le_bytes([
            v_at(crc_bytes, 0),
            v_at(crc_bytes, 1),
            v_at(crc_bytes, 2),
            v_at(crc_bytes, 3),
        ]);
        let computed = crc32(content);
        if stored != computed {
            return Err(E::CrcMismatch { stored, computed });
        }
        let body = content.get(PREAMBLE_LEN..).ok_or(E::TooShort { len: 0 })?;
        let version = match content.get(4..6) {
            Some([lo, hi]) => u16::from_le_bytes([*lo, *hi]),
            _ => FORMAT_V1,
        };
        // Checked by reference, moved once: each move of the ~1.8 kB parts is a stack copy on
        // the device, and boot runs this nested in its callers' frames.
        let mut decoded: Result<(BundleParts<'a>, &[u8]), postcard::Error> =
            postcard::take_from_bytes(body);
        // v2 / v3: what follows the v1 body, set in place (a closure taking the parts by value
        // would add a copy of them to this frame). `rule_byte` is v3's, checked after the parts.
        let mut rule_byte = None;
        if version != FORMAT_V1 {
            if let Err(e) = decode_tail(&mut decoded, version == FORMAT_V2, &mut rule_byte) {
                decoded = Err(e);
            }
        }
        let checked = match &decoded {
            Err(_) => Ok(()),
            Ok((_, rest)) if !rest.is_empty() => Err(E::UnusedBody {
                extra: sat_u32(rest.len()),
            }),
            Ok((parts, _)) => validate(parts).and_then(|()| check_rule(rule_byte)),
        };
        match (decoded, checked) {
            (Err(e), _) => Err(E::Decode { kind: e.into() }),
            (Ok(_), Err(e)) => Err(e),
            (Ok((mut parts, _)), Ok(())) => {
                if let Some(rule) = rule_byte.and_then(LineSearchRule::from_byte) {
                    parts.line_search = rule;
                }
                Ok(Bundle { parts, crc: stored })
            }
        }
    }
}

/// Decode what follows the v1 body: v2 a [`FaultPolicy`]; v3 an `Option<FaultPolicy>` and the
/// rule byte (into `rule_byte`, validated later by [`check_rule`]). A policy whose answer is
/// `Predict` is followed by its predictor (`docs/bundle-v2.md`, section 2), in v2 and v3 alike.
/// Advances the decoded rest.
fn decode_tail<'a>(
    decoded: &mut Result<(BundleParts<'a>, &'a [u8]), postcard::Error>,
    v2: bool,
    rule_byte: &mut Option<u8>,
) -> Result<(), postcard::Error> {
    let Ok((parts, rest)) = decoded else {
        return Ok(());
    };
    if v2 {
        let (mut policy, left) = postcard::take_from_bytes::<FaultPolicy<'a>>(rest)?;
        *rest = attach_predictor(&mut policy, left)?;
        parts.faults = Some(policy);
    } else {
        let (mut policy, left) = postcard::take_from_bytes::<Option<FaultPolicy<'a>>>(rest)?;
        let left = match policy.as_mut() {
            Some(p) => attach_predictor(p, left)?,
            None => left,
        };
        let (rule, left) = postcard::take_from_bytes::<u8>(left)?;
        parts.faults = policy;
        *rule_byte = Some(rule);
        *rest = left;
    }
    Ok(())
}

/// The predictor at the start of `rest` into `policy` when its answer is `Predict`; the rest
/// after it (all of `rest` for other answers, which carry none).
fn attach_predictor<'a>(
    policy: &mut FaultPolicy<'a>,
    rest: &'a [u8],
) -> Result<&'a [u8], postcard::Error> {
    if !matches!(policy.answer, Answer::Predict { .. }) {
        return Ok(rest);
    }
    let (predictor, left) = postcard::take_from_bytes::<Predictor<'a>>(rest)?;
    policy.predictor = Some(predictor);
    Ok(left)
}

/// v3's rule byte names a rule this build knows other than the scan (which v1 and v2 carry), so
/// that every bundle has one version. `None` (v1, v2): nothing to check.
fn check_rule(rule_byte: Option<u8>) -> Result<(), E> {
    match rule_byte {
        Some(found) if LineSearchRule::from_byte(found).is_none() => {
            Err(E::LineSearchRule { found })
        }
        _ => Ok(()),
    }
}

/// Every semantic check on decoded parts (also used by the writer).
pub(crate) fn validate(p: &BundleParts<'_>) -> Result<(), E> {
    let h = &p.header;
    validate_header(h)?;
    let prec = h.precision;
    let obs = usize::from(h.obs_dim);
    let act = usize::from(h.act_dim);
    let rows = usize::from(h.rows);
    let trunk = &p.drc.trunk;
    let io = validate_network(trunk, NetId::Trunk, prec, obs + act, None, false, None)?;
    for (net, id) in [
        (&p.drc.mu, NetId::MuHead),
        (&p.drc.log_sigma, NetId::LogSigmaHead),
    ] {
        validate_network(net, id, prec, io.width, Some(rows), true, Some(io.zero))?;
    }
    validate_network(&p.shield, NetId::Shield, prec, obs, Some(act), true, None)?;
    if let Some(main) = &p.main {
        validate_network(main, NetId::Main, prec, obs, Some(act), true, None)?;
    }
    match &p.faults {
        Some(f) => validate_faults(f, h),
        None => Ok(()),
    }
}

/// Format v2's fault policy: a table entry per observation component (finite, `low ≤ high`,
/// `max_step ≥ 0`) and a safe action of `act_dim` finite values inside the action bounds.
fn validate_faults(f: &FaultPolicy<'_>, h: &Header) -> Result<(), E> {
    let obs = usize::from(h.obs_dim);
    if f.table.len() != TABLE_ENTRY_LEN * obs {
        return Err(E::FaultTableLength {
            expected: sat_u32(TABLE_ENTRY_LEN * obs),
            found: sat_u32(f.table.len()),
        });
    }
    for i in 0..obs {
        let (low, high, step) = f.entry(i);
        let component = i as u8; // i < obs_dim <= MAX_OBS <= 255 (const-asserted)
        if !(low.is_finite() && high.is_finite() && step.is_finite()) {
            return Err(E::FaultTableNonFinite { component });
        }
        if low > high {
            return Err(E::FaultTableOrder { component });
        }
        if step < 0.0 {
            return Err(E::FaultTableStep { component });
        }
    }
    let act = usize::from(h.act_dim);
    if f.safe_action.len() != act {
        return Err(E::SafeActionLength {
            expected: sat_u32(act),
            found: sat_u32(f.safe_action.len()),
        });
    }
    let outside = f
        .safe_action
        .iter()
        .zip(h.act_low.iter().zip(h.act_high.iter()))
        .position(|(a, (lo, hi))| !(*a >= *lo && *a <= *hi));
    if let Some(index) = outside {
        return Err(E::SafeActionOutOfBounds {
            index: sat_u32(index),
        });
    }
    validate_predictor(f, h)
}

/// The predictor: there exactly with the answer `Predict`, for at most [`MAX_PREDICT_OBS`]
/// components, 0 or 2..=[`MAX_PREDICT_KNOTS`] knots, `obs_dim·(obs_dim + inputs + 2)` finite f32
/// with a tolerance ≥ 0.
fn validate_predictor(f: &FaultPolicy<'_>, h: &Header) -> Result<(), E> {
    let p = match (f.answer, f.predictor) {
        (Answer::Predict { .. }, Some(p)) => p,
        (Answer::Predict { .. }, None) => return Err(E::PredictorMissing),
        (_, Some(_)) => return Err(E::PredictorUnused),
        (_, None) => return Ok(()),
    };
    let (obs, act) = (usize::from(h.obs_dim), usize::from(h.act_dim));
    if obs > MAX_PREDICT_OBS {
        return Err(E::PredictorTooLarge {
            obs_dim: sat_u32(obs),
            max: sat_u32(MAX_PREDICT_OBS),
        });
    }
    if p.knots == 1 || p.knots > MAX_PREDICT_KNOTS {
        return Err(E::PredictorKnots { knots: p.knots });
    }
    let len = predictor_len(obs, act, p.knots);
    if p.model.len() != 4 * len {
        return Err(E::PredictorLength {
            expected: sat_u32(4 * len),
            found: sat_u32(p.model.len()),
        });
    }
    if let Some(k) = (0..len).find(|&k| !p.coefficient(k).is_finite()) {
        return Err(E::PredictorNonFinite { index: sat_u32(k) });
    }
    match (0..obs).find(|&i| p.tolerance(i, obs, act) < 0.0) {
        Some(i) => Err(E::PredictorTolerance {
            component: i as u8, // i < obs_dim <= MAX_PREDICT_OBS
        }),
        None => Ok(()),
    }
}

fn validate_header(h: &Header) -> Result<(), E> {
    for (field, value, max) in [
        (Field::ObsDim, h.obs_dim, MAX_OBS),
        (Field::ActDim, h.act_dim, MAX_ACT),
        (Field::Rows, h.rows, MAX_ROWS),
    ] {
        if value == 0 || usize::from(value) > max {
            return Err(E::DimOutOfRange {
                field,
                value: u32::from(value),
                max: max as u32,
            });
        }
    }
    let obs = usize::from(h.obs_dim);
    let act = usize::from(h.act_dim);
    for (field, v, n) in [
        (Field::ActLow, &h.act_low[..], act),
        (Field::ActHigh, &h.act_high[..], act),
        (Field::ObsMean, &h.obs_mean[..], obs),
        (Field::ObsStd, &h.obs_std[..], obs),
    ] {
        if v.len() != n {
            return Err(E::VectorLength {
                field,
                expected: n as u32,
                found: sat_u32(v.len()),
            });
        }
        if let Some(index) = v.iter().position(|x| !x.is_finite()) {
            return Err(E::NonFiniteHeader {
                field,
                index: sat_u32(index),
            });
        }
    }
    if let Some(index) = h
        .act_low
        .iter()
        .zip(h.act_high.iter())
        .position(|(l, u)| l >= u)
    {
        return Err(E::BoundsOrder {
            index: sat_u32(index),
        });
    }
    if let Some(index) = h.obs_std.iter().position(|s| *s <= 0.0) {
        return Err(E::NonPositiveStd {
            index: sat_u32(index),
        });
    }
    for (field, x) in [
        (Field::LogStd, h.log_std_min),
        (Field::LogStd, h.log_std_max),
        (Field::PhiInvBeta, h.phi_inv_beta),
        (Field::Beta, h.beta),
        (Field::TrainThreshold, h.train_threshold),
        (Field::EvalThreshold, h.eval_threshold),
        (Field::Margin, h.margin),
    ] {
        if !x.is_finite() {
            return Err(E::NonFiniteHeader { field, index: 0 });
        }
    }
    if h.log_std_min >= h.log_std_max {
        return Err(E::LogStdOrder);
    }
    if !(h.beta > 0.0 && h.beta < 1.0) {
        return Err(E::BetaOutOfRange);
    }
    if h.line_search_n == 0 || h.line_search_n > super::MAX_LINE_SEARCH_N {
        return Err(E::LineSearchN);
    }
    if h.margin < 0.0 {
        return Err(E::NegativeMargin);
    }
    Ok(())
}

/// Width and zero point of a network's output tensor (what the next network must take).
struct NetOut {
    width: usize,
    zero: i8,
}

#[allow(clippy::too_many_arguments)]
fn validate_network(
    net: &Network<'_>,
    id: NetId,
    prec: Precision,
    n_in: usize,
    n_out: Option<usize>,
    dequant_last: bool,
    feed_zero: Option<i8>,
) -> Result<NetOut, E> {
    let count = net.layers.len();
    if count == 0 || count > MAX_LAYERS {
        return Err(E::LayerCount {
            net: id,
            count: sat_u32(count),
        });
    }
    if prec == Precision::Int8 {
        if !(net.input_scale.is_finite() && net.input_scale > 0.0) {
            return Err(E::BadInputScale { net: id });
        }
        if let Some(z) = feed_zero {
            if z != net.input_zero {
                return Err(E::ZeroPointMismatch { net: id, layer: 0 });
            }
        }
    }
    let mut width = n_in;
    let mut zero = net.input_zero;
    for (i, layer) in net.layers.iter().enumerate() {
        let li = i as u8; // i < MAX_LAYERS <= 255 (const-asserted)
        let (li_in, li_out) = (usize::from(layer.n_in), usize::from(layer.n_out));
        for w in [li_in, li_out] {
            if w == 0 || w > MAX_WIDTH {
                return Err(E::WidthOutOfRange {
                    net: id,
                    layer: li,
                    width: sat_u32(w),
                });
            }
        }
        if li_in != width {
            let (expected, found) = (sat_u32(width), sat_u32(li_in));
            return Err(if i == 0 {
                E::InputWidth {
                    net: id,
                    expected,
                    found,
                }
            } else {
                E::ShapeChain {
                    net: id,
                    layer: li,
                    expected,
                    found,
                }
            });
        }
        let is_last = i + 1 == count;
        let ctx = LayerCtx {
            net: id,
            layer: li,
            n_in: li_in,
            n_out: li_out,
        };
        match (&layer.tensors, prec) {
            (Tensors::F32 { weights, bias }, Precision::F32) => {
                ctx.bytes(Tensor::Weights, weights, 4 * li_in * li_out)?;
                ctx.bytes(Tensor::Bias, bias, 4 * li_out)?;
                ctx.finite(Tensor::Weights, weights)?;
                ctx.finite(Tensor::Bias, bias)?;
            }
            (
                Tensors::I8 {
                    weights,
                    bias,
                    in_zero,
                    output,
                },
                Precision::Int8,
            ) => {
                if *in_zero != zero {
                    return Err(E::ZeroPointMismatch { net: id, layer: li });
                }
                ctx.bytes(Tensor::Weights, weights, li_in * li_out)?;
                if let Some(index) = weights.iter().position(|&b| b as i8 == i8::MIN) {
                    return Err(E::WeightOutOfRange {
                        net: id,
                        layer: li,
                        index: sat_u32(index),
                    });
                }
                ctx.bytes(Tensor::Bias, bias, 4 * li_out)?;
                ctx.accumulator_bound(bias)?;
                match output {
                    I8Output::Requant {
                        multiplier,
                        shift,
                        out_zero,
                    } if !(is_last && dequant_last) => {
                        ctx.bytes(Tensor::Multiplier, multiplier, 4 * li_out)?;
                        ctx.bytes(Tensor::Shift, shift, li_out)?;
                        for (c, q) in multiplier.chunks_exact(4).enumerate() {
                            if le_i32(q) < 0 {
                                return Err(E::NegativeMultiplier {
                                    net: id,
                                    layer: li,
                                    channel: c as u16,
                                });
                            }
                        }
                        for (c, &s) in shift.iter().enumerate() {
                            let s = s as i8;
                            if !(-31..=30).contains(&s) {
                                return Err(E::ShiftOutOfRange {
                                    net: id,
                                    layer: li,
                                    channel: c as u16,
                                    shift: s,
                                });
                            }
                        }
                        zero = *out_zero;
                    }
                    I8Output::Dequant { scale } if is_last && dequant_last => {
                        ctx.bytes(Tensor::Scale, scale, 4 * li_out)?;
                        ctx.finite(Tensor::Scale, scale)?;
                    }
                    _ => return Err(E::OutputStage { net: id, layer: li }),
                }
            }
            _ => return Err(E::PrecisionMismatch { net: id, layer: li }),
        }
        width = li_out;
    }
    if let Some(expected) = n_out {
        if width != expected {
            return Err(E::OutputWidth {
                net: id,
                expected: sat_u32(expected),
                found: sat_u32(width),
            });
        }
    }
    Ok(NetOut { width, zero })
}

struct LayerCtx {
    net: NetId,
    layer: u8,
    n_in: usize,
    n_out: usize,
}

impl LayerCtx {
    fn bytes(&self, tensor: Tensor, t: &[u8], expected: usize) -> Result<(), E> {
        if t.len() != expected {
            return Err(E::ByteCount {
                net: self.net,
                layer: self.layer,
                tensor,
                expected: sat_u32(expected),
                found: sat_u32(t.len()),
            });
        }
        Ok(())
    }

    fn finite(&self, tensor: Tensor, t: &[u8]) -> Result<(), E> {
        match t.chunks_exact(4).position(|c| !le_f32(c).is_finite()) {
            Some(index) => Err(E::NonFiniteTensor {
                net: self.net,
                layer: self.layer,
                tensor,
                index: sat_u32(index),
            }),
            None => Ok(()),
        }
    }

    /// `n_in·127·255 + |bias| < 2³¹`: |w| <= 127 and |x - zero| <= 255, so no partial sum of the
    /// i32 accumulator can overflow in any summation order.
    fn accumulator_bound(&self, bias: &[u8]) -> Result<(), E> {
        debug_assert!(self.n_out * 4 == bias.len());
        let products = (self.n_in as i64) * 127 * 255;
        for (c, b) in bias.chunks_exact(4).enumerate() {
            if products + i64::from(le_i32(b)).abs() >= 1i64 << 31 {
                return Err(E::AccumulatorBound {
                    net: self.net,
                    layer: self.layer,
                    channel: c as u16,
                });
            }
        }
        Ok(())
    }
}

/// Little-endian i32 from a 4-byte chunk (shorter chunks read as zero-padded; never panics).
#[inline]
pub(crate) fn le_i32(c: &[u8]) -> i32 {
    i32::from_le_bytes(quad(c))
}

/// Little-endian f32 from a 4-byte chunk.
#[inline]
pub(crate) fn le_f32(c: &[u8]) -> f32 {
    f32::from_le_bytes(quad(c))
}

#[inline]
fn quad(c: &[u8]) -> [u8; 4] {
    match c {
        [a, b, c, d, ..] => [*a, *b, *c, *d],
        _ => [0; 4],
    }
}
