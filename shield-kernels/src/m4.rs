//! Cortex-M4 kernels: int8 with the DSP extension's `SXTB16` and `SMLAD` (two 16-bit
//! multiply-accumulates per instruction), f32 with `VMLA.F32`.
//!
//! `SXTB16` and `SMLAD` are single-instruction `asm!` wrappers that touch only registers (stable
//! Rust has no DSP intrinsics); `VMLA.F32` is what LLVM's ARM backend makes of `acc + w·x` for
//! this target by itself (checked in the disassembly; an `asm!` `sreg` operand would need the
//! unstable `vfp2` feature). Loops, loads and register allocation are ordinary Rust.
//!
//! Safety argument, for every `unsafe` below: (1) the `asm!` blocks read and write only the
//! registers named as operands (`nomem`, `nostack`); `SMLAD` may set the sticky Q flag on
//! overflow, so it does not claim `preserves_flags`; (2)
//! `lib.rs::shapes_ok` has checked `w.len() ≥ n_in·n_out·elem`, `j0 + n ≤ n_in` and `n ≤ CAP`,
//! so every weight read (row `c < n_out`, input `j0 + j`, `j < n`; unaligned 4-byte `LDR`, which
//! the Cortex-M4 performs in hardware) is inside `w`, and every input word read (`j < n ≤ CAP`)
//! inside `Packed`'s `CAP / 2` words per candidate.
//!
//! Exactness: `SMLAD acc, w, x` is `acc + w.lo·x.lo + w.hi·x.hi` on sign-extended halves, exact
//! while sums stay in i32 (the bundle's accumulator bound); `SXTB16 w` gives `(w₀, w₂)` and
//! `SXTB16 w, ROR #8` gives `(w₁, w₃)`, which `Packed`'s M4 order pairs with `(x₀, x₂)` and
//! `(x₁, x₃)`. `VMLA.F32 d, n, m` (ARMv7-M: `d ← FPAdd(d, FPMul(n, m))`, each rounded; not the
//! fused `VFMA`) is the reference's `acc + w·x`.

use core::arch::asm;

use crate::Packed;

/// `acc + a.lo·b.lo + a.hi·b.hi` (signed halves).
#[inline(always)]
fn smlad(a: u32, b: u32, acc: i32) -> i32 {
    let r: i32;
    // SAFETY: (1).
    unsafe {
        asm!("smlad {r}, {a}, {b}, {c}", r = lateout(reg) r, a = in(reg) a, b = in(reg) b,
             c = in(reg) acc, options(pure, nomem, nostack));
    }
    r
}

/// Bytes 0 and 2 of `w`, sign-extended into the low and high halves.
#[inline(always)]
fn sxtb16(w: u32) -> u32 {
    let r: u32;
    // SAFETY: (1); SXTB16 sets no flags.
    unsafe {
        asm!("sxtb16 {r}, {w}", r = lateout(reg) r, w = in(reg) w,
             options(pure, nomem, nostack, preserves_flags));
    }
    r
}

/// Bytes 1 and 3 of `w`, sign-extended into the low and high halves.
#[inline(always)]
fn sxtb16_ror8(w: u32) -> u32 {
    let r: u32;
    // SAFETY: (1); SXTB16 sets no flags.
    unsafe {
        asm!("sxtb16 {r}, {w}, ror #8", r = lateout(reg) r, w = in(reg) w,
             options(pure, nomem, nostack, preserves_flags));
    }
    r
}

/// Rows per int8 tile: two rows by two candidates keep 4 accumulators and the unpacked
/// weights in registers (the M4 has about 11 free); with one candidate, four rows.
const fn i8_rows(b: usize) -> usize {
    if b >= 2 {
        2
    } else {
        4
    }
}

/// See [`crate::i8_sums`]; the caller checked the shapes.
pub(crate) fn i8_sums<const B: usize>(
    w: &[u8],
    n_in: usize,
    n_out: usize,
    j0: usize,
    n: usize,
    x: &Packed<B>,
    emit: &mut impl FnMut(usize, [i32; B]),
) {
    // Rows are 32-byte aligned, so every even i16 index starts an aligned word.
    let xs: [*const u32; B] = core::array::from_fn(|b| x.v[b].as_ptr().cast::<u32>());
    // SAFETY (all row pointers): row c < n_out, input j0 is inside w (2).
    let row = |c: usize| unsafe { w.as_ptr().add(c * n_in + j0) };
    let r = i8_rows(B);
    let mut c = 0;
    while c < n_out {
        if c + r <= n_out && r == 4 {
            // SAFETY: rows c..c+4 < n_out (2).
            let s = unsafe { tile_i8::<4, B>(&core::array::from_fn(|k| row(c + k)), &xs, x, n) };
            for (k, sk) in s.into_iter().enumerate() {
                emit(c + k, sk);
            }
            c += 4;
        } else if c + 2 <= n_out && r == 2 {
            // SAFETY: rows c, c+1 < n_out (2).
            let s = unsafe { tile_i8::<2, B>(&[row(c), row(c + 1)], &xs, x, n) };
            for (k, sk) in s.into_iter().enumerate() {
                emit(c + k, sk);
            }
            c += 2;
        } else {
            // SAFETY: row c < n_out (2).
            let [s] = unsafe { tile_i8::<1, B>(&[row(c)], &xs, x, n) };
            emit(c, s);
            c += 1;
        }
    }
}

/// `R` rows × `C` candidates: per group of four inputs one unaligned word of weights per row,
/// unpacked by two `SXTB16`, and two input words per candidate, into two `SMLAD`s each.
///
/// # Safety
/// Every `rows[r]` readable for `n` bytes; `xs[b]` is row `b` of `x` (`n ≤ CAP`).
#[inline(always)]
unsafe fn tile_i8<const R: usize, const C: usize>(
    rows: &[*const u8; R],
    xs: &[*const u32; C],
    x: &Packed<C>,
    n: usize,
) -> [[i32; C]; R] {
    let mut acc = [[0i32; C]; R];
    let groups = n / 4;
    for g in 0..groups {
        let xw: [(u32, u32); C] = core::array::from_fn(|b| {
            // SAFETY: words 2g, 2g+1 < n/2 ≤ CAP/2 (2).
            unsafe { (*xs[b].add(2 * g), *xs[b].add(2 * g + 1)) }
        });
        for (a, r) in acc.iter_mut().zip(rows) {
            // SAFETY: bytes 4g..4g+4 < n of the row (2).
            let wv = unsafe { r.add(4 * g).cast::<u32>().read_unaligned() };
            let (w02, w13) = (sxtb16(wv), sxtb16_ror8(wv));
            for (ab, (x02, x13)) in a.iter_mut().zip(&xw) {
                *ab = smlad(w13, *x13, smlad(w02, *x02, *ab));
            }
        }
    }
    for j in 4 * groups..n {
        for (a, r) in acc.iter_mut().zip(rows) {
            // SAFETY: j < n (2).
            let wj = i32::from(unsafe { *r.add(j) } as i8);
            for (b, ab) in a.iter_mut().enumerate() {
                *ab = ab.wrapping_add(wj * i32::from(x.get(j, b)));
            }
        }
    }
    acc
}

/// See [`crate::f32_sums`]; the caller checked the shapes.
///
/// Four rows by `B` candidates, one input position at a time: each weight is one unaligned
/// `LDR` (bundle tensors have no alignment) and a move to the FPU, used for all `B` candidates;
/// each (row, candidate) accumulator takes one `VMLA` per input, `j` ascending.
#[cfg(m4_fpu)]
pub(crate) fn f32_sums<const B: usize>(
    w: &[u8],
    n_in: usize,
    n_out: usize,
    j0: usize,
    x: &[[f32; B]],
    init: &impl Fn(usize) -> f32,
    emit: &mut impl FnMut(usize, [f32; B]),
) {
    // SAFETY (all row pointers): row c < n_out, input j0 is inside w (2).
    let row = |c: usize| unsafe { w.as_ptr().add(4 * (c * n_in + j0)) };
    let mut c = 0;
    while c < n_out {
        if c + 4 <= n_out {
            // SAFETY: rows c..c+4 < n_out (2).
            let s = unsafe {
                tile_f32::<4, B>(
                    &core::array::from_fn(|k| row(c + k)),
                    x,
                    core::array::from_fn(|k| init(c + k)),
                )
            };
            for (k, sk) in s.into_iter().enumerate() {
                emit(c + k, sk);
            }
            c += 4;
        } else {
            // SAFETY: row c < n_out (2).
            let [s] = unsafe { tile_f32::<1, B>(&[row(c)], x, [init(c)]) };
            emit(c, s);
            c += 1;
        }
    }
}

/// # Safety
/// Every `rows[r]` readable for `4·x.len()` bytes.
#[cfg(m4_fpu)]
#[inline(always)]
unsafe fn tile_f32<const R: usize, const C: usize>(
    rows: &[*const u8; R],
    x: &[[f32; C]],
    init: [f32; R],
) -> [[f32; C]; R] {
    let mut acc: [[f32; C]; R] = core::array::from_fn(|r| [init[r]; C]);
    for (j, xj) in x.iter().enumerate() {
        for (a, r) in acc.iter_mut().zip(rows) {
            // SAFETY: bytes 4j..4j+4 < 4·x.len() of the row (2).
            let wv = f32::from_bits(unsafe { r.add(4 * j).cast::<u32>().read_unaligned() });
            for (ab, xb) in a.iter_mut().zip(xj) {
                *ab += wv * *xb; // VMLA.F32: LLVM's ARM backend forms it from fmul + fadd
            }
        }
    }
    acc
}
