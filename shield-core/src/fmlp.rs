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
            .chunks_exact(4 * self.n_in.max(1))
            .zip(self.b.chunks_exact(4).map(le_f32))
    }
}

#[inline]
fn act(relu: bool, v: f32) -> f32 {
    if relu {
        v.max(0.0)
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

/// Candidates evaluated together by the blocked kernels.
pub const BLOCK: usize = 4;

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

/// Blocked fast kernel: `y[c][b] = act(start[c] + Σ_{j >= j0} w[c][j]·x[j - j0][b])`.
///
/// Four output channels are processed together (four independent dependency chains) and each
/// weight is loaded once for all `B` candidates. Per channel and candidate the additions happen in
/// the reference order, so the result equals [`reference::dense_f32`] bit for bit.
pub fn dense_f32_block<const B: usize>(
    l: &F32Layer<'_>,
    start: Start<'_>,
    x: &[[f32; B]],
    y: &mut [[f32; B]],
) {
    let (partial, j0) = match start {
        Start::Bias => (None, 0),
        Start::Partial(p, j0) => (Some(p), j0),
    };
    let n_tail = l.n_in.saturating_sub(j0);
    let x = x.get(..n_tail).unwrap_or(x);
    let init = |c: usize, bias: f32| partial.and_then(|p| p.get(c).copied()).unwrap_or(bias);
    let row_bytes = 4 * l.n_in.max(1);
    let mut rows = l.w.chunks_exact(row_bytes);
    let mut biases = l.b.chunks_exact(4).map(le_f32);
    let mut outs = y.iter_mut().take(l.n_out);
    let mut c = 0;
    // Groups of four channels.
    while c + 4 <= l.n_out {
        let (Some(r0), Some(r1), Some(r2), Some(r3)) =
            (rows.next(), rows.next(), rows.next(), rows.next())
        else {
            return;
        };
        let mut a0 = [init(c, biases.next().unwrap_or(0.0)); B];
        let mut a1 = [init(c + 1, biases.next().unwrap_or(0.0)); B];
        let mut a2 = [init(c + 2, biases.next().unwrap_or(0.0)); B];
        let mut a3 = [init(c + 3, biases.next().unwrap_or(0.0)); B];
        for ((((xj, w0), w1), w2), w3) in x
            .iter()
            .zip(tail(r0, j0))
            .zip(tail(r1, j0))
            .zip(tail(r2, j0))
            .zip(tail(r3, j0))
        {
            for ((((v0, v1), v2), v3), xv) in a0
                .iter_mut()
                .zip(a1.iter_mut())
                .zip(a2.iter_mut())
                .zip(a3.iter_mut())
                .zip(xj)
            {
                *v0 += w0 * xv;
                *v1 += w1 * xv;
                *v2 += w2 * xv;
                *v3 += w3 * xv;
            }
        }
        for a in [a0, a1, a2, a3] {
            if let Some(out) = outs.next() {
                for (o, v) in out.iter_mut().zip(a) {
                    *o = act(l.relu, v);
                }
            }
        }
        c += 4;
    }
    // Remaining channels one at a time.
    for (row, out) in rows.zip(outs) {
        let mut a = [init(c, biases.next().unwrap_or(0.0)); B];
        for (xj, w) in x.iter().zip(tail(row, j0)) {
            for (v, xv) in a.iter_mut().zip(xj) {
                *v += w * xv;
            }
        }
        for (o, v) in out.iter_mut().zip(a) {
            *o = act(l.relu, v);
        }
        c += 1;
    }
}

/// Weights `j0..` of one row, decoded.
#[inline]
fn tail(row: &[u8], j0: usize) -> impl Iterator<Item = f32> + '_ {
    row.get(4 * j0..).unwrap_or(&[]).chunks_exact(4).map(le_f32)
}
