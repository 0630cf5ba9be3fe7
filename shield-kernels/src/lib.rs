//! # shield-kernels: the shield's accelerated dense-layer inner loops
//!
//! `no_std`, no alloc, and the only crate under `shield-core` that contains `unsafe` code. It
//! computes the raw sums of a dense layer for a block of `B` candidates; `shield-core` adds the
//! bias (or the reused first-layer partial sum), applies the output stage, and falls back to its
//! own safe kernels wherever [`i8_sums`] or [`f32_sums`] answer `false`.
//!
//! | target | int8 ([`i8_sums`]) | f32 ([`f32_sums`]) |
//! | --- | --- | --- |
//! | x86-64 with AVX2 (detected at run time with `cpuid`/`xgetbv`) | `vpmaddwd` on sign-extended weights, 16 MACs per instruction (`x86`) | 8 channels in the lanes of `vmulps`/`vaddps`, weights transposed 8×8 in registers (`x86`) |
//! | Cortex-M4 (`thumbv7em`, chosen by `build.rs`) | `SXTB16` + `SMLAD`, 2 MACs per instruction (`m4`) | `VMLA.F32` (multiply, round, add, round: not fused) (`m4`) |
//! | anything else | `false` | `false` |
//!
//! Two more entry points run where [`i8_sums`] and [`f32_sums`] do on x86-64 only:
//! [`i8_layer_double`] (a whole requantizing int8 layer, the requantization and the packing of
//! the next layer's inputs in registers) and [`f32_sums_panel`] (f32 sums from a caller-owned
//! transposed copy of the weights, no per-call transposes).
//!
//! **Bit-exactness.** int8: every sum is exact in i32 (the bundle parser's accumulator bound,
//! `n·127·255 + |bias| < 2³¹`, rules out overflow in any order), so any order of the products
//! gives the reference's value. f32: each (channel, candidate) sum is computed as
//! `acc ← init; acc ← acc + (w[j]·x[j])` for `j` ascending, one rounding for the product and one
//! for the sum, exactly as `shield_core::fmlp::reference::dense_f32` and the spec
//! (docs/bundle-v1.md, 6.3); only independent sums are interleaved. No FMA is ever emitted: the
//! x86 path enables only `avx` for f32 (no `fma`), and Rust never contracts `a + b·c`.
//!
//! **Safety.** Every kernel checks all slice lengths against `n_in`, `n_out`, `j0` and `n` before
//! its first raw load, and every raw load stays inside those checked bounds; each `unsafe`
//! block carries its argument.
#![no_std]
#![deny(missing_docs)]
#![deny(unsafe_op_in_unsafe_fn)]

#[cfg(m4_dsp)]
mod m4;
#[cfg(target_arch = "x86_64")]
mod x86;

/// Widest layer input the kernels take (shield-core's `MAX_WIDTH`).
pub const CAP: usize = 256;

/// Centred int8 activations (`x − in_zero`, integers in `[-255, 255]`) of `B` candidates, one
/// row of i16 per candidate, in the order this target's kernel reads them: `x₀, x₁, x₂, …` on
/// x86-64 (`vpmaddwd` multiplies neighbours), and `x₀, x₂, x₁, x₃, …` per group of four on the
/// Cortex-M4, so that the 32-bit words `(x₀, x₂)`, `(x₁, x₃)` pair with `SXTB16`'s unpacking of
/// four weight bytes into `(w₀, w₂)` and `(w₁, w₃)`. Rows are 32-byte aligned (word loads).
#[repr(C, align(32))]
pub struct Packed<const B: usize> {
    v: [[i16; CAP]; B],
}

/// Where input `j` sits in a row.
#[inline(always)]
const fn position(j: usize) -> usize {
    if cfg!(m4_dsp) {
        // 0 → 0, 1 → 2, 2 → 1, 3 → 3 within each group of four.
        (j & !3) | ((j & 1) << 1) | ((j >> 1) & 1)
    } else {
        j
    }
}

impl<const B: usize> Packed<B> {
    /// All zeros.
    pub const fn new() -> Self {
        Packed { v: [[0; CAP]; B] }
    }

    /// Fill inputs `0..n` from the `[j][b]` block layout of f32 values that are integers in
    /// `[-255, 255]` (shield-core's int8 block: exact in f32 and i16). The conversion goes
    /// through i32 (one `VCVT` on the Cortex-M4, where `as i16` from f32 costs three compares
    /// for its saturation); values outside `i16` would wrap, and never occur. Inputs from `n` on
    /// keep their values (the kernels read only `0..n`).
    #[inline]
    pub fn fill_from(&mut self, x: &[[f32; B]], n: usize) {
        for (j, xj) in x.iter().take(n.min(CAP)).enumerate() {
            let p = position(j);
            for (row, v) in self.v.iter_mut().zip(xj) {
                if let Some(d) = row.get_mut(p) {
                    *d = *v as i32 as i16;
                }
            }
        }
    }

    /// Set input `j` of candidate `b` (ignored when out of range).
    #[inline]
    pub fn set(&mut self, j: usize, b: usize, v: i16) {
        if let Some(d) = self.v.get_mut(b).and_then(|r| r.get_mut(position(j))) {
            *d = v;
        }
    }

    /// Input `j` of candidate `b` (0 when out of range).
    #[inline]
    pub fn get(&self, j: usize, b: usize) -> i16 {
        self.v
            .get(b)
            .and_then(|r| r.get(position(j)))
            .copied()
            .unwrap_or(0)
    }
}

impl<const B: usize> Default for Packed<B> {
    fn default() -> Self {
        Self::new()
    }
}

/// Whether int8 activations should stay [`Packed`] between int8 layers on this target: where
/// [`i8_layer_double`] has a kernel (x86-64, where it still needs AVX2 at run time, and the
/// Cortex-M4). Elsewhere the caller's own layout is as good. Either choice gives the same bits.
pub const KEEP_PACKED: bool = cfg!(any(target_arch = "x86_64", m4_dsp));

/// Whether [`i8_sums`] and [`f32_sums`] have an accelerated kernel on this machine.
pub fn accelerated() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        x86::has_avx2()
    }
    #[cfg(m4_dsp)]
    {
        true
    }
    #[cfg(not(any(target_arch = "x86_64", m4_dsp)))]
    {
        false
    }
}

/// The shapes every kernel checks before its first load: weights `[n_out][n_in]` of `elem`
/// bytes, inputs `j0 .. j0 + n` of each row.
#[inline]
#[allow(dead_code)] // unused on targets without an accelerated kernel
fn shapes_ok(w_len: usize, elem: usize, n_in: usize, n_out: usize, j0: usize, n: usize) -> bool {
    let need = n_in.checked_mul(n_out).and_then(|v| v.checked_mul(elem));
    matches!(need, Some(need) if w_len >= need)
        && j0.checked_add(n).is_some_and(|e| e <= n_in)
        && n <= CAP
}

/// int8 sums: for every channel `c < n_out`, `emit(c, s)` with
/// `s[b] = Σ_{j < n} w[c][j0 + j] · x_b[j]` (i8 weights, row-major `[n_out][n_in]`, times the
/// packed centred inputs), for all `B` candidates (lanes past the caller's are sums of zeros).
/// Returns `false`, having emitted nothing, when this machine has no accelerated kernel or the
/// shapes do not fit (`n > CAP`, `j0 + n > n_in`, `w` shorter than `n_in·n_out`): the caller
/// then runs its portable kernel.
pub fn i8_sums<const B: usize>(
    w: &[u8],
    n_in: usize,
    n_out: usize,
    j0: usize,
    n: usize,
    x: &Packed<B>,
    emit: &mut impl FnMut(usize, [i32; B]),
) -> bool {
    let _ = (w, n_in, n_out, j0, n, x, &emit);
    #[cfg(target_arch = "x86_64")]
    if shapes_ok(w.len(), 1, n_in, n_out, j0, n) && x86::has_avx2() {
        // SAFETY: AVX2 present and the shapes checked, the two conditions of `x86`'s argument.
        unsafe { x86::i8_avx2(w, n_in, n_out, j0, n, x, emit) };
        return true;
    }
    #[cfg(m4_dsp)]
    if shapes_ok(w.len(), 1, n_in, n_out, j0, n) {
        m4::i8_sums(w, n_in, n_out, j0, n, x, emit);
        return true;
    }
    false
}

/// f32 sums: for every channel `c < n_out`, `emit(c, acc)` with
/// `acc[b] = init(c) + w[c][j0]·x[0][b] + w[c][j0 + 1]·x[1][b] + …` over `j < x.len()`, added
/// left to right with a rounding after every multiply and every add (f32 LE weights, row-major
/// `[n_out][n_in]`). Bit-identical to the sequential reference. Returns `false`, having emitted
/// nothing, when this machine has no accelerated kernel or the shapes do not fit.
pub fn f32_sums<const B: usize>(
    w: &[u8],
    n_in: usize,
    n_out: usize,
    j0: usize,
    x: &[[f32; B]],
    init: &impl Fn(usize) -> f32,
    emit: &mut impl FnMut(usize, [f32; B]),
) -> bool {
    let _ = (w, n_in, n_out, j0, x, init, &emit);
    #[cfg(target_arch = "x86_64")]
    if shapes_ok(w.len(), 4, n_in, n_out, j0, x.len()) && x86::has_avx2() {
        // SAFETY: AVX2 (hence AVX) present and the shapes checked, as for `i8_sums`.
        unsafe { x86::f32_avx(w, n_in, n_out, j0, x, init, emit) };
        return true;
    }
    #[cfg(m4_fpu)]
    if shapes_ok(w.len(), 4, n_in, n_out, j0, x.len()) {
        m4::f32_sums(w, n_in, n_out, j0, x, init, emit);
        return true;
    }
    false
}

/// The output stage of a requantizing int8 layer for the `B` accumulators of one channel, with
/// TFLite-Micro's double rounding: `r = requantize(acc, q, shift)` (`shield_core::requant`),
/// then `clamp(r + out_zero, lo, 127) − out_zero` (the centred int8 output) as f32, into `out`.
/// Returns `false`, having written nothing, where there is no accelerated kernel (AVX2 only),
/// for `q < 0` (never in a parsed bundle) and for fewer than 8 lanes: the caller then runs the
/// scalar rule, which gives the same values.
pub fn requant_double_centred<const B: usize>(
    acc: &[i32; B],
    q: i32,
    shift: i8,
    out_zero: i8,
    lo: i32,
    out: &mut [f32; B],
) -> bool {
    let _ = (acc, q, shift, out_zero, lo, &out);
    #[cfg(target_arch = "x86_64")]
    if B >= 8 && q >= 0 && x86::has_avx2() {
        // SAFETY: AVX2 present (checked above).
        unsafe { x86::requant_lanes(acc, q, shift, out_zero, lo, out) };
        return true;
    }
    false
}

/// The output stage of a requantizing int8 layer with TFLite-Micro's double rounding, per
/// channel `c`: `r = requantize(acc, q[c], shift[c])` (`shield_core::requant`), then the centred
/// output `clamp(r + out_zero, lo, 127) − out_zero`.
#[derive(Clone, Copy, Debug)]
pub struct RequantDouble<'a> {
    /// `q` per channel, i32 LE (`≥ 0` in a parsed bundle).
    pub multiplier: &'a [u8],
    /// Shift per channel, i8 (in `[-31, 30]` in a parsed bundle; clamped there as the scalar
    /// rule does).
    pub shift: &'a [u8],
    /// Zero point of the output tensor.
    pub out_zero: i8,
    /// Lower clamp of `r + out_zero`: `out_zero` with ReLU, else −128.
    pub lo: i32,
}

/// Where the sums of an int8 layer start, per channel.
#[derive(Clone, Copy, Debug)]
pub enum I8Start<'a> {
    /// The layer's bias, i32 LE, one 4-byte word per channel (any alignment).
    Bias(&'a [u8]),
    /// Per-channel partial sums (bias included) over the inputs before `j0` (first-layer
    /// reuse).
    Partial(&'a [i32]),
}

impl I8Start<'_> {
    /// The start values as LE i32 words, if they cover `n` channels.
    #[allow(dead_code)] // unused on targets without a fused layer
    fn words(&self, n: usize) -> Option<*const u8> {
        match *self {
            I8Start::Bias(b) => (b.len() / 4 >= n).then_some(b.as_ptr()),
            I8Start::Partial(p) => (p.len() >= n).then_some(p.as_ptr().cast::<u8>()),
        }
    }
}

/// A whole requantizing int8 layer for the first `lanes` candidates of a block: for every
/// channel `c < n_out` and candidate `b < lanes`,
/// `y_b[c] = stage(start[c] + Σ_{j < n} w[c][j0 + j] · x_b[j])` with `stage` the double-rounding
/// output stage of `rq`, written as the next layer's centred i16 input (the sums, the
/// requantization and the packing all in registers: no i32 or f32 block in between). Candidates
/// `lanes..B` of `y` keep their values.
///
/// Returns `false`, having written nothing, when this machine has no such kernel (AVX2 or the
/// Cortex-M4's DSP extension), when `n_out` exceeds [`CAP`] or is not a multiple of 8 (x86-64)
/// or 4 (Cortex-M4), when a slice is too short for the shapes, and on x86-64 when a multiplier
/// is negative (never in a parsed bundle; the Cortex-M4 kernel takes any) and on the Cortex-M4
/// when `rq.lo` is neither −128 nor `out_zero` (the two values a layer has): the caller then
/// runs [`i8_sums`] or its portable loop with the scalar rule, which give the same values.
#[allow(clippy::too_many_arguments)]
pub fn i8_layer_double<const B: usize>(
    w: &[u8],
    n_in: usize,
    n_out: usize,
    j0: usize,
    n: usize,
    x: &Packed<B>,
    start: I8Start<'_>,
    rq: &RequantDouble<'_>,
    y: &mut Packed<B>,
    lanes: usize,
) -> bool {
    let _ = (w, n_in, n_out, j0, n, x, start, rq, &y, lanes);
    // The checks both kernels rely on: the shapes, `n_out ≤ CAP` and a multiple of `group` (a
    // power of two), and `n_out` channels in `start`, `shift` and `multiplier`.
    #[allow(dead_code)] // unused on targets without a fused layer
    let fits = |group: usize| {
        shapes_ok(w.len(), 1, n_in, n_out, j0, n)
            && n_out & (group - 1) == 0
            && n_out <= CAP
            && start.words(n_out).is_some()
            && rq.shift.len() >= n_out
            && rq.multiplier.len() >= 4 * n_out
    };
    #[cfg(target_arch = "x86_64")]
    if fits(8)
        && rq
            .multiplier
            .chunks_exact(4)
            .take(n_out)
            .all(|q| q[3] & 0x80 == 0)
        && x86::has_avx2()
    {
        let mut init = [0i32; CAP];
        for (c, d) in init.iter_mut().enumerate().take(n_out) {
            *d = match start {
                I8Start::Bias(b) => b
                    .get(4 * c..4 * c + 4)
                    .map_or(0, |v| i32::from_le_bytes([v[0], v[1], v[2], v[3]])),
                I8Start::Partial(p) => p.get(c).copied().unwrap_or(0),
            };
        }
        // SAFETY: AVX2 present, the shapes checked (`x86`'s argument), `n_out ≤ CAP` and a
        // multiple of 8, and `init`, `shift` and `multiplier` hold `n_out` channels.
        unsafe { x86::i8_layer_avx2(w, n_in, n_out, j0, n, x, &init, rq, y, lanes.min(B)) };
        return true;
    }
    #[cfg(m4_dsp)]
    if let (true, Some(init)) = (
        fits(4) && (rq.lo == -128 || rq.lo == i32::from(rq.out_zero)),
        start.words(n_out),
    ) {
        m4::i8_layer_double(w, n_in, n_out, j0, n, x, init, rq, y, lanes.min(B));
        return true;
    }
    false
}

/// [`f32_sums`] from a transposed copy of the weights: `panel[(g·n_in + j)·8 + l] =
/// w[8g + l][j]` for every whole group `g < n_out / 8` of eight channels and every input
/// `j < n_in` (the channels past the last whole group come from `w`, row-major as in
/// [`f32_sums`]). The same sums in the same order, bit for bit; the panel only saves the
/// kernel its in-register transposes. Returns `false`, having emitted nothing, when this machine
/// has no accelerated kernel or a slice is too short: the caller then runs [`f32_sums`] or its
/// portable loop on `w`.
#[allow(clippy::too_many_arguments)]
pub fn f32_sums_panel<const B: usize>(
    w: &[u8],
    panel: &[f32],
    n_in: usize,
    n_out: usize,
    j0: usize,
    x: &[[f32; B]],
    init: &impl Fn(usize) -> f32,
    emit: &mut impl FnMut(usize, [f32; B]),
) -> bool {
    let _ = (w, panel, n_in, n_out, j0, x, init, &emit);
    #[cfg(target_arch = "x86_64")]
    if shapes_ok(w.len(), 4, n_in, n_out, j0, x.len())
        && (n_out / 8)
            .checked_mul(8 * n_in)
            .is_some_and(|need| panel.len() >= need)
        && x86::has_avx2()
    {
        // SAFETY: AVX2 (hence AVX) present, the shapes checked, and the panel holds every
        // whole group's `n_in` inputs.
        unsafe { x86::f32_avx_panel(w, panel, n_in, n_out, j0, x, init, emit) };
        return true;
    }
    false
}

/// Where the sums of an f32 layer start, per channel.
#[derive(Clone, Copy, Debug)]
pub enum F32Start<'a> {
    /// The layer's bias, f32 LE, one 4-byte word per channel (any alignment).
    Bias(&'a [u8]),
    /// Per-channel partial sums over the inputs before `j0` (first-layer reuse).
    Partial(&'a [f32]),
}

/// A whole f32 layer for a block of `B` candidates: for every channel `c < n_out` and candidate
/// `b < B`, `y[c][b] = act(start[c] + w[c][j0]·x[0][b] + w[c][j0 + 1]·x[1][b] + …)` over
/// `j < x.len()`, added left to right with a rounding after every multiply and every add (the
/// order of [`f32_sums`]), `act` the ReLU `v > 0 ? v : +0.0` (negatives, `±0.0` and NaN give
/// `+0.0`) when `relu`, else the identity. The start values, the sums, the ReLU and the stores
/// all in one pass per tile of channels, with no call per channel.
///
/// Returns `false`, having written nothing, when this machine has no such kernel (the
/// Cortex-M4 with its FPU only), for `B > 2`, when the shapes do not fit (as [`f32_sums`]),
/// when `start` holds fewer than `n_out` channels or `y` fewer than `n_out` rows: the caller
/// then runs [`f32_sums`] or its portable loop with its own output stage, which give the same
/// values.
#[allow(clippy::too_many_arguments)]
pub fn f32_layer<const B: usize>(
    w: &[u8],
    n_in: usize,
    n_out: usize,
    j0: usize,
    x: &[[f32; B]],
    start: F32Start<'_>,
    relu: bool,
    y: &mut [[f32; B]],
) -> bool {
    let _ = (w, n_in, n_out, j0, x, start, relu, &y);
    #[cfg(m4_fpu)]
    {
        // The start values as bytes: f32 LE words either way (the M4 is little-endian).
        let init = match start {
            F32Start::Bias(b) => (b.len() / 4 >= n_out).then_some(b.as_ptr()),
            F32Start::Partial(p) => (p.len() >= n_out).then_some(p.as_ptr().cast::<u8>()),
        };
        if let Some(init) = init {
            if B <= 2 && shapes_ok(w.len(), 4, n_in, n_out, j0, x.len()) && y.len() >= n_out {
                m4::f32_layer(w, n_in, n_out, j0, x, init, relu, y);
                return true;
            }
        }
    }
    false
}
