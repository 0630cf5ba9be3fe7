//! x86-64 kernels: AVX2 for int8, AVX (no FMA) for f32, used only when `cpuid` says the CPU
//! and the OS support them (checked once, cached).
//!
//! Safety argument, for every `unsafe` below: (1) the `#[target_feature]` functions are only
//! entered after [`has_avx2`] returned `true` (AVX2 implies AVX, and the OS saves the YMM
//! state: XCR0 bits 1 and 2); (2) `lib.rs::shapes_ok` has checked `w.len() ≥ n_in·n_out·elem`,
//! `j0 + n ≤ n_in` and `n ≤ CAP`, so row `c < n_out` at input `j0 + j`, `j < n`, is inside `w`,
//! and `Packed` rows hold `CAP` i16; every raw load below reads such an element (unaligned loads
//! throughout: `loadu`, `read_unaligned`).

use core::arch::x86_64::*;
use core::sync::atomic::{AtomicU8, Ordering};

use crate::{Packed, CAP};

/// AVX2 usable (CPU and OS), detected once.
pub(crate) fn has_avx2() -> bool {
    static STATE: AtomicU8 = AtomicU8::new(0); // 0 unknown, 1 no, 2 yes
    match STATE.load(Ordering::Relaxed) {
        1 => false,
        2 => true,
        _ => {
            let yes = detect();
            STATE.store(if yes { 2 } else { 1 }, Ordering::Relaxed);
            yes
        }
    }
}

fn detect() -> bool {
    let max_leaf = __cpuid(0).eax;
    if max_leaf < 7 {
        return false;
    }
    let ecx1 = __cpuid(1).ecx;
    let (osxsave, avx) = (ecx1 & (1 << 27) != 0, ecx1 & (1 << 28) != 0);
    if !(osxsave && avx) {
        return false;
    }
    // SAFETY: OSXSAVE (CPUID.1:ECX bit 27) says the OS enabled XGETBV.
    let xcr0 = unsafe { xcr0() };
    let ymm_state = xcr0 & 0b110 == 0b110;
    let avx2 = __cpuid_count(7, 0).ebx & (1 << 5) != 0;
    ymm_state && avx2
}

#[target_feature(enable = "xsave")]
unsafe fn xcr0() -> u64 {
    // SAFETY: the caller checked OSXSAVE; this function's `xsave` feature is the intrinsic's.
    unsafe { _xgetbv(0) }
}

/// [`crate::i8_sums`] with AVX2.
///
/// # Safety
/// AVX2 available ([`has_avx2`]) and the shapes checked (`lib.rs::shapes_ok`).
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn i8_avx2<const B: usize>(
    w: &[u8],
    n_in: usize,
    n_out: usize,
    j0: usize,
    n: usize,
    x: &Packed<B>,
    emit: &mut impl FnMut(usize, [i32; B]),
) {
    let xs: [*const i16; B] = core::array::from_fn(|b| x.v[b].as_ptr());
    // SAFETY (all row pointers): row c < n_out starts at byte c·n_in, input j0 after it (2).
    let row = |c: usize| unsafe { w.as_ptr().add(c * n_in + j0) };
    let mut c = 0;
    // Many candidates: each group of four rows is widened to i16 once, for all candidate pairs.
    let mut wide = Wide([[0; CAP]; 4]);
    while c < n_out {
        let mut sums = [[0i32; B]; 4];
        let r = if c + 4 <= n_out { 4 } else { 1 };
        if r == 4 && B >= 4 {
            for (k, d) in wide.0.iter_mut().enumerate() {
                // SAFETY: (1); row c + k < n_out holds n weights from j0 (2), and n ≤ CAP.
                unsafe { widen_i8(row(c + k), d, n) };
            }
        }
        let wrows: [*const u8; 4] = core::array::from_fn(|k| wide.0[k].as_ptr().cast());
        let mut b = 0;
        while b < B {
            if r == 4 && b + 2 <= B && B >= 4 {
                // SAFETY: (1); the widened rows hold n weights; candidates b, b+1 < B.
                let t = unsafe { tile_i8::<4, 2, true>(&wrows, &[xs[b], xs[b + 1]], n) };
                for (s, tr) in sums.iter_mut().zip(t) {
                    s[b] = tr[0];
                    s[b + 1] = tr[1];
                }
                b += 2;
            } else if r == 4 && b + 2 <= B {
                // SAFETY: (1), (2): rows c..c+4 exist, candidates b, b+1 < B.
                let t = unsafe {
                    tile_i8::<4, 2, false>(
                        &core::array::from_fn(row_at(c, &row)),
                        &[xs[b], xs[b + 1]],
                        n,
                    )
                };
                for (s, tr) in sums.iter_mut().zip(t) {
                    s[b] = tr[0];
                    s[b + 1] = tr[1];
                }
                b += 2;
            } else if r == 4 {
                // SAFETY: as above, candidate b < B.
                let t = unsafe {
                    tile_i8::<4, 1, false>(&core::array::from_fn(row_at(c, &row)), &[xs[b]], n)
                };
                for (s, tr) in sums.iter_mut().zip(t) {
                    s[b] = tr[0];
                }
                b += 1;
            } else {
                // SAFETY: as above, row c < n_out, candidate b < B.
                let t = unsafe { tile_i8::<1, 1, false>(&[row(c)], &[xs[b]], n) };
                sums[0][b] = t[0][0];
                b += 1;
            }
        }
        for (k, s) in sums.iter().take(r).enumerate() {
            emit(c + k, *s);
        }
        c += r;
    }
}

/// The first `n` i8 weights at `src` sign-extended into `dst`, 16 at a time (`vpmovsxbw`).
///
/// # Safety
/// AVX2 available; `src` readable for `n` bytes; `n ≤ CAP` (the stores stay in `dst`).
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn widen_i8(src: *const u8, dst: &mut [i16; CAP], n: usize) {
    let n = n.min(CAP);
    let mut j = 0;
    while j + 16 <= n {
        // SAFETY: j + 16 ≤ n: inside `src` (contract) and inside `dst` (n ≤ CAP).
        unsafe {
            let v = _mm256_cvtepi8_epi16(_mm_loadu_si128(src.add(j).cast()));
            _mm256_storeu_si256(dst.as_mut_ptr().add(j).cast(), v);
        }
        j += 16;
    }
    for (k, d) in dst.iter_mut().enumerate().take(n).skip(j) {
        // SAFETY: k < n (contract).
        *d = i16::from(unsafe { *src.add(k) } as i8);
    }
}

/// Four rows of i8 weights widened to i16.
#[repr(C, align(32))]
struct Wide([[i16; CAP]; 4]);

/// Row pointers `c, c + 1, …` for `core::array::from_fn`.
#[inline(always)]
fn row_at<'r>(c: usize, row: &'r impl Fn(usize) -> *const u8) -> impl Fn(usize) -> *const u8 + 'r {
    move |k| row(c + k)
}

/// `R` rows × `C` candidates of `Σ_{j<n} w[j]·x[j]`: 16 inputs per step, weights sign-extended
/// to i16 (`vpmovsxbw`), `vpmaddwd` (exact: |w·x| ≤ 127·255, a pair sum fits i32) into i32
/// lanes, reduced at the end; the last `n mod 16` inputs one by one.
///
/// With `WIDE` the rows are i16 weights already sign-extended (a group's rows widened once and
/// used by every candidate pair), else i8.
///
/// # Safety
/// AVX2 available; every `rows[r]` readable for `n` weights, every `xs[b]` for `n` i16.
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn tile_i8<const R: usize, const C: usize, const WIDE: bool>(
    rows: &[*const u8; R],
    xs: &[*const i16; C],
    n: usize,
) -> [[i32; C]; R] {
    let mut acc = [[_mm256_setzero_si256(); C]; R];
    let mut j = 0;
    while j + 16 <= n {
        let mut wv = [_mm256_setzero_si256(); R];
        for (v, r) in wv.iter_mut().zip(rows) {
            // SAFETY: j + 16 <= n: inside the row (function contract).
            *v = if WIDE {
                unsafe { _mm256_loadu_si256(r.cast::<i16>().add(j).cast()) }
            } else {
                _mm256_cvtepi8_epi16(unsafe { _mm_loadu_si128(r.add(j).cast()) })
            };
        }
        for (b, xb) in xs.iter().enumerate() {
            // SAFETY: as above.
            let xv = unsafe { _mm256_loadu_si256(xb.add(j).cast()) };
            for (a, wr) in acc.iter_mut().zip(&wv) {
                a[b] = _mm256_add_epi32(a[b], _mm256_madd_epi16(*wr, xv));
            }
        }
        j += 16;
    }
    let mut out = [[0i32; C]; R];
    for (o, a) in out.iter_mut().zip(&acc) {
        for (ob, ab) in o.iter_mut().zip(a) {
            *ob = hsum(*ab);
        }
    }
    while j < n {
        for (o, r) in out.iter_mut().zip(rows) {
            // SAFETY: j < n (function contract).
            let wj = if WIDE {
                i32::from(unsafe { *r.cast::<i16>().add(j) })
            } else {
                i32::from(unsafe { *r.add(j) } as i8)
            };
            for (ob, xb) in o.iter_mut().zip(xs) {
                // SAFETY: j < n.
                *ob = ob.wrapping_add(wj * i32::from(unsafe { *xb.add(j) }));
            }
        }
        j += 1;
    }
    out
}

#[target_feature(enable = "avx2")]
#[inline]
fn hsum(v: __m256i) -> i32 {
    let s = _mm_add_epi32(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v));
    let s = _mm_add_epi32(s, _mm_shuffle_epi32::<0b01_00_11_10>(s));
    let s = _mm_add_epi32(s, _mm_shuffle_epi32::<0b10_11_00_01>(s));
    _mm_cvtsi128_si32(s)
}

/// Eight channels in the lanes of a `__m256`, one accumulator per candidate, and each lane one
/// (channel, candidate) sum in the reference's order: `acc ← acc + t·x` with `vmulps` then
/// `vaddps`, for `j` ascending, where lane `l` of `t` is `w[c + l][j]`. The weights are
/// transposed 8×8 in registers. Few candidates (`B ≤ 4`): the transposed tile stays in
/// registers and `G = 4/B` groups of eight channels run side by side (independent add chains:
/// one chain is bound by `vaddps`' latency). Many candidates: a whole group's weights are first
/// transposed into a stack panel (8 KiB), then every input is one panel load reused by all `B`
/// accumulators, which then fit in registers.
///
/// # Safety
/// AVX available (implied by [`has_avx2`]) and the shapes checked (`lib.rs::shapes_ok`).
#[target_feature(enable = "avx")]
pub(crate) unsafe fn f32_avx<const B: usize>(
    w: &[u8],
    n_in: usize,
    n_out: usize,
    j0: usize,
    x: &[[f32; B]],
    init: &impl Fn(usize) -> f32,
    emit: &mut impl FnMut(usize, [f32; B]),
) {
    // SAFETY (all row pointers): row c < n_out, input j0 is inside w (2); f32 LE = x86 order.
    let row = |c: usize| unsafe { w.as_ptr().add(4 * (c * n_in + j0)).cast::<f32>() };
    let mut c = 0;
    if B > 4 {
        let mut panel = Panel([[0.0; 8]; CAP]);
        while c + 8 <= n_out {
            // SAFETY: rows c..c+8 < n_out, x.len() <= CAP inputs each (2).
            let acc = unsafe {
                group_panel(
                    &core::array::from_fn(|l| row(c + l)),
                    x,
                    init_at(c, init),
                    &mut panel,
                )
            };
            emit_group(c, &acc, emit);
            c += 8;
        }
    } else {
        const G: usize = 4;
        while c + 8 * G <= n_out && B == 1 {
            // SAFETY: rows c..c+32 < n_out (2).
            let rows: [*const f32; 8 * G] = core::array::from_fn(|l| row(c + l));
            let accs = unsafe {
                groups_regs::<B, G>(
                    &rows,
                    x,
                    &core::array::from_fn(|g| init_at(c + 8 * g, init)),
                )
            };
            for (g, acc) in accs.iter().enumerate() {
                emit_group(c + 8 * g, acc, emit);
            }
            c += 8 * G;
        }
        while c + 16 <= n_out && B == 2 {
            // SAFETY: rows c..c+16 < n_out (2).
            let rows: [*const f32; 16] = core::array::from_fn(|l| row(c + l));
            let accs = unsafe {
                groups_regs::<B, 2>(
                    &rows,
                    x,
                    &core::array::from_fn(|g| init_at(c + 8 * g, init)),
                )
            };
            for (g, acc) in accs.iter().enumerate() {
                emit_group(c + 8 * g, acc, emit);
            }
            c += 16;
        }
        while c + 8 <= n_out {
            // SAFETY: rows c..c+8 < n_out (2).
            let rows: [*const f32; 8] = core::array::from_fn(|l| row(c + l));
            let [acc] = unsafe { groups_regs::<B, 1>(&rows, x, &[init_at(c, init)]) };
            emit_group(c, &acc, emit);
            c += 8;
        }
    }
    // SAFETY: rows c..n_out < n_out hold x.len() inputs from j0 (2).
    unsafe { scalar_rows(&row, c..n_out, x, init, emit) };
}

/// The channels `rows` one at a time in scalar code (those past the last whole group of
/// eight), in the reference's order: `acc ← init(c)`, then `acc ← acc + w·x` for `j` ascending.
///
/// # Safety
/// `row(c)` readable for `x.len()` floats for every `c` in `rows`.
#[inline(always)]
unsafe fn scalar_rows<const B: usize>(
    row: &impl Fn(usize) -> *const f32,
    rows: core::ops::Range<usize>,
    x: &[[f32; B]],
    init: &impl Fn(usize) -> f32,
    emit: &mut impl FnMut(usize, [f32; B]),
) {
    for c in rows {
        let r = row(c);
        let mut a = [init(c); B];
        for (j, xj) in x.iter().enumerate() {
            // SAFETY: j < x.len(), inside row c (function contract).
            let wj = unsafe { r.add(j).read_unaligned() };
            for (v, xb) in a.iter_mut().zip(xj) {
                *v += wj * xb;
            }
        }
        emit(c, a);
    }
}

/// [`crate::f32_sums_panel`] with AVX: the weights of eight channels at one input are one
/// aligned-free load from the transposed panel, so no transpose runs; otherwise as
/// [`f32_avx`] (few candidates: four groups side by side, independent add chains; many: one
/// group at a time, all `B` accumulators in registers). Channels past the last whole group
/// come from `w`.
///
/// # Safety
/// AVX available and the shapes checked (`lib.rs::shapes_ok`); `panel.len() ≥ (n_out/8)·8·n_in`.
#[target_feature(enable = "avx")]
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn f32_avx_panel<const B: usize>(
    w: &[u8],
    panel: &[f32],
    n_in: usize,
    n_out: usize,
    j0: usize,
    x: &[[f32; B]],
    init: &impl Fn(usize) -> f32,
    emit: &mut impl FnMut(usize, [f32; B]),
) {
    // SAFETY (all group pointers): group g < n_out/8 holds n_in·8 floats from g·n_in·8, and
    // inputs j0 + j < n_in (2), by the contract.
    let grp = |g: usize| unsafe { panel.as_ptr().add((g * n_in + j0) * 8) };
    let groups = n_out / 8;
    let mut g = 0;
    if B <= 4 {
        while g + 4 <= groups {
            let ps: [*const f32; 4] = core::array::from_fn(|k| grp(g + k));
            let mut acc: [[__m256; B]; 4] = core::array::from_fn(|k| {
                let i = init_at(8 * (g + k), init);
                // SAFETY: an 8-float array.
                [unsafe { _mm256_loadu_ps(i.as_ptr()) }; B]
            });
            for (j, xj) in x.iter().enumerate() {
                for (a, p) in acc.iter_mut().zip(&ps) {
                    // SAFETY: input j < x.len() of this group (contract).
                    let t = unsafe { _mm256_loadu_ps(p.add(8 * j)) };
                    for (v, xb) in a.iter_mut().zip(xj) {
                        *v = _mm256_add_ps(*v, _mm256_mul_ps(t, _mm256_set1_ps(*xb)));
                    }
                }
            }
            for (k, a) in acc.iter().enumerate() {
                emit_group(8 * (g + k), a, emit);
            }
            g += 4;
        }
    }
    // Many candidates: two groups at a time, five candidates per pass, each broadcast input
    // feeding both groups (a broadcast from memory costs a vector slot on this machine; with
    // two groups the passes measured 8–10 % faster than one group with all `B` candidates,
    // and than four groups with two).
    const PG: usize = 2;
    const PC: usize = 5;
    while B > 4 && g + PG <= groups {
        let ps: [*const f32; PG] = core::array::from_fn(|k| grp(g + k));
        let inits: [[f32; 8]; PG] = core::array::from_fn(|k| init_at(8 * (g + k), init));
        let mut acc = [[_mm256_setzero_ps(); B]; PG];
        let mut b0 = 0;
        while b0 < B {
            // SAFETY: the groups hold x.len() inputs (contract).
            unsafe {
                match (B - b0).min(PC) {
                    1 => pass2::<B, 1, PG>(&ps, x, b0, &inits, &mut acc),
                    2 => pass2::<B, 2, PG>(&ps, x, b0, &inits, &mut acc),
                    3 => pass2::<B, 3, PG>(&ps, x, b0, &inits, &mut acc),
                    4 => pass2::<B, 4, PG>(&ps, x, b0, &inits, &mut acc),
                    _ => pass2::<B, 5, PG>(&ps, x, b0, &inits, &mut acc),
                }
            }
            b0 += PC;
        }
        for (k, a) in acc.iter().enumerate() {
            emit_group(8 * (g + k), a, emit);
        }
        g += PG;
    }
    while g < groups {
        let p = grp(g);
        let i = init_at(8 * g, init);
        // SAFETY: an 8-float array.
        let mut acc = [unsafe { _mm256_loadu_ps(i.as_ptr()) }; B];
        for (j, xj) in x.iter().enumerate() {
            // SAFETY: input j < x.len() of this group (contract).
            let t = unsafe { _mm256_loadu_ps(p.add(8 * j)) };
            for (v, xb) in acc.iter_mut().zip(xj) {
                *v = _mm256_add_ps(*v, _mm256_mul_ps(t, _mm256_set1_ps(*xb)));
            }
        }
        emit_group(8 * g, &acc, emit);
        g += 1;
    }
    // SAFETY (row pointers): row c < n_out, input j0 is inside w (2).
    let row = |c: usize| unsafe { w.as_ptr().add(4 * (c * n_in + j0)).cast::<f32>() };
    // SAFETY: rows 8·groups..n_out < n_out hold x.len() inputs from j0 (2).
    unsafe { scalar_rows(&row, 8 * groups..n_out, x, init, emit) };
}

/// Candidates `b0..b0 + K` (those below `B`) of `G` panel groups: `acc[g][b] = init[g] +
/// Σ_j panel_g[j]·x[j][b]`, `j` ascending, `vmulps` then `vaddps`, one broadcast per (input,
/// candidate) shared by the groups.
///
/// # Safety
/// AVX; both `ps[g]` readable for `8·x.len()` floats.
#[target_feature(enable = "avx")]
#[inline]
unsafe fn pass2<const B: usize, const K: usize, const G: usize>(
    ps: &[*const f32; G],
    x: &[[f32; B]],
    b0: usize,
    init: &[[f32; 8]; G],
    acc: &mut [[__m256; B]; G],
) {
    // SAFETY: 8-float arrays.
    let iv = init.map(|i| unsafe { _mm256_loadu_ps(i.as_ptr()) });
    let mut a = iv.map(|v| [v; K]);
    for (j, xj) in x.iter().enumerate() {
        // SAFETY: input j < x.len() of every group (function contract).
        let t = ps.map(|p| unsafe { _mm256_loadu_ps(p.add(8 * j)) });
        for k in 0..K {
            let xv = _mm256_set1_ps(xj.get(b0 + k).copied().unwrap_or(0.0));
            for (ag, tg) in a.iter_mut().zip(&t) {
                ag[k] = _mm256_add_ps(ag[k], _mm256_mul_ps(*tg, xv));
            }
        }
    }
    for (ag, dg) in a.iter().zip(acc.iter_mut()) {
        for (k, v) in ag.iter().enumerate() {
            if let Some(d) = dg.get_mut(b0 + k) {
                *d = *v;
            }
        }
    }
}

/// A group's weights transposed: `panel[j][l] = w[c + l][j]`.
#[repr(C, align(32))]
struct Panel([[f32; 8]; CAP]);

/// Initial values of channels `c..c + 8`.
#[inline(always)]
fn init_at(c: usize, init: &impl Fn(usize) -> f32) -> [f32; 8] {
    core::array::from_fn(|l| init(c + l))
}

/// Hand a group's accumulators (lane `l` = channel `c + l`) to `emit`, channel by channel.
#[target_feature(enable = "avx")]
#[inline]
fn emit_group<const B: usize>(c: usize, acc: &[__m256; B], emit: &mut impl FnMut(usize, [f32; B])) {
    let mut lanes = [[0.0f32; 8]; B];
    for (d, a) in lanes.iter_mut().zip(acc) {
        // SAFETY: an 8-float array.
        unsafe { _mm256_storeu_ps(d.as_mut_ptr(), *a) };
    }
    for (l, ch) in (c..c + 8).enumerate() {
        let mut v = [0.0f32; B];
        for (d, lane) in v.iter_mut().zip(&lanes) {
            *d = lane[l];
        }
        emit(ch, v);
    }
}

/// Weights `j..j + 8` of eight rows, transposed (lane `l` of output `k` = `rows[l][j + k]`).
///
/// # Safety
/// AVX; every `rows[l]` readable at `j..j + 8`.
#[target_feature(enable = "avx")]
#[inline]
unsafe fn tile8(rows: &[*const f32], j: usize) -> [__m256; 8] {
    let mut r = [_mm256_setzero_ps(); 8];
    for (v, p) in r.iter_mut().zip(rows) {
        // SAFETY: function contract.
        *v = unsafe { _mm256_loadu_ps(p.add(j)) };
    }
    transpose8(r)
}

/// `G` groups of eight channels, `B ≤ 4` candidates, the transposed tile in registers.
///
/// # Safety
/// AVX; `rows` holds `8·G` row pointers, each readable for `x.len() ≤ CAP` floats.
#[target_feature(enable = "avx")]
#[inline]
unsafe fn groups_regs<const B: usize, const G: usize>(
    rows: &[*const f32],
    x: &[[f32; B]],
    init: &[[f32; 8]; G],
) -> [[__m256; B]; G] {
    let mut acc = [[_mm256_setzero_ps(); B]; G];
    for (ag, ig) in acc.iter_mut().zip(init) {
        // SAFETY: an 8-float array.
        *ag = [unsafe { _mm256_loadu_ps(ig.as_ptr()) }; B];
    }
    let mut j = 0;
    for xt in x.chunks_exact(8) {
        // All G tiles first, then input by input across the groups: the G add chains
        // interleave (one chain alone waits on `vaddps`' latency).
        let mut t = [[_mm256_setzero_ps(); 8]; G];
        for (tg, rg) in t.iter_mut().zip(rows.chunks_exact(8)) {
            // SAFETY: 8 rows of this tile, j + 8 <= x.len() (function contract).
            *tg = unsafe { tile8(rg, j) };
        }
        for (k, xk) in xt.iter().enumerate() {
            for (ag, tg) in acc.iter_mut().zip(&t) {
                for (a, xb) in ag.iter_mut().zip(xk) {
                    *a = _mm256_add_ps(*a, _mm256_mul_ps(tg[k], _mm256_set1_ps(*xb)));
                }
            }
        }
        j += 8;
    }
    for xk in x.get(j..).unwrap_or(&[]) {
        for (g, ag) in acc.iter_mut().enumerate() {
            // SAFETY: j < x.len() (function contract).
            let wl: [f32; 8] =
                core::array::from_fn(|l| unsafe { rows[8 * g + l].add(j).read_unaligned() });
            // SAFETY: an 8-float array.
            let tk = unsafe { _mm256_loadu_ps(wl.as_ptr()) };
            for (a, xb) in ag.iter_mut().zip(xk) {
                *a = _mm256_add_ps(*a, _mm256_mul_ps(tk, _mm256_set1_ps(*xb)));
            }
        }
        j += 1;
    }
    acc
}

/// One group of eight channels, any `B`: transpose the group's weights into `panel`, then one
/// panel load per input for all `B` accumulators.
///
/// # Safety
/// AVX; every `rows[l]` readable for `x.len() ≤ CAP` floats.
#[target_feature(enable = "avx")]
#[inline]
unsafe fn group_panel<const B: usize>(
    rows: &[*const f32; 8],
    x: &[[f32; B]],
    init: [f32; 8],
    panel: &mut Panel,
) -> [__m256; B] {
    let n = x.len().min(CAP);
    let mut j = 0;
    for dst in panel.0.chunks_exact_mut(8).take(n / 8) {
        // SAFETY: j + 8 <= n (function contract).
        let t = unsafe { tile8(rows, j) };
        for (d, tk) in dst.iter_mut().zip(t) {
            // SAFETY: an 8-float array.
            unsafe { _mm256_storeu_ps(d.as_mut_ptr(), tk) };
        }
        j += 8;
    }
    for (k, d) in panel.0.iter_mut().enumerate().take(n).skip(j) {
        for (l, v) in d.iter_mut().enumerate() {
            // SAFETY: k < n (function contract).
            *v = unsafe { rows[l].add(k).read_unaligned() };
        }
    }
    // SAFETY: an 8-float array.
    let mut acc = [unsafe { _mm256_loadu_ps(init.as_ptr()) }; B];
    for (p, xk) in panel.0.iter().zip(x) {
        // SAFETY: an 8-float array.
        let tk = unsafe { _mm256_loadu_ps(p.as_ptr()) };
        for (a, xb) in acc.iter_mut().zip(xk) {
            *a = _mm256_add_ps(*a, _mm256_mul_ps(tk, _mm256_set1_ps(*xb)));
        }
    }
    acc
}

/// 8×8 transpose: output `k` lane `l` = input `l` lane `k` (unpack, shuffle, 128-bit permute).
#[target_feature(enable = "avx")]
#[inline]
fn transpose8(r: [__m256; 8]) -> [__m256; 8] {
    let t0 = _mm256_unpacklo_ps(r[0], r[1]);
    let t1 = _mm256_unpackhi_ps(r[0], r[1]);
    let t2 = _mm256_unpacklo_ps(r[2], r[3]);
    let t3 = _mm256_unpackhi_ps(r[2], r[3]);
    let t4 = _mm256_unpacklo_ps(r[4], r[5]);
    let t5 = _mm256_unpackhi_ps(r[4], r[5]);
    let t6 = _mm256_unpacklo_ps(r[6], r[7]);
    let t7 = _mm256_unpackhi_ps(r[6], r[7]);
    let s0 = _mm256_shuffle_ps::<0x44>(t0, t2);
    let s1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
    let s2 = _mm256_shuffle_ps::<0x44>(t1, t3);
    let s3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
    let s4 = _mm256_shuffle_ps::<0x44>(t4, t6);
    let s5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
    let s6 = _mm256_shuffle_ps::<0x44>(t5, t7);
    let s7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
    [
        _mm256_permute2f128_ps::<0x20>(s0, s4),
        _mm256_permute2f128_ps::<0x20>(s1, s5),
        _mm256_permute2f128_ps::<0x20>(s2, s6),
        _mm256_permute2f128_ps::<0x20>(s3, s7),
        _mm256_permute2f128_ps::<0x31>(s0, s4),
        _mm256_permute2f128_ps::<0x31>(s1, s5),
        _mm256_permute2f128_ps::<0x31>(s2, s6),
        _mm256_permute2f128_ps::<0x31>(s3, s7),
    ]
}

/// TFLite-Micro double-rounding requantization of eight accumulators sharing one channel's
/// multiplier `q ≥ 0` and `shift` (the scalar rule: `shield_core::requant::requantize`,
/// docs/bundle-v1.md 6.4), then `+ out_zero`, clamp to `[lo, 127]`, `− out_zero`, as f32.
///
/// Lane by lane the same integer steps as the scalar rule: `a = acc·2^left` wrapping
/// (`vpsllvd`); `p = a·q` exact in 64 bits (`vpmuldq` on the even and the odd lanes);
/// `h = trunc((p + nudge)/2³¹)`, where truncation toward zero is `(t + (t < 0 ? 2³¹ − 1 : 0)) >> 31`
/// and the low 32 bits of that shift are the same for a logical shift (the quotient fits i32);
/// then the rounding divide by `2^right`. The saturating `+ out_zero` of the scalar rule is
/// exact here after clamping `r` to `±1000` first, which cannot change the clamped result
/// (`|out_zero| ≤ 128`).
///
/// # Safety
/// AVX2 available ([`has_avx2`]).
#[target_feature(enable = "avx2")]
#[inline]
pub(crate) unsafe fn requant8(acc: [i32; 8], q: i32, shift: i8, out_zero: i8, lo: i32) -> [f32; 8] {
    let shift = i32::from(shift).clamp(-31, 30);
    let (left, right) = (shift.max(0), (-shift).max(0));
    // Built lane by lane, not loaded: the sums were just stored one by one, and a 256-bit load
    // of them would wait on store forwarding.
    let [a0, a1, a2, a3, a4, a5, a6, a7] = acc;
    let x = _mm256_setr_epi32(a0, a1, a2, a3, a4, a5, a6, a7);
    let a = _mm256_sllv_epi32(x, _mm256_set1_epi32(left));
    let qv = _mm256_set1_epi64x(i64::from(q));
    let zero = _mm256_setzero_si256();
    let even = high31(_mm256_mul_epi32(a, qv));
    let odd = high31(_mm256_mul_epi32(_mm256_srli_epi64::<32>(a), qv));
    let h = _mm256_blend_epi32::<0b1010_1010>(even, _mm256_slli_epi64::<32>(odd));
    let mask = ((1i64 << right) - 1) as i32;
    let rem = _mm256_and_si256(h, _mm256_set1_epi32(mask));
    // thr = (mask >> 1) + (h < 0): cmpgt gives −1 where true.
    let thr = _mm256_sub_epi32(_mm256_set1_epi32(mask >> 1), _mm256_cmpgt_epi32(zero, h));
    let shifted = _mm256_sra_epi32(h, _mm_cvtsi32_si128(right));
    let r = _mm256_sub_epi32(shifted, _mm256_cmpgt_epi32(rem, thr));
    let r = _mm256_min_epi32(
        _mm256_max_epi32(r, _mm256_set1_epi32(-1000)),
        _mm256_set1_epi32(1000),
    );
    let oz = _mm256_set1_epi32(i32::from(out_zero));
    let v = _mm256_add_epi32(r, oz);
    let v = _mm256_min_epi32(
        _mm256_max_epi32(v, _mm256_set1_epi32(lo)),
        _mm256_set1_epi32(127),
    );
    let c = _mm256_cvtepi32_ps(_mm256_sub_epi32(v, oz));
    let mut out = [0.0f32; 8];
    // SAFETY: an 8-float array.
    unsafe { _mm256_storeu_ps(out.as_mut_ptr(), c) };
    out
}

/// `trunc((p + nudge) / 2³¹)` per 64-bit lane, in the low 32 bits (nudge `2³⁰` for `p ≥ 0`,
/// `1 − 2³⁰` below): [`requant8`]'s rounding doubling high multiply.
#[target_feature(enable = "avx2")]
#[inline]
fn high31(p: __m256i) -> __m256i {
    let zero = _mm256_setzero_si256();
    let nudge = _mm256_blendv_epi8(
        _mm256_set1_epi64x(1 << 30),
        _mm256_set1_epi64x(1 - (1 << 30)),
        _mm256_cmpgt_epi64(zero, p),
    );
    let t = _mm256_add_epi64(p, nudge);
    let t = _mm256_add_epi64(
        t,
        _mm256_and_si256(
            _mm256_cmpgt_epi64(zero, t),
            _mm256_set1_epi64x((1 << 31) - 1),
        ),
    );
    _mm256_srli_epi64::<31>(t)
}

/// [`requant8`] over all `B` lanes, eight at a time (the last group padded), inlined into one
/// AVX2 function.
///
/// # Safety
/// AVX2 available ([`has_avx2`]).
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn requant_lanes<const B: usize>(
    acc: &[i32; B],
    q: i32,
    shift: i8,
    out_zero: i8,
    lo: i32,
    out: &mut [f32; B],
) {
    for (a, o) in acc.chunks(8).zip(out.chunks_mut(8)) {
        let mut lanes = [0i32; 8];
        for (d, s) in lanes.iter_mut().zip(a) {
            *d = *s;
        }
        // SAFETY: AVX2 (function contract).
        let r = unsafe { requant8(lanes, q, shift, out_zero, lo) };
        for (d, s) in o.iter_mut().zip(r) {
            *d = s;
        }
    }
}

/// [`crate::i8_layer_double`] with AVX2: tiles of eight (channel, candidate) sums, reduced into
/// one register whose lanes are the tile's outputs, the bias (or first-layer partial) added and
/// the double-rounding requantization run lane by lane with each lane's own multiplier and
/// shift ([`requant_lanes_v`]), then packed to i16 and stored as the next layer's input.
///
/// One candidate: eight channels per tile, their i8 rows sign-extended as they are loaded
/// (each weight is used once). More: four channels by two candidates per tile, the group's four
/// rows sign-extended once into a stack buffer and used by every candidate pair (an odd last
/// candidate runs as a pair with itself and stores one half).
///
/// # Safety
/// AVX2 available ([`has_avx2`]); the shapes checked (`lib.rs::shapes_ok`); `n_out ≤ CAP` and a
/// multiple of 8; `init.len() ≥ n_out`, `rq.shift.len() ≥ n_out`,
/// `rq.multiplier.len() ≥ 4·n_out`; `lanes ≤ B`.
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn i8_layer_avx2<const B: usize>(
    w: &[u8],
    n_in: usize,
    n_out: usize,
    j0: usize,
    n: usize,
    x: &Packed<B>,
    init: &[i32],
    rq: &crate::RequantDouble<'_>,
    y: &mut Packed<B>,
    lanes: usize,
) {
    let xs: [*const i16; B] = core::array::from_fn(|b| x.v[b].as_ptr());
    // SAFETY (all row pointers): row c < n_out starts at byte c·n_in, input j0 after it (2).
    let row = |c: usize| unsafe { w.as_ptr().add(c * n_in + j0) };
    let oz = i32::from(rq.out_zero);
    let (q, sh, ini) = (rq.multiplier.as_ptr(), rq.shift.as_ptr(), init.as_ptr());
    if lanes == 1 {
        let mut c = 0;
        while c + 8 <= n_out {
            let rows: [*const u8; 8] = core::array::from_fn(|k| row(c + k));
            // SAFETY: (1); rows c..c+8 < n_out hold n weights from j0 (2); candidate 0 < B.
            let s = unsafe { tile_sums::<8, 1, false>(&rows, &[xs[0]], n) };
            // SAFETY: channels c..c+8 ≤ n_out: inside `init` (n_out i32), `multiplier`
            // (4·n_out bytes) and `shift` (n_out bytes), by the contract.
            let (i0, qv, sv) = unsafe {
                (
                    _mm256_loadu_si256(ini.add(c).cast()),
                    _mm256_loadu_si256(q.add(4 * c).cast()),
                    _mm256_cvtepi8_epi32(_mm_loadl_epi64(sh.add(c).cast())),
                )
            };
            let r = requant_lanes_v(_mm256_add_epi32(s, i0), qv, sv, oz, rq.lo);
            let p = _mm_packs_epi32(_mm256_castsi256_si128(r), _mm256_extracti128_si256::<1>(r));
            // SAFETY: channels c..c+8 ≤ n_out ≤ CAP of candidate 0's row.
            unsafe { _mm_storeu_si128(y.v[0].as_mut_ptr().add(c).cast(), p) };
            c += 8;
        }
        return;
    }
    let mut wide = Wide([[0; CAP]; 4]);
    let widen = lanes >= 3;
    let mut c = 0;
    while c + 4 <= n_out {
        let rows: [*const u8; 4] = if widen {
            for (k, d) in wide.0.iter_mut().enumerate() {
                // SAFETY: (1); row c + k < n_out holds n weights from j0 (2), and n ≤ CAP.
                unsafe { widen_i8(row(c + k), d, n) };
            }
            core::array::from_fn(|k| wide.0[k].as_ptr().cast())
        } else {
            core::array::from_fn(|k| row(c + k))
        };
        // SAFETY: channels c..c+4 ≤ n_out, inside `init`, `multiplier` and `shift` (contract);
        // the 4-byte shift read is unaligned.
        let (i0, qv, sv) = unsafe {
            let s4 = sh.add(c).cast::<i32>().read_unaligned();
            (
                _mm256_broadcastsi128_si256(_mm_loadu_si128(ini.add(c).cast())),
                _mm256_broadcastsi128_si256(_mm_loadu_si128(q.add(4 * c).cast())),
                _mm256_broadcastsi128_si256(_mm_cvtepi8_epi32(_mm_cvtsi32_si128(s4))),
            )
        };
        let mut b = 0;
        while b < lanes {
            let b1 = if b + 1 < lanes { b + 1 } else { b };
            // SAFETY: (1); the rows hold n weights (widened: i16), candidates b, b1 < lanes ≤ B.
            let s = unsafe {
                if widen {
                    tile_sums::<4, 2, true>(&rows, &[xs[b], xs[b1]], n)
                } else {
                    tile_sums::<4, 2, false>(&rows, &[xs[b], xs[b1]], n)
                }
            };
            let r = requant_lanes_v(_mm256_add_epi32(s, i0), qv, sv, oz, rq.lo);
            let p = _mm256_packs_epi32(r, r);
            // SAFETY: channels c..c+4 ≤ n_out ≤ CAP of rows b, b1 < B.
            unsafe {
                _mm_storel_epi64(y.v[b].as_mut_ptr().add(c).cast(), _mm256_castsi256_si128(p));
                if b1 != b {
                    _mm_storel_epi64(
                        y.v[b1].as_mut_ptr().add(c).cast(),
                        _mm256_extracti128_si256::<1>(p),
                    );
                }
            }
            b += 2;
        }
        c += 4;
    }
}

/// `R` rows × `C` candidates (`R·C = 8`) of `Σ_{j<n} w[j]·x[j]`, reduced into one register:
/// lane `b·R + r` is row `r`, candidate `b`. 16 inputs per step (`vpmaddwd` into i32 lanes,
/// exact), a `vphaddd` tree at the end, the last `n mod 16` inputs one by one. With `WIDE` the
/// rows are i16 weights already sign-extended, else i8.
///
/// # Safety
/// AVX2 available; every `rows[r]` readable for `n` weights, every `xs[b]` for `n` i16.
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn tile_sums<const R: usize, const C: usize, const WIDE: bool>(
    rows: &[*const u8; R],
    xs: &[*const i16; C],
    n: usize,
) -> __m256i {
    const { assert!(R * C == 8) };
    let mut acc = [_mm256_setzero_si256(); 8];
    let mut j = 0;
    while j + 16 <= n {
        let wv: [__m256i; R] = core::array::from_fn(|r| {
            // SAFETY: j + 16 ≤ n weights of row r (function contract).
            unsafe {
                if WIDE {
                    _mm256_loadu_si256(rows[r].cast::<i16>().add(j).cast())
                } else {
                    _mm256_cvtepi8_epi16(_mm_loadu_si128(rows[r].add(j).cast()))
                }
            }
        });
        for (b, xb) in xs.iter().enumerate() {
            // SAFETY: j + 16 ≤ n inputs of candidate b (function contract).
            let xv = unsafe { _mm256_loadu_si256(xb.add(j).cast()) };
            for (r, wr) in wv.iter().enumerate() {
                let a = &mut acc[b * R + r];
                *a = _mm256_add_epi32(*a, _mm256_madd_epi16(*wr, xv));
            }
        }
        j += 16;
    }
    let mut s = if j > 0 {
        reduce8(acc)
    } else {
        _mm256_setzero_si256()
    };
    if j < n {
        let mut t = [0i32; 8];
        while j < n {
            for (r, rw) in rows.iter().enumerate() {
                // SAFETY: j < n (function contract).
                let wj = if WIDE {
                    i32::from(unsafe { *rw.cast::<i16>().add(j) })
                } else {
                    i32::from(unsafe { *rw.add(j) } as i8)
                };
                for (b, xb) in xs.iter().enumerate() {
                    // SAFETY: j < n.
                    let v = wj * i32::from(unsafe { *xb.add(j) });
                    t[b * R + r] = t[b * R + r].wrapping_add(v);
                }
            }
            j += 1;
        }
        // SAFETY: an 8-lane i32 array.
        s = _mm256_add_epi32(s, unsafe { _mm256_loadu_si256(t.as_ptr().cast()) });
    }
    s
}

/// Lane `k` of the result = the sum of the eight lanes of `a[k]` (wrapping, exact here).
#[target_feature(enable = "avx2")]
#[inline]
fn reduce8(a: [__m256i; 8]) -> __m256i {
    let h0 = _mm256_hadd_epi32(a[0], a[1]);
    let h1 = _mm256_hadd_epi32(a[2], a[3]);
    let h2 = _mm256_hadd_epi32(a[4], a[5]);
    let h3 = _mm256_hadd_epi32(a[6], a[7]);
    // lo half: sums of lanes 0..4 of a[0..4]; hi half: of lanes 4..8.
    let g0 = _mm256_hadd_epi32(h0, h1);
    let g1 = _mm256_hadd_epi32(h2, h3);
    _mm256_add_epi32(
        _mm256_permute2x128_si256::<0x20>(g0, g1),
        _mm256_permute2x128_si256::<0x31>(g0, g1),
    )
}

/// [`requant8`] on a register with a multiplier `qv` (`≥ 0`) and a shift `sv` per lane: the
/// same integer steps, with per-lane shifts (`vpsllvd`, `vpsravd`) and the odd lanes'
/// multipliers shifted down for `vpmuldq`. Returns the centred outputs as i32 lanes.
#[target_feature(enable = "avx2")]
#[inline]
fn requant_lanes_v(acc: __m256i, qv: __m256i, sv: __m256i, out_zero: i32, lo: i32) -> __m256i {
    let zero = _mm256_setzero_si256();
    let s = _mm256_min_epi32(
        _mm256_max_epi32(sv, _mm256_set1_epi32(-31)),
        _mm256_set1_epi32(30),
    );
    let left = _mm256_max_epi32(s, zero);
    let right = _mm256_max_epi32(_mm256_sub_epi32(zero, s), zero);
    let a = _mm256_sllv_epi32(acc, left);
    let even = high31(_mm256_mul_epi32(a, qv));
    let odd = high31(_mm256_mul_epi32(
        _mm256_srli_epi64::<32>(a),
        _mm256_srli_epi64::<32>(qv),
    ));
    let h = _mm256_blend_epi32::<0b1010_1010>(even, _mm256_slli_epi64::<32>(odd));
    let one = _mm256_set1_epi32(1);
    let mask = _mm256_sub_epi32(_mm256_sllv_epi32(one, right), one);
    let rem = _mm256_and_si256(h, mask);
    let thr = _mm256_sub_epi32(_mm256_srli_epi32::<1>(mask), _mm256_cmpgt_epi32(zero, h));
    let shifted = _mm256_srav_epi32(h, right);
    let r = _mm256_sub_epi32(shifted, _mm256_cmpgt_epi32(rem, thr));
    let r = _mm256_min_epi32(
        _mm256_max_epi32(r, _mm256_set1_epi32(-1000)),
        _mm256_set1_epi32(1000),
    );
    let oz = _mm256_set1_epi32(out_zero);
    let v = _mm256_add_epi32(r, oz);
    let v = _mm256_min_epi32(
        _mm256_max_epi32(v, _mm256_set1_epi32(lo)),
        _mm256_set1_epi32(127),
    );
    _mm256_sub_epi32(v, oz)
}
