//! f32 dense layers: the reference for quantization error, and a blocked fast path.
//!
//! Bit-exactness rule: every output channel is accumulated as `acc = b[c]; acc += w[c][j]·x[j]`
//! for `j = 0, 1, …, n_in-1` in that order, with separate multiply and add (Rust never fuses them).
//! The fast kernels keep this order per channel and per candidate; they only interleave
//! independent channels and candidates, so they equal [`reference::dense_f32`] bit for bit.

use crate::bundle::parse::le_f32;
use crate::bundle::{Layer, Tensors, MAX_WIDTH};

/// Borrowed view of an f32 layer.
#[derive(Clone, Copy, Debug)]
pub struct F32Layer<'a> {
    /// Weights, row-major `[n_out][n_in]`, f32 LE.
    pub w: &'a [u8],
    /// Bias, f32 LE.
    pub b: &'a [u8],
    /// Input width.
    pub n_in: usize,
    /// Output width.
    pub n_out: usize,
    /// ReLU after the layer.
    pub relu: bool,
}

impl<'a> F32Layer<'a> {
    /// The f32 view of `layer` (`None` for int8 layers).
    pub fn of(layer: &Layer<'a>) -> Option<F32Layer<'a>> {
        match layer.tensors {
            Tensors::F32 { weights, bias } => Some(F32Layer {
                w: weights,
                b: bias,
                n_in: usize::from(layer.n_in),
                n_out: usize::from(layer.n_out),
                relu: layer.relu,
            }),
            Tensors::I8 { .. } => None,
        }
    }

    fn rows(&self) -> impl Iterator<Item = (&'a [u8], f32)> {
        self.w
            .chunks_exact(self.n_in.max(1).saturating_mul(4))
            .zip(self.b.chunks_exact(4).map(le_f32))
    }
}

/// `max(v, 0)` with every sign and NaN pinned: `v` when `v > 0`, else `+0.0` (negatives, `±0.0`
/// and NaN). Not `f32::max`, which leaves the sign of `max(-0.0, 0.0)` open: the x86-64 build
/// returns `+0.0`, the Cortex-M4 build (`fmaxf`) `-0.0`, so a zero ReLU output could differ in
/// its sign bit between host and device. Shared by the f32 and int8 (dequantizing) layers and
/// the softplus.
#[inline]
pub fn relu(v: f32) -> f32 {
    if v > 0.0 {
        v
    } else {
        0.0
    }
}

#[inline]
fn act(relu_on: bool, v: f32) -> f32 {
    if relu_on {
        relu(v)
    } else {
        v
    }
}

/// The specification, as TFLM's reference kernels: no tricks.
pub mod reference {
    use super::{act, le_f32, F32Layer};

    /// `y[c] = act(b[c] + Σ_j w[c][j]·x[j])`, `j` ascending. `x.len() >= n_in`, `y.len() >= n_out`
    /// (shorter slices just produce fewer outputs; nothing panics).
    pub fn dense_f32(l: &F32Layer<'_>, x: &[f32], y: &mut [f32]) {
        for ((row, bias), out) in l.rows().zip(y.iter_mut()) {
            let mut acc = bias;
            for (w, xj) in row.chunks_exact(4).zip(x) {
                acc += le_f32(w) * xj;
            }
            *out = act(l.relu, acc);
        }
    }

    /// First-layer reuse: the partial sums `b[c] + Σ_{j < x.len()} w[c][j]·x[j]` of the leading
    /// inputs (the normalised observation), to be finished by [`finish_dense_f32`].
    pub fn partial_f32(l: &F32Layer<'_>, x: &[f32], acc: &mut [f32]) {
        for ((row, bias), a) in l.rows().zip(acc.iter_mut()) {
            let mut s = bias;
            for (w, xj) in row.chunks_exact(4).zip(x) {
                s += le_f32(w) * xj;
            }
            *a = s;
        }
    }

    /// Finish a layer from partial sums over inputs `0..j0`, adding inputs `j0..` (`tail`) in order:
    /// the same operations in the same order as [`dense_f32`] on the full input.
    pub fn finish_dense_f32(
        l: &F32Layer<'_>,
        partial: &[f32],
        j0: usize,
        tail: &[f32],
        y: &mut [f32],
    ) {
        for ((row, _), (p, out)) in l.rows().zip(partial.iter().zip(y.iter_mut())) {
            let mut acc = *p;
            for (w, xj) in row.get(4 * j0..).unwrap_or(&[]).chunks_exact(4).zip(tail) {
                acc += le_f32(w) * xj;
            }
            *out = act(l.relu, acc);
        }
    }
}

/// Candidates evaluated together by the blocked kernels (smaller on 32-bit targets, where the
/// block buffers live in a microcontroller's RAM; results are identical for any block size).
/// On 64-bit hosts 10: after `k = 1` alone, the other ten candidates of the default `N = 10`
/// line search go through each layer together, every weight read once.
#[cfg(target_pointer_width = "64")]
pub const BLOCK: usize = 10;
/// Candidates evaluated together by the blocked kernels (smaller on 32-bit targets, where the
/// block buffers live in a microcontroller's RAM; results are identical for any block size).
#[cfg(not(target_pointer_width = "64"))]
pub const BLOCK: usize = 2;

/// Activations of a block of `B` candidates, interleaved `[j][b]` so one weight multiplies `B`
/// candidates in one SIMD operation (each lane is one candidate's sequential sum).
pub type Block<const B: usize> = [[f32; B]; MAX_WIDTH];

/// Where each channel's accumulator starts.
#[derive(Clone, Copy)]
pub enum Start<'s> {
    /// At the bias, inputs from `j = 0`.
    Bias,
    /// At per-channel partial sums over inputs `0..j0` (first-layer reuse).
    Partial(&'s [f32], usize),
}

/// How a weight element is stored in a bundle tensor.
pub trait WeightElem: 'static {
    /// Bytes per element.
    const BYTES: usize;
    /// Decode one element (a chunk of `BYTES` bytes).
    fn decode(b: &[u8]) -> f32;
}

/// f32 little-endian weights.
pub struct F32Le;
impl WeightElem for F32Le {
    const BYTES: usize = 4;
    #[inline]
    fn decode(b: &[u8]) -> f32 {
        le_f32(b)
    }
}

/// Weights `j0..` of one row, decoded.
#[inline]
fn tail<E: WeightElem>(row: &[u8], j0: usize) -> impl Iterator<Item = f32> + '_ {
    row.get(E::BYTES * j0..)
        .unwrap_or(&[])
        .chunks_exact(E::BYTES)
        .map(E::decode)
}

/// One input position for four channels and `B` candidates: `a_k[b] += w[k]·x[b]`.
#[inline(always)]
fn mac4<const B: usize>(
    a0: &mut [f32; B],
    a1: &mut [f32; B],
    a2: &mut [f32; B],
    a3: &mut [f32; B],
    w: [f32; 4],
    x: &[f32; B],
) {
    let [w0, w1, w2, w3] = w;
    for ((((v0, v1), v2), v3), xv) in a0
        .iter_mut()
        .zip(a1.iter_mut())
        .zip(a2.iter_mut())
        .zip(a3.iter_mut())
        .zip(x)
    {
        *v0 += w0 * xv;
        *v1 += w1 * xv;
        *v2 += w2 * xv;
        *v3 += w3 * xv;
    }
}

/// The blocked multi-vector GEMV of the f32 fast kernel:
/// `acc[c][b] = init(c) + Σ_{j >= j0} w[c][j]·x[j − j0][b]`, `j` ascending for every channel and
/// candidate, handed to `emit(c, acc[c])`.
///
/// Four output channels are processed together (four independent dependency chains) and each
/// weight is decoded once for all `B` candidates, which the compiler maps to SIMD lanes (SSE2 on
/// the baseline x86_64 target: `mulps`/`addps`). Only independent sums are interleaved, so every
/// lane equals the sequential reference sum bit for bit.
pub fn gemv_block<E: WeightElem, const B: usize>(
    w: &[u8],
    n_in: usize,
    n_out: usize,
    j0: usize,
    x: &[[f32; B]],
    init: impl Fn(usize) -> f32,
    mut emit: impl FnMut(usize, [f32; B]),
) {
    let n_tail = n_in.saturating_sub(j0);
    let x = x.get(..n_tail).unwrap_or(x);
    let mut rows = w
        .chunks_exact(n_in.max(1).saturating_mul(E::BYTES))
        .take(n_out);
    let mut c = 0;
    while c + 4 <= n_out {
        let (Some(r0), Some(r1), Some(r2), Some(r3)) =
            (rows.next(), rows.next(), rows.next(), rows.next())
        else {
            return;
        };
        let mut a0 = [init(c); B];
        let mut a1 = [init(c + 1); B];
        let mut a2 = [init(c + 2); B];
        let mut a3 = [init(c + 3); B];
        for ((((xj, w0), w1), w2), w3) in x
            .iter()
            .zip(tail::<E>(r0, j0))
            .zip(tail::<E>(r1, j0))
            .zip(tail::<E>(r2, j0))
            .zip(tail::<E>(r3, j0))
        {
            mac4(&mut a0, &mut a1, &mut a2, &mut a3, [w0, w1, w2, w3], xj);
        }
        emit(c, a0);
        emit(c + 1, a1);
        emit(c + 2, a2);
        emit(c + 3, a3);
        c += 4;
    }
    for row in rows {
        let mut a = [init(c); B];
        for (xj, w) in x.iter().zip(tail::<E>(row, j0)) {
            for (v, xv) in a.iter_mut().zip(xj) {
                *v += w * xv;
            }
        }
        emit(c, a);
        c += 1;
    }
}

/// [`reference::partial_f32`] with the accelerated kernel where there is one (the same sums in
/// the same order: from the bias, `j` ascending over the leading inputs `x`, at most `MAX_OBS`;
/// more go to the reference).
pub fn partial_f32_fast(l: &F32Layer<'_>, x: &[f32], acc: &mut [f32]) {
    // The leading inputs are the observation: MAX_OBS of them, not MAX_WIDTH (stack).
    if x.len() > crate::MAX_OBS {
        return reference::partial_f32(l, x, acc);
    }
    let mut xb = [[0.0f32; 1]; crate::MAX_OBS];
    for (d, v) in xb.iter_mut().zip(x) {
        *d = [*v];
    }
    let xb = xb.get(..x.len().min(l.n_in)).unwrap_or(&[]);
    let bias = |c: usize| l.b.get(4 * c..4 * c + 4).map(le_f32).unwrap_or(0.0);
    let mut put = |c: usize, v: [f32; 1]| {
        if let Some(a) = acc.get_mut(c) {
            *a = v[0];
        }
    };
    if !shield_kernels::f32_sums(l.w, l.n_in, l.n_out, 0, xb, &bias, &mut put) {
        reference::partial_f32(l, x, acc);
    }
}

/// The bit-identical inner loops of [`dense_f32_block`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum F32Kernel {
    /// [`gemv_block`]: safe portable Rust, four channels by `B` candidates.
    Portable,
    /// `shield_kernels::f32_sums`: 8 channels in AVX lanes on x86-64 when the CPU has AVX2,
    /// `VMLA.F32` over four rows on the Cortex-M4; [`F32Kernel::Portable`] where it has none.
    Simd,
}

/// Blocked fast f32 kernel: `y[c][b] = act(start[c] + Σ_{j >= j0} w[c][j]·x[j − j0][b])`, equal
/// to [`reference::dense_f32`] bit for bit (same per-channel order, see [`gemv_block`]).
pub fn dense_f32_block<const B: usize>(
    l: &F32Layer<'_>,
    start: Start<'_>,
    x: &[[f32; B]],
    y: &mut [[f32; B]],
) {
    dense_f32_block_with(F32Kernel::Simd, l, start, x, y);
}

/// [`dense_f32_block`] with a chosen inner loop (both keep every sum's order: same bits).
pub fn dense_f32_block_with<const B: usize>(
    kernel: F32Kernel,
    l: &F32Layer<'_>,
    start: Start<'_>,
    x: &[[f32; B]],
    y: &mut [[f32; B]],
) {
    dense_f32_block_from(kernel, l, None, start, x, y);
}

/// The one body of the f32 block layer: the panel kernel when `panel` is given and the machine
/// has it, else the accelerated row-major kernel (`F32Kernel::Simd`), else the portable loop.
/// A kernel that answers `false` has emitted nothing, so the next one starts clean.
fn dense_f32_block_from<const B: usize>(
    kernel: F32Kernel,
    l: &F32Layer<'_>,
    panel: Option<&[f32]>,
    start: Start<'_>,
    x: &[[f32; B]],
    y: &mut [[f32; B]],
) {
    let (partial, j0) = match start {
        Start::Bias => (None, 0),
        Start::Partial(p, j0) => (Some(p), j0),
    };
    let bias = |c: usize| l.b.get(4 * c..4 * c + 4).map(le_f32).unwrap_or(0.0);
    let init = |c: usize| match partial {
        Some(p) => p.get(c).copied().unwrap_or(0.0),
        None => bias(c),
    };
    let x = x.get(..l.n_in.saturating_sub(j0)).unwrap_or(x);
    if let Some(panel) = panel {
        let mut emit = emitter(y, l.relu);
        if shield_kernels::f32_sums_panel(l.w, panel, l.n_in, l.n_out, j0, x, &init, &mut emit) {
            return;
        }
    }
    if kernel == F32Kernel::Simd {
        // The whole layer (start values, sums, ReLU, stores) where the machine has it.
        let s = match partial {
            Some(p) => shield_kernels::F32Start::Partial(p),
            None => shield_kernels::F32Start::Bias(l.b),
        };
        if shield_kernels::f32_layer(l.w, l.n_in, l.n_out, j0, x, s, l.relu, y) {
            return;
        }
    }
    let mut emit = emitter(y, l.relu);
    if kernel == F32Kernel::Simd
        && shield_kernels::f32_sums(l.w, l.n_in, l.n_out, j0, x, &init, &mut emit)
    {
        return;
    }
    gemv_block::<F32Le, B>(l.w, l.n_in, l.n_out, j0, x, init, emit);
}

/// The output stage of the row-major kernels: `y[c][b] = act(acc[b])` (channels past `y` are
/// dropped).
fn emitter<const B: usize>(y: &mut [[f32; B]], relu: bool) -> impl FnMut(usize, [f32; B]) + '_ {
    move |c: usize, acc: [f32; B]| {
        if let Some(out) = y.get_mut(c) {
            for (o, v) in out.iter_mut().zip(acc) {
                *o = act(relu, v);
            }
        }
    }
}

/// Transposed copies of a bundle's f32 weights, in memory the caller owns (there is no
/// allocator): for every f32 layer with at least eight outputs, the weights of each whole group
/// of eight channels laid out input by input, `panel[(g·n_in + j)·8 + l] = w[8g + l][j]`, so
/// that the accelerated kernels load eight channels' weights of one input with one load
/// instead of transposing them in registers for every call (`shield_kernels::f32_sums_panel`).
/// The values are the weights' own, so every result is the same bit for bit; only time changes.
///
/// Built once per bundle with [`crate::Bundle::f32_panels`] into a buffer of
/// [`crate::Bundle::f32_panels_len`] floats (≈ 1.1 MB at the paper's size), then passed to
/// [`crate::Bundle::filter_with_panels`]. Each layer's panel is tied to the address of the
/// weights it was built from: a layer of another bundle finds none and runs without one.
#[derive(Clone, Copy, Debug)]
pub struct F32Panels<'p> {
    data: &'p [f32],
    /// Per panel: (weights address, weights length, offset in `data`, length).
    at: [(usize, usize, usize, usize); MAX_PANELS],
    count: usize,
}

/// Layers that can have a panel: five networks of at most four layers.
const MAX_PANELS: usize = 20;

/// Floats of one layer's panel (0 for layers without one).
pub(crate) fn panel_len(l: &F32Layer<'_>) -> usize {
    (l.n_out / 8) * 8 * l.n_in
}

impl<'p> F32Panels<'p> {
    /// Fill `buf` with the panels of `layers` (in order) and index them; `None` if `buf` is
    /// too short.
    pub(crate) fn build<'a>(
        layers: impl Iterator<Item = F32Layer<'a>>,
        buf: &'p mut [f32],
    ) -> Option<F32Panels<'p>> {
        let mut at = [(0, 0, 0, 0); MAX_PANELS];
        let mut count = 0;
        let mut off = 0;
        for l in layers {
            let len = panel_len(&l);
            if len == 0 || count == MAX_PANELS {
                continue;
            }
            let dst = buf.get_mut(off..off + len)?;
            let row_bytes = 4 * l.n_in;
            for (g, dg) in dst.chunks_exact_mut(8 * l.n_in).enumerate() {
                for (j, dj) in dg.chunks_exact_mut(8).enumerate() {
                    for (lane, d) in dj.iter_mut().enumerate() {
                        let at = (8 * g + lane) * row_bytes + 4 * j;
                        *d = l.w.get(at..at + 4).map(le_f32).unwrap_or(0.0);
                    }
                }
            }
            if let Some(slot) = at.get_mut(count) {
                *slot = (l.w.as_ptr() as usize, l.w.len(), off, len);
            }
            count += 1;
            off += len;
        }
        let data: &'p [f32] = buf;
        Some(F32Panels { data, at, count })
    }

    /// The panel built from exactly these weights, if any.
    pub(crate) fn for_weights(&self, w: &[u8]) -> Option<&'p [f32]> {
        let key = (w.as_ptr() as usize, w.len());
        let data = self.data;
        self.at
            .iter()
            .take(self.count)
            .find(|(p, n, _, _)| (*p, *n) == key)
            .and_then(|&(_, _, off, len)| data.get(off..off + len))
    }
}

/// [`dense_f32_block`] with the layer's transposed panel when there is one (same bits).
pub(crate) fn dense_f32_block_panel<const B: usize>(
    l: &F32Layer<'_>,
    panel: Option<&[f32]>,
    start: Start<'_>,
    x: &[[f32; B]],
    y: &mut [[f32; B]],
) {
    dense_f32_block_from(F32Kernel::Simd, l, panel, start, x, y);
}
