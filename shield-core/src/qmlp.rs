//! int8 dense layers (TFLite-Micro / CMSIS-NN scheme): int8 weights per output channel, int8
//! activations with a zero point, i32 bias and accumulator, integer requantization.
//!
//! [`reference::dense_i8`] is the specification. The fast kernel [`dense_i8_block`] evaluates a
//! block of candidates, two channels by `B` candidates of i32 accumulators at a time; integer
//! addition is associative and the accumulator bound checked at parse rules out overflow, so it
//! equals the reference bit for bit.

use crate::bundle::parse::{le_f32, le_i32};
use crate::bundle::{I8Output, Layer, Tensors, MAX_WIDTH};
use crate::requant::{rdbpot, requantize, srdhm, Rounding};

/// Borrowed view of an int8 layer.
#[derive(Clone, Copy, Debug)]
pub struct I8Layer<'a> {
    /// Weights `[n_out][n_in]`, i8 in `[-127, 127]`.
    pub w: &'a [u8],
    /// Bias, i32 LE.
    pub b: &'a [u8],
    /// Zero point of the input tensor.
    pub in_zero: i8,
    /// Output stage.
    pub out: &'a I8Output<'a>,
    /// Input width.
    pub n_in: usize,
    /// Output width.
    pub n_out: usize,
    /// ReLU (clamp at the output zero point).
    pub relu: bool,
}

impl<'a> I8Layer<'a> {
    /// The int8 view of `layer` (`None` for f32 layers).
    pub fn of(layer: &'a Layer<'a>) -> Option<I8Layer<'a>> {
        match &layer.tensors {
            Tensors::I8 {
                weights,
                bias,
                in_zero,
                output,
            } => Some(I8Layer {
                w: weights,
                b: bias,
                in_zero: *in_zero,
                out: output,
                n_in: usize::from(layer.n_in),
                n_out: usize::from(layer.n_out),
                relu: layer.relu,
            }),
            Tensors::F32 { .. } => None,
        }
    }

    fn rows(&self) -> impl Iterator<Item = (&'a [u8], i32)> + use<'a> {
        self.w
            .chunks_exact(self.n_in.max(1))
            .zip(self.b.chunks_exact(4).map(le_i32))
    }

    /// Output-stage parameters of channel `c`, decoded once.
    #[inline]
    fn channel_stage(&self, c: usize) -> ChannelStage {
        match self.out {
            I8Output::Requant {
                multiplier,
                shift,
                out_zero,
            } => ChannelStage::Requant {
                q: multiplier.get(4 * c..4 * c + 4).map(le_i32).unwrap_or(0),
                shift: shift.get(c).map(|&s| s as i8).unwrap_or(0),
                out_zero: *out_zero,
            },
            I8Output::Dequant { scale } => ChannelStage::Dequant {
                scale: scale.get(4 * c..4 * c + 4).map(le_f32).unwrap_or(0.0),
            },
        }
    }

    /// Per-channel output stage: requantized int8, or dequantized f32.
    #[inline]
    fn stage(&self, c: usize, acc: i32, mode: Rounding) -> Staged {
        self.channel_stage(c).apply(acc, self.relu, mode)
    }
}

#[derive(Clone, Copy)]
enum ChannelStage {
    Requant { q: i32, shift: i8, out_zero: i8 },
    Dequant { scale: f32 },
}

impl ChannelStage {
    #[inline]
    fn apply(self, acc: i32, relu: bool, mode: Rounding) -> Staged {
        match self {
            ChannelStage::Requant { q, shift, out_zero } => {
                Staged::Int8(requant_clamp(acc, q, shift, out_zero, relu, mode))
            }
            ChannelStage::Dequant { scale } => {
                let v = acc as f32 * scale;
                Staged::Float(if relu { crate::fmlp::relu(v) } else { v })
            }
        }
    }
}

enum Staged {
    Int8(i8),
    Float(f32),
}

/// Requantize, add the output zero point, clamp to int8 (ReLU: clamp below at the zero point).
#[inline]
pub fn requant_clamp(acc: i32, q: i32, shift: i8, out_zero: i8, relu: bool, mode: Rounding) -> i8 {
    let lo = if relu { i32::from(out_zero) } else { -128 };
    let v = requantize(acc, q, shift, mode).saturating_add(i32::from(out_zero));
    // max/min, not `clamp`: `clamp` asserts lo <= hi, a panic path the optimiser cannot remove.
    v.max(lo).min(127) as i8
}

/// Quantize f32 inputs: `q = clamp(round(x / scale) + zero, -128, 127)` (round half away from
/// zero, `libm::roundf`, so host and device agree).
pub fn quantize_input(x: &[f32], scale: f32, zero: i8, q: &mut [i8]) {
    for (xi, qi) in x.iter().zip(q.iter_mut()) {
        *qi = quantize_one(*xi, scale, zero);
    }
}

/// One element of [`quantize_input`].
#[inline]
pub fn quantize_one(x: f32, scale: f32, zero: i8) -> i8 {
    let v = libm::roundf(x / scale) + f32::from(zero);
    // `as` saturates (and maps NaN to 0), so no input can wrap.
    v.clamp(-128.0, 127.0) as i8
}

/// Where an int8 layer's output goes.
pub enum Out<'o> {
    /// int8 activations (requantizing layers).
    Int8(&'o mut [i8]),
    /// f32 values (the dequantizing last layer of a head or policy).
    Float(&'o mut [f32]),
}

/// The specification, as TFLM's `FullyConnected` reference kernel.
pub mod reference {
    use super::{I8Layer, Out, Staged};
    use crate::requant::Rounding;

    /// `acc[c] = b[c] + Σ_j w[c][j]·(x[j] − in_zero)`, then the layer's output stage.
    pub fn dense_i8(l: &I8Layer<'_>, mode: Rounding, x: &[i8], mut y: Out<'_>) {
        let zp = i32::from(l.in_zero);
        for (c, (row, bias)) in l.rows().enumerate() {
            let mut acc = bias;
            for (&w, &xj) in row.iter().zip(x) {
                acc += i32::from(w as i8) * (i32::from(xj) - zp);
            }
            match (l.stage(c, acc, mode), &mut y) {
                (Staged::Int8(v), Out::Int8(y)) => y.get_mut(c).map(|o| *o = v),
                (Staged::Float(v), Out::Float(y)) => y.get_mut(c).map(|o| *o = v),
                _ => None, // stage/destination mismatch is rejected at parse
            };
        }
    }

    /// First-layer reuse: `b[c] + Σ_{j < x.len()} w[c][j]·(x[j] − in_zero)` for the leading inputs.
    pub fn partial_i8(l: &I8Layer<'_>, x: &[i8], acc: &mut [i32]) {
        let zp = i32::from(l.in_zero);
        for ((row, bias), a) in l.rows().zip(acc.iter_mut()) {
            let mut s = bias;
            for (&w, &xj) in row.iter().zip(x) {
                s += i32::from(w as i8) * (i32::from(xj) - zp);
            }
            *a = s;
        }
    }

    /// Finish a layer from partial sums over inputs `0..j0` with the inputs `j0..` (`tail`).
    pub fn finish_dense_i8(
        l: &I8Layer<'_>,
        mode: Rounding,
        partial: &[i32],
        j0: usize,
        tail: &[i8],
        mut y: Out<'_>,
    ) {
        let zp = i32::from(l.in_zero);
        for (c, ((row, _), p)) in l.rows().zip(partial).enumerate() {
            let mut acc = *p;
            for (&w, &xj) in row.get(j0..).unwrap_or(&[]).iter().zip(tail) {
                acc += i32::from(w as i8) * (i32::from(xj) - zp);
            }
            match (l.stage(c, acc, mode), &mut y) {
                (Staged::Int8(v), Out::Int8(y)) => y.get_mut(c).map(|o| *o = v),
                (Staged::Float(v), Out::Float(y)) => y.get_mut(c).map(|o| *o = v),
                _ => None,
            };
        }
    }
}

/// [`reference::partial_i8`] with the accelerated kernel where there is one (integer sums:
/// the same values in any order).
pub fn partial_i8_fast(l: &I8Layer<'_>, x: &[i8], acc: &mut [i32]) {
    let n = x.len().min(l.n_in);
    let mut packed = shield_kernels::Packed::<1>::new();
    let zp = i16::from(l.in_zero);
    for (j, v) in x.iter().take(n).enumerate() {
        packed.set(j, 0, i16::from(*v) - zp);
    }
    let mut put = |c: usize, s: [i32; 1]| {
        let bias = l.b.get(4 * c..4 * c + 4).map(le_i32).unwrap_or(0);
        if let Some(a) = acc.get_mut(c) {
            *a = bias.wrapping_add(s[0]);
        }
    };
    if !shield_kernels::i8_sums(l.w, l.n_in, l.n_out, 0, n, &packed, &mut put) {
        reference::partial_i8(l, x, acc);
    }
}

/// Largest f32 output of a final layer (`max(MAX_ROWS, MAX_ACT)`).
pub const MAX_OUT: usize = 8;
const _: () = assert!(crate::MAX_ROWS <= MAX_OUT && crate::MAX_ACT <= MAX_OUT);

// The block stores centred activations as f32: integers in [-255, 255], exact in f32 and i16.

/// Where each channel's accumulator starts.
#[derive(Clone, Copy)]
pub enum Start<'s> {
    /// At the bias, inputs from `j = 0`.
    Bias,
    /// At i32 partial sums (bias included) over inputs `0..j0` (first-layer reuse).
    Partial(&'s [i32], usize),
}

/// The bit-identical inner loops of [`dense_i8_block`]; each is the fastest on one ISA.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum I8Kernel {
    /// One i16 row per candidate and a dot product per (channel, candidate), a reduction over
    /// `j` that baseline x86-64 vectorises (`pmaddwd`, zero-interleaved).
    Dot,
    /// Inputs kept `[j][b]`; two channels by `B` candidates of i32 accumulators at a time, each
    /// weight loaded once per block and each input once per channel pair (the portable
    /// Cortex-M4 loop: 2.5 instructions per MAC without the DSP instructions).
    Pairs,
    /// `shield_kernels::i8_sums`: AVX2 `vpmaddwd` on x86-64 when the CPU has it, `SXTB16` +
    /// `SMLAD` on the Cortex-M4 (figures: shield-core/README.md). Where it has no kernel for the
    /// machine it runs this target's portable loop ([`PORTABLE_I8_KERNEL`]).
    Simd,
}

/// The portable loop of this target: [`I8Kernel::Dot`] on 64-bit hosts, [`I8Kernel::Pairs`] on
/// 32-bit targets.
#[cfg(target_pointer_width = "64")]
pub const PORTABLE_I8_KERNEL: I8Kernel = I8Kernel::Dot;
/// The portable loop of this target: [`I8Kernel::Dot`] on 64-bit hosts, [`I8Kernel::Pairs`] on
/// 32-bit targets.
#[cfg(not(target_pointer_width = "64"))]
pub const PORTABLE_I8_KERNEL: I8Kernel = I8Kernel::Pairs;

/// The kernel [`dense_i8_block`] uses: the accelerated one, which falls back to
/// [`PORTABLE_I8_KERNEL`] by itself.
pub const I8_KERNEL: I8Kernel = I8Kernel::Simd;

/// Fast int8 kernel for a block of `B` candidates ([`I8_KERNEL`] of this target).
///
/// Input `x[j][b]` holds candidate `b`'s centred activation `x_j − in_zero` (an integer in
/// `[-255, 255]`, stored as f32 in the layout shared with the f32 kernels). It is converted once
/// to i16, `Σ w·(x − z)` is accumulated in i32 per (channel, candidate), the bias (or first-layer
/// partial) is added and the same output stage runs. Output `y[c][b]`: requantizing layers write
/// the centred int8 output `q − out_zero` (the next layer's input, whose zero point parse checked
/// equal), the dequantizing last layer writes the f32 value. Only the first `lanes` candidates
/// get an output stage (the rest of a partly filled block is left untouched).
pub fn dense_i8_block<const B: usize>(
    l: &I8Layer<'_>,
    mode: Rounding,
    start: Start<'_>,
    x: &[[f32; B]],
    y: &mut [[f32; B]],
    lanes: usize,
) {
    dense_i8_block_with(I8_KERNEL, l, mode, start, x, y, lanes);
}

/// [`dense_i8_block`] with a chosen inner loop (both give the same bits: integer sums are exact
/// in any order, and the accumulator bound checked at parse rules out overflow).
pub fn dense_i8_block_with<const B: usize>(
    kernel: I8Kernel,
    l: &I8Layer<'_>,
    mode: Rounding,
    start: Start<'_>,
    x: &[[f32; B]],
    y: &mut [[f32; B]],
    lanes: usize,
) {
    let (partial, j0) = match start {
        Start::Bias => (None, 0),
        Start::Partial(p, j0) => (Some(p), j0),
    };
    let lanes = lanes.min(B);
    let init = |c: usize, bias: i32| match partial {
        Some(p) => p.get(c).copied().unwrap_or(0),
        None => bias,
    };
    let mut emit = |c: usize, acc: [i32; B]| {
        if let Some(out) = y.get_mut(c) {
            stage_lanes(l.channel_stage(c), l.relu, mode, &acc, out, lanes);
        }
    };
    let portable = match kernel {
        I8Kernel::Simd if acc_simd(l, j0, x, &init, &mut emit) => return,
        I8Kernel::Simd => PORTABLE_I8_KERNEL,
        k => k,
    };
    match portable {
        I8Kernel::Pairs => acc_pairs(l, j0, x, init, &mut emit),
        _ => acc_dot(l, j0, x, lanes, init, &mut emit),
    }
}

/// One channel's output stage over the first `lanes` candidates of a block, its parameters and
/// the rounding mode decoded once per channel: requantizing layers give the centred int8 output
/// `q − out_zero` (eight lanes at a time with AVX2 for double rounding), dequantizing ones the
/// f32 value. The same values as [`requant_clamp`] / [`ChannelStage::apply`] lane by lane.
#[inline]
fn stage_lanes<const B: usize>(
    stage: ChannelStage,
    relu: bool,
    mode: Rounding,
    acc: &[i32; B],
    out: &mut [f32; B],
    lanes: usize,
) {
    match stage {
        ChannelStage::Requant { q, shift, out_zero } => {
            let lo = if relu { i32::from(out_zero) } else { -128 };
            let mut v = [0.0f32; B];
            if mode == Rounding::Double
                && shield_kernels::requant_double_centred(acc, q, shift, out_zero, lo, &mut v)
            {
                for (o, r) in out.iter_mut().zip(v).take(lanes) {
                    *o = r;
                }
                return;
            }
            let oz = i32::from(out_zero);
            // requant_clamp's saturating add and clamp, then centred.
            let centre = |r: i32| (r.saturating_add(oz).max(lo).min(127) - oz) as f32;
            let pairs = out.iter_mut().zip(acc).take(lanes);
            match mode {
                Rounding::Double => {
                    // requantize's Double branch with the shift split hoisted out of the lanes.
                    let s = i32::from(shift).clamp(-31, 30);
                    let (left, right) = (s.max(0) as u32, (-s).max(0) as u32);
                    for (o, a) in pairs {
                        *o = centre(rdbpot(srdhm(a.wrapping_mul(1i32 << left), q), right));
                    }
                }
                Rounding::Single => {
                    for (o, a) in pairs {
                        *o = centre(requantize(*a, q, shift, Rounding::Single));
                    }
                }
            }
        }
        ChannelStage::Dequant { scale } => {
            for (o, a) in out.iter_mut().zip(acc).take(lanes) {
                let v = *a as f32 * scale;
                *o = if relu { crate::fmlp::relu(v) } else { v };
            }
        }
    }
}

/// [`I8Kernel::Simd`]: the block packed once into the kernel crate's i16 layout, then its raw
/// sums plus the bias (or partial). `false` when the kernel crate has no kernel for this machine.
///
/// The three loops are never inlined into one frame: each has its own 256-row i16 buffer
/// (1 KiB per candidate), and only the one that runs may occupy the Cortex-M4's stack.
#[inline(never)]
fn acc_simd<const B: usize>(
    l: &I8Layer<'_>,
    j0: usize,
    x: &[[f32; B]],
    init: &impl Fn(usize, i32) -> i32,
    emit: &mut impl FnMut(usize, [i32; B]),
) -> bool {
    if !shield_kernels::accelerated() {
        return false;
    }
    let n_tail = l.n_in.saturating_sub(j0);
    let mut packed = shield_kernels::Packed::<B>::new();
    packed.fill_from(x, n_tail);
    let bias = |c: usize| l.b.get(4 * c..4 * c + 4).map(le_i32).unwrap_or(0);
    shield_kernels::i8_sums(l.w, l.n_in, l.n_out, j0, n_tail, &packed, &mut |c, sums| {
        let i0 = init(c, bias(c));
        emit(c, sums.map(|s| i0.wrapping_add(s)));
    })
}

/// [`I8Kernel::Dot`]: transpose the block to one contiguous i16 row per candidate, then one dot
/// product per (channel, candidate).
#[inline(never)]
fn acc_dot<const B: usize>(
    l: &I8Layer<'_>,
    j0: usize,
    x: &[[f32; B]],
    lanes: usize,
    init: impl Fn(usize, i32) -> i32,
    emit: &mut impl FnMut(usize, [i32; B]),
) {
    let n_tail = l.n_in.saturating_sub(j0);
    let mut xt = [[0i16; MAX_WIDTH]; B];
    for (j, xj) in x.iter().take(n_tail).enumerate() {
        for (row, v) in xt.iter_mut().zip(xj) {
            if let Some(d) = row.get_mut(j) {
                *d = *v as i16;
            }
        }
    }
    let xt = xt.get(..lanes).unwrap_or(&[]);
    for (c, (row, bias)) in l.rows().enumerate() {
        let row = row.get(j0..).unwrap_or(&[]);
        let i0 = init(c, bias);
        let mut acc = [0i32; B];
        for (a, xb) in acc.iter_mut().zip(xt) {
            *a = i0.wrapping_add(dot(row, xb.get(..n_tail).unwrap_or(xb)));
        }
        emit(c, acc);
    }
}

/// `Σ_j w[j]·x[j]` over i8 weights and centred i16 inputs (bounded at parse: no overflow).
#[inline]
fn dot(row: &[u8], x: &[i16]) -> i32 {
    row.iter().zip(x).fold(0i32, |s, (&w, &xj)| {
        s.wrapping_add(i32::from(w as i8) * i32::from(xj))
    })
}

/// [`I8Kernel::Pairs`]: the block converted once to i16 in its `[j][b]` layout, then two
/// channels at a time.
#[inline(never)]
fn acc_pairs<const B: usize>(
    l: &I8Layer<'_>,
    j0: usize,
    x: &[[f32; B]],
    init: impl Fn(usize, i32) -> i32,
    emit: &mut impl FnMut(usize, [i32; B]),
) {
    let n_tail = l.n_in.saturating_sub(j0);
    let mut xs = [[0i16; B]; MAX_WIDTH];
    for (d, xj) in xs.iter_mut().zip(x.iter().take(n_tail)) {
        for (dv, v) in d.iter_mut().zip(xj) {
            *dv = *v as i16;
        }
    }
    let xs = xs.get(..n_tail).unwrap_or(&[]);
    let mut rows = l.rows().enumerate();
    while let Some((c, (r0, b0))) = rows.next() {
        let r0 = r0.get(j0..).unwrap_or(&[]);
        match rows.next() {
            Some((c1, (r1, b1))) => {
                let r1 = r1.get(j0..).unwrap_or(&[]);
                let (mut a0, mut a1) = ([init(c, b0); B], [init(c1, b1); B]);
                for ((xj, &w0), &w1) in xs.iter().zip(r0).zip(r1) {
                    let (w0, w1) = (i32::from(w0 as i8), i32::from(w1 as i8));
                    for ((v0, v1), &xv) in a0.iter_mut().zip(a1.iter_mut()).zip(xj) {
                        let xv = i32::from(xv);
                        *v0 = v0.wrapping_add(w0 * xv);
                        *v1 = v1.wrapping_add(w1 * xv);
                    }
                }
                emit(c, a0);
                emit(c1, a1);
            }
            None => {
                let mut a0 = [init(c, b0); B];
                for (xj, &w0) in xs.iter().zip(r0) {
                    let w0 = i32::from(w0 as i8);
                    for (v0, &xv) in a0.iter_mut().zip(xj) {
                        *v0 = v0.wrapping_add(w0 * i32::from(xv));
                    }
                }
                emit(c, a0);
            }
        }
    }
}

/// Whether the filter keeps int8 activations [`Packed`] between int8 layers on this target
/// ([`dense_i8_packed`], the fused layer kernel where there is one) rather than in the f32
/// block layout of [`dense_i8_block`]. Both give the same bits.
pub const KEEP_PACKED: bool = shield_kernels::KEEP_PACKED;

/// int8 activations of a block kept between int8 layers: each candidate's centred inputs
/// `x − in_zero` as i16, in the kernel crate's layout (no f32 round trip, no repacking).
pub type Packed<const B: usize> = shield_kernels::Packed<B>;

/// Where a packed int8 block layer writes.
pub enum PackedOut<'o, const B: usize> {
    /// The next layer's packed input (requantizing layers: the centred output `q − out_zero`).
    Packed(&'o mut Packed<B>),
    /// f32 rows `y[c][b]` (the dequantizing last layer; a requantizing layer writes its centred
    /// output as f32, as [`dense_i8_block`] does).
    Float(&'o mut [[f32; B]]),
}

/// [`dense_i8_block`] on packed activations: the same sums and output stage, bit for bit, for
/// the first `lanes` candidates (the others of `y` keep their values). A requantizing layer
/// with double rounding into [`PackedOut::Packed`] runs `shield_kernels::i8_layer_double`
/// (sums, requantization and packing in registers) where the machine has it; otherwise
/// `shield_kernels::i8_sums` and the scalar output stage, or, without a kernel, a portable loop.
/// A dequantizing layer into [`PackedOut::Packed`] (rejected at parse) writes nothing.
pub fn dense_i8_packed<const B: usize>(
    l: &I8Layer<'_>,
    mode: Rounding,
    start: Start<'_>,
    x: &Packed<B>,
    y: PackedOut<'_, B>,
    lanes: usize,
) {
    let (partial, j0) = match start {
        Start::Bias => (None, 0),
        Start::Partial(p, j0) => (Some(p), j0),
    };
    let lanes = lanes.min(B);
    let n_tail = l.n_in.saturating_sub(j0);
    let (requant, out_zero) = match l.out {
        I8Output::Requant {
            multiplier,
            shift,
            out_zero,
        } => (Some((*multiplier, *shift)), *out_zero),
        I8Output::Dequant { .. } => (None, 0),
    };
    match y {
        PackedOut::Packed(y) => {
            let Some((multiplier, shift)) = requant else {
                return;
            };
            if mode == Rounding::Double {
                let rq = shield_kernels::RequantDouble {
                    multiplier,
                    shift,
                    out_zero,
                    lo: if l.relu { i32::from(out_zero) } else { -128 },
                };
                let start = match partial {
                    Some(p) => shield_kernels::I8Start::Partial(p),
                    None => shield_kernels::I8Start::Bias(l.b),
                };
                if shield_kernels::i8_layer_double(
                    l.w, l.n_in, l.n_out, j0, n_tail, x, start, &rq, y, lanes,
                ) {
                    return;
                }
            }
            let oz = i16::from(out_zero);
            let mut put = |c: usize, acc: &[i32]| {
                for (b, a) in acc.iter().enumerate().take(lanes) {
                    if let Staged::Int8(v) = l.stage(c, *a, mode) {
                        y.set(c, b, i16::from(v) - oz);
                    }
                }
            };
            sums_packed(l, partial, j0, n_tail, x, lanes, &mut put);
        }
        PackedOut::Float(y) => {
            let mut put = |c: usize, acc: &[i32]| {
                if let Some(out) = y.get_mut(c) {
                    let mut a = [0i32; B];
                    for (d, s) in a.iter_mut().zip(acc) {
                        *d = *s;
                    }
                    stage_lanes(l.channel_stage(c), l.relu, mode, &a, out, lanes);
                }
            };
            sums_packed(l, partial, j0, n_tail, x, lanes, &mut put);
        }
    }
}

/// `put(c, acc)` with `acc[b] = start[c] + Σ_{j < n} w[c][j0 + j]·x_b[j]` for every channel, the
/// start the bias or the partial sum,
/// (`acc` has `B` lanes; those from `lanes` on are the kernel's or zero): the kernel crate's
/// sums where there is a kernel, else a portable loop over the first `lanes` candidates.
///
/// Never inlined: its start-value array stays out of the frame of the fused kernel's caller.
#[inline(never)]
fn sums_packed<const B: usize>(
    l: &I8Layer<'_>,
    partial: Option<&[i32]>,
    j0: usize,
    n: usize,
    x: &Packed<B>,
    lanes: usize,
    put: &mut impl FnMut(usize, &[i32]),
) {
    let mut init = [0i32; MAX_WIDTH];
    for (c, d) in init.iter_mut().enumerate().take(l.n_out) {
        *d = match partial {
            Some(p) => p.get(c).copied().unwrap_or(0),
            None => l.b.get(4 * c..4 * c + 4).map(le_i32).unwrap_or(0),
        };
    }
    let i0 = |c: usize| init.get(c).copied().unwrap_or(0);
    let mut emit = |c: usize, s: [i32; B]| {
        let i = i0(c);
        put(c, &s.map(|v| i.wrapping_add(v)));
    };
    if shield_kernels::i8_sums(l.w, l.n_in, l.n_out, j0, n, x, &mut emit) {
        return;
    }
    for (c, (row, _)) in l.rows().enumerate().take(MAX_WIDTH) {
        let row = row.get(j0..).unwrap_or(&[]);
        let mut acc = [0i32; B];
        for (b, a) in acc.iter_mut().enumerate().take(lanes) {
            *a = row.iter().take(n).enumerate().fold(i0(c), |s, (j, &w)| {
                s.wrapping_add(i32::from(w as i8) * i32::from(x.get(j, b)))
            });
        }
        put(c, &acc);
    }
}
