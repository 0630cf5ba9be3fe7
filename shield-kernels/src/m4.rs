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
//! the Cortex-M4 performs in hardware, or `VLDMIA`, which needs word alignment and is used only
//! after every row pointer was checked to be word-aligned) is inside `w`, and every input word
//! read (`j < n ≤ CAP`)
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
            let s = unsafe { tile_i8::<4, B>(&core::array::from_fn(|k| row(c + k)), &xs, n) };
            for (k, sk) in s.into_iter().enumerate() {
                emit(c + k, sk);
            }
            c += 4;
        } else if c + 2 <= n_out && r == 2 {
            // SAFETY: rows c, c+1 < n_out (2).
            let s = unsafe { tile_i8::<2, B>(&[row(c), row(c + 1)], &xs, n) };
            for (k, sk) in s.into_iter().enumerate() {
                emit(c + k, sk);
            }
            c += 2;
        } else {
            // SAFETY: row c < n_out (2).
            let [s] = unsafe { tile_i8::<1, B>(&[row(c)], &xs, n) };
            emit(c, s);
            c += 1;
        }
    }
}

/// `a + b`, saturated to i32 (`QADD`; may set the sticky Q flag).
#[inline(always)]
fn qadd(a: i32, b: i32) -> i32 {
    let r: i32;
    // SAFETY: (1).
    unsafe {
        asm!("qadd {r}, {a}, {b}", r = lateout(reg) r, a = in(reg) a, b = in(reg) b,
             options(pure, nomem, nostack));
    }
    r
}

/// `a` clamped to `[-128, 127]` (`SSAT #8`; may set the sticky Q flag).
#[inline(always)]
fn ssat8(a: i32) -> i32 {
    let r: i32;
    // SAFETY: (1).
    unsafe {
        asm!("ssat {r}, #8, {a}", r = lateout(reg) r, a = in(reg) a,
             options(pure, nomem, nostack));
    }
    r
}

/// `a` clamped to `[0, 31]` (`USAT #5`; may set the sticky Q flag).
#[inline(always)]
fn usat5(a: i32) -> u32 {
    let r: u32;
    // SAFETY: (1).
    unsafe {
        asm!("usat {r}, #5, {a}", r = lateout(reg) r, a = in(reg) a,
             options(pure, nomem, nostack));
    }
    r
}

/// `a >> s`, arithmetic, for `s ≤ 31` (the caller's bound; no masking of `s`).
#[inline(always)]
fn asr_reg(a: i32, s: u32) -> i32 {
    let r: i32;
    // SAFETY: (1); `asr.w` (no `s` suffix) sets no flags.
    unsafe {
        asm!("asr.w {r}, {a}, {s}", r = lateout(reg) r, a = in(reg) a, s = in(reg) s,
             options(pure, nomem, nostack, preserves_flags));
    }
    r
}

/// `a << s` with the ARM register-shift rule: `s ≥ 32` gives 0 (Rust's shifts would wrap `s`).
#[inline(always)]
fn lsl_reg(a: u32, s: u32) -> u32 {
    let r: u32;
    // SAFETY: (1); `lsl.w` (no `s` suffix) sets no flags.
    unsafe {
        asm!("lsl.w {r}, {a}, {s}", r = lateout(reg) r, a = in(reg) a, s = in(reg) s,
             options(pure, nomem, nostack, preserves_flags));
    }
    r
}

/// The LE word at `p`, any alignment (one `LDR`: the Cortex-M4 loads unaligned words in
/// hardware; `read_unaligned` of neighbouring words may become a call to `memcpy`).
///
/// # Safety
/// `p` readable for 4 bytes.
#[inline(always)]
unsafe fn ldr_any(p: *const u8) -> i32 {
    let r: i32;
    // SAFETY: reads the 4 bytes the contract makes readable; touches only its operands.
    unsafe {
        asm!("ldr {r}, [{p}]", r = lateout(reg) r, p = in(reg) p,
             options(pure, readonly, nostack, preserves_flags));
    }
    r
}

/// One channel's double-rounding output stage, decoded once per channel and applied to each
/// candidate's sum in core registers. The steps and why they equal the scalar rule
/// (`shield_core::requant`: `rdbpot(srdhm(acc << left, q), right)`, clamped, centred):
///
/// - `a = (i0 + sum) << left`, wrapping, as the rule's `wrapping_mul(1 << left)`.
/// - `srdhm(a, q) = (a·q + nudge) / 2³¹` truncated, nudge `2³⁰` for a product `≥ 0`, else
///   `1 − 2³⁰`: for a negative product the truncation is a ceiling, `⌈(p + 1 − 2³⁰) / 2³¹⌉ =
///   ⌊(p + 2³⁰) / 2³¹⌋`, so both signs are `⌊(a·q + 2³⁰) / 2³¹⌋`: `SMLAL` onto `2³⁰`, then
///   `2·hi + (lo >> 31)`. The doubling is a `QADD` of `hi` with itself: `|a·q| < 2⁶²` keeps
///   `hi` in `[-2³⁰, 2³⁰)` where it is exact, and the one product `≥ 2⁶²`, `MIN·MIN`, gives
///   `hi = 2³⁰`, which saturates to `i32::MAX`, the rule's answer there.
/// - `rdbpot(h, e)` = `(h >> e) + (rem > (mask >> 1) + [h < 0])` with `rem = h & (2ᵉ − 1)`:
///   with `u = rem·2³²⁻ᵉ` (the remainder moved to the top bits, `h << (32 − e)`; `e = 0` shifts
///   by 32, which gives 0 on ARM: no increment) the test reads `u > 2³¹ − 1 + [h < 0]`,
///   unsigned (`rem ≥ 2ᵉ⁻¹ + [h < 0]`).
/// - The clamp `clamp(r + out_zero, lo, 127) − out_zero`: `QADD` of the zero point (a saturated
///   sum lands on the bound it would have reached), `SSAT #8` for `[-128, 127]`, the ReLU's
///   lower bound `lo = out_zero` by a compare (`lo = -128` otherwise, which `SSAT` covers).
#[derive(Clone, Copy)]
struct Stage {
    i0: i32,
    q: i32,
    left: u32,
    right: u32,
    up: u32,
}

impl Stage {
    /// Channel `c`'s start value, multiplier and shift. The rule clamps the shift to
    /// `[-31, 30]`: `right = clamp(−s, 0, 31)` is `USAT #5` of `−s`; `left = clamp(s, 0, 30)`
    /// is `USAT #5` of `s` with 31 taken down to 30.
    ///
    /// # Safety
    /// `c` is a channel of the caller's checked slices: bytes `4c..4c+4` of the start values
    /// (LE i32 words) and of the multipliers, and byte `c` of the shifts are readable.
    #[inline(always)]
    unsafe fn new(init: *const u8, q: *const u8, shift: *const u8, c: usize) -> Stage {
        // SAFETY: function contract; the word reads are unaligned (LE i32, the M4's order).
        let (i0, q, sh) = unsafe {
            (
                ldr_any(init.add(4 * c)),
                ldr_any(q.add(4 * c)),
                i32::from(*shift.add(c) as i8),
            )
        };
        let right = usat5(-sh);
        Stage {
            i0,
            q,
            left: usat5(sh).min(30),
            right,
            up: 32 - right,
        }
    }

    /// The centred output of sum `s` (see the type's comment); `RELU` selects the lower bound
    /// `out_zero` (else −128).
    #[inline(always)]
    fn apply<const RELU: bool>(&self, s: i32, oz: i32) -> i16 {
        let a = lsl_reg(self.i0.wrapping_add(s) as u32, self.left) as i32;
        let x = (i64::from(a) * i64::from(self.q)).wrapping_add(1 << 30);
        let (hi, lo) = ((x >> 32) as i32, x as u32);
        let h = qadd(hi, hi) | (lo >> 31) as i32;
        let u = lsl_reg(h as u32, self.up);
        let inc = u > 0x7fff_ffff + ((h as u32) >> 31);
        let r = asr_reg(h, self.right) + i32::from(inc);
        let v = ssat8(qadd(r, oz));
        let v = if RELU { v.max(oz) } else { v };
        (v - oz) as i16
    }
}

/// [`Stage::new`] and [`Stage::apply`] of channel `c + K` for one sum `s` that already includes
/// the start value, and the store of its centred output at position `c + P` of `y` (`q`, `sh`,
/// `y` point at channel / position `c`), in one block (the one-candidate layer decodes each
/// channel for one output):
///
/// - `left = min(USAT #5 (sh), 30)` as `u − ((u + 1) >> 5)` (only 31 moves, to 30), `right =
///   USAT #5 (−sh)`, `a = s << left` (`LSL` by register, wrapping);
/// - `SMLAL` onto `2³⁰`, `h = QADD(hi, hi) | lo >> 31` (as in [`Stage::apply`]);
/// - the rounding increment `u > 2³¹ − 1 + [h < 0]` with `u = h << (32 − right)` as the carry
///   of `CMP u, 2³¹ + [h < 0]` (`2³¹ − (h >> 31)`), added by `ADC` to `h >> right`;
/// - the clamp: without ReLU `SSAT #8 (QADD(r, oz)) − oz`; with it (`lo = oz`) the centred
///   output is `clamp(r, 0, 127 − oz)` (`QADD`'s saturation lands on the same bounds), `USAT #8`
///   then a compare with `m = 127 − oz`; one `STRH`.
///
/// # Safety
/// Bytes `4K .. 4K + 4` of `q` (LE i32, any alignment) and byte `K` of `sh` readable; i16 `P` of
/// `y` writable.
#[inline(always)]
unsafe fn stage1<const RELU: bool, const K: usize, const P: usize>(
    s: i32,
    q: *const u8,
    sh: *const u8,
    y: *mut i16,
    oz: i32,
    m: i32,
) {
    macro_rules! stage1_asm {
        ($($clamp:literal),+; $k:ident = $kv:expr) => {
            // SAFETY: (1); reads the two parameter words and writes the one output the contract
            // names.
            unsafe {
                asm!(
                    "ldr {q}, [{pq}, #{oq}]",
                    "ldrsb {h}, [{ps}, #{os}]",
                    "usat {l}, #5, {h}",
                    "add {t}, {l}, #1",
                    "sub {l}, {l}, {t}, lsr #5",
                    "rsb {h}, {h}, #0",
                    "usat {h}, #5, {h}",
                    "lsl {s}, {s}, {l}",
                    "mov {l}, #0x40000000",
                    "mov {t}, #0",
                    "smlal {l}, {t}, {s}, {q}",
                    "qadd {t}, {t}, {t}",
                    "orr {t}, {t}, {l}, lsr #31",
                    "rsb {l}, {h}, #32",
                    "lsl {l}, {t}, {l}",
                    "sub {q}, {k80}, {t}, asr #31",
                    "cmp {l}, {q}",
                    "asr {s}, {t}, {h}",
                    "adc {s}, {s}, #0",
                    $($clamp),+,
                    "strh {s}, [{py}, #{oy}]",
                    s = inout(reg) s => _,
                    pq = in(reg) q,
                    ps = in(reg) sh,
                    py = in(reg) y,
                    $k = in(reg) $kv,
                    k80 = in(reg) 0x8000_0000u32,
                    oq = const 4 * K,
                    os = const K,
                    oy = const 2 * P,
                    q = out(reg) _,
                    h = out(reg) _,
                    l = out(reg) _,
                    t = out(reg) _,
                    options(nostack),
                );
            }
        };
    }
    if RELU {
        stage1_asm!("usat {s}, #8, {s}", "cmp {s}, {k}", "it gt", "movgt {s}, {k}"; k = m);
    } else {
        stage1_asm!("qadd {s}, {s}, {k}", "ssat {s}, #8, {s}", "sub {s}, {s}, {k}"; k = oz);
    }
}

/// See [`crate::i8_layer_double`]; the caller checked the shapes, `n_out ≤ CAP` and a multiple
/// of 4, `init` (LE i32 words, any alignment), `shift` and `multiplier` hold `n_out` channels,
/// `lo` is `out_zero` or −128, and `lanes ≤ B`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn i8_layer_double<const B: usize>(
    w: &[u8],
    n_in: usize,
    n_out: usize,
    j0: usize,
    n: usize,
    x: &Packed<B>,
    init: *const u8,
    rq: &crate::RequantDouble<'_>,
    y: &mut Packed<B>,
    lanes: usize,
) {
    if rq.lo == i32::from(rq.out_zero) {
        layer_double::<B, true>(w, n_in, n_out, j0, n, x, init, rq, y, lanes);
    } else {
        layer_double::<B, false>(w, n_in, n_out, j0, n, x, init, rq, y, lanes);
    }
}

/// [`i8_layer_double`] with the ReLU bound fixed. Candidates in pairs: two rows × two
/// candidates per tile ([`loop_2x2`]), two tiles per group of four channels; an odd last
/// candidate alone, four rows per tile ([`loop_4x1`]); inputs that are not a whole number of
/// groups of four through [`tile_i8`]. Each group's outputs go straight into `y` at their
/// `Packed` positions (`c, c + 2, c + 1, c + 3` for channels `c .. c + 4`), one `STRH` each.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn layer_double<const B: usize, const RELU: bool>(
    w: &[u8],
    n_in: usize,
    n_out: usize,
    j0: usize,
    n: usize,
    x: &Packed<B>,
    init: *const u8,
    rq: &crate::RequantDouble<'_>,
    y: &mut Packed<B>,
    lanes: usize,
) {
    let xs: [*const u32; B] = core::array::from_fn(|b| x.v[b].as_ptr().cast::<u32>());
    let ys: [*mut i16; B] = core::array::from_fn(|b| y.v[b].as_mut_ptr());
    // SAFETY (all row pointers): row c < n_out, input j0 is inside w (2).
    let row = |c: usize| unsafe { w.as_ptr().add(c * n_in + j0) };
    let oz = i32::from(rq.out_zero);
    let (ini, q, sh) = (init, rq.multiplier.as_ptr(), rq.shift.as_ptr());
    // SAFETY: c < n_out, inside init, multiplier and shift (the caller's checks).
    let stage = |c: usize| unsafe { Stage::new(ini, q, sh, c) };
    // SAFETY: c < n_out ≤ CAP: position p < CAP of candidate b's row of y.
    let put = |yb: *mut i16, p: usize, v: i16| unsafe { *yb.add(p) = v };
    let groups = n / 4;
    let whole = n % 4 == 0 && groups > 0;
    let mut b = 0;
    while b + 2 <= lanes {
        let (x0, x1) = (xs[b], xs[b + 1]);
        let (y0, y1) = (ys[b], ys[b + 1]);
        let mut c = 0;
        while c + 2 <= n_out {
            let rows = [row(c), row(c + 1)];
            // SAFETY: rows c, c + 1 < n_out (2) hold n weights from j0; candidates b, b + 1 < B
            // are adjacent rows of x (512 bytes apart).
            let s = unsafe {
                if whole {
                    loop_2x2(&rows, x0, groups)
                } else {
                    let [r0, r1] = tile_i8::<2, 2>(&rows, &[x0, x1], n);
                    [r0[0], r0[1], r1[0], r1[1]]
                }
            };
            // Channels c, c + 1 (c even) sit at positions c and c + 2, or c − 1 and c + 1.
            let p = crate::position(c);
            let t = stage(c);
            put(y0, p, t.apply::<RELU>(s[0], oz));
            put(y1, p, t.apply::<RELU>(s[1], oz));
            let t = stage(c + 1);
            put(y0, p + 2, t.apply::<RELU>(s[2], oz));
            put(y1, p + 2, t.apply::<RELU>(s[3], oz));
            c += 2;
        }
        b += 2;
    }
    if b < lanes {
        let (x0, y0) = (xs[b], ys[b]);
        let m = 127 - oz; // the ReLU's upper bound of the centred output
        let stride = n_in; // bytes from one row to the next
        let mut c = 0;
        while c + 4 <= n_out {
            // SAFETY: channels c .. c + 4 < n_out of init, the multipliers and the shifts (the
            // caller's checks); position c + 3 < n_out ≤ CAP of y's row.
            let (pi, pq, ps, py) = unsafe { (ini.add(4 * c), q.add(4 * c), sh.add(c), y0.add(c)) };
            // SAFETY: rows c .. c + 4 < n_out (2), `stride` apart, hold n weights from j0;
            // candidate b < B; pi readable for 16 bytes.
            let [s0, s1, s2, s3] = unsafe {
                if whole {
                    loop_4x1(row(c), stride, x0, groups, pi)
                } else {
                    let rows = [row(c), row(c + 1), row(c + 2), row(c + 3)];
                    let s = tile_i8::<4, 1>(&rows, &[x0], n);
                    core::array::from_fn(|k| ldr_any(pi.add(4 * k)).wrapping_add(s[k][0]))
                }
            };
            // Channels c .. c + 4 go to positions c, c + 2, c + 1, c + 3 (`Packed`'s order).
            // SAFETY: as above.
            unsafe {
                stage1::<RELU, 0, 0>(s0, pq, ps, py, oz, m);
                stage1::<RELU, 1, 2>(s1, pq, ps, py, oz, m);
                stage1::<RELU, 2, 1>(s2, pq, ps, py, oz, m);
                stage1::<RELU, 3, 3>(s3, pq, ps, py, oz, m);
            }
            c += 4;
        }
    }
}

/// `R` rows × `C` candidates: per group of four inputs one unaligned word of weights per row,
/// unpacked by two `SXTB16`, and two input words per candidate, into two `SMLAD`s each.
///
/// # Safety
/// Every `rows[r]` readable for `n` bytes; every `xs[b]` a row of a [`Packed`] (`CAP` i16,
/// `n ≤ CAP`), and `xs[1]` (with `C = 2`) the row right after `xs[0]`, 512 bytes on.
#[inline(always)]
unsafe fn tile_i8<const R: usize, const C: usize>(
    rows: &[*const u8; R],
    xs: &[*const u32; C],
    n: usize,
) -> [[i32; C]; R] {
    let mut acc = [[0i32; C]; R];
    let groups = n / 4;
    // The two hot shapes as hand-scheduled loops; any other shape (remainder rows) in Rust.
    let row = |k: usize| rows.get(k).copied().unwrap_or(core::ptr::null());
    let x0 = xs.first().copied().unwrap_or(core::ptr::null());
    let mut put = |r: usize, b: usize, v: i32| {
        if let Some(a) = acc.get_mut(r).and_then(|a| a.get_mut(b)) {
            *a = v;
        }
    };
    let start = if groups > 0 && R == 4 && C == 1 {
        // SAFETY: function contract: four rows of n bytes, x's row 0 of n i16.
        let stride = (row(1) as usize).wrapping_sub(row(0) as usize);
        let s = unsafe { loop_4x1(row(0), stride, x0, groups, [0i32; 4].as_ptr().cast()) };
        for (r, v) in s.into_iter().enumerate() {
            put(r, 0, v);
        }
        groups
    } else if groups > 0 && R == 2 && C == 2 {
        // SAFETY: function contract: two rows of n bytes; xs[1] 512 bytes after xs[0].
        let s = unsafe { loop_2x2(&[row(0), row(1)], x0, groups) };
        for (r, v) in s.into_iter().enumerate() {
            put(r / 2, r % 2, v);
        }
        groups
    } else {
        0
    };
    for g in start..groups {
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
            for (ab, xb) in a.iter_mut().zip(xs) {
                // SAFETY: position(j) < CAP for j < n ≤ CAP, inside the row (2).
                let xj = unsafe { *xb.cast::<i16>().add(crate::position(j)) };
                *ab = ab.wrapping_add(wj * i32::from(xj));
            }
        }
    }
    acc
}

/// `SMLAD` twice into accumulator `$a`: `{t}` = weights `(w₀, w₂)` with inputs `{xa}` =
/// `(x₀, x₂)`, then `{w}` = `(w₁, w₃)` with `{xb}` = `(x₁, x₃)`.
macro_rules! mac {
    ($a:literal) => {
        concat!(
            "smlad {",
            $a,
            "}, {t}, {xa}, {",
            $a,
            "}\n",
            "smlad {",
            $a,
            "}, {w}, {xb}, {",
            $a,
            "}"
        )
    };
}

/// Unpack the weight word in `{w}` (`SXTB16`: bytes 0, 2 into `{t}`, bytes 1, 3 into `{w}`),
/// then [`mac!`] into `$a`.
macro_rules! unpack_mac {
    ($a:literal) => {
        concat!("sxtb16 {t}, {w}\n", "sxtb16 {w}, {w}, ror #8\n", mac!($a))
    };
}

/// [`tile_i8`]'s loop for two rows × two candidates: per group of four inputs 2 `LDR` (weights),
/// 3 `LDRD` (inputs: candidate 1, candidate 0, candidate 1 again), 4 `SXTB16`, 8 `SMLAD` and the
/// loop's `SUBS`/`BNE`: 19 instructions for 16 MACs. Returns `[row 0 cand 0, row 0 cand 1, row 1 cand 0, row 1 cand 1]`.
///
/// # Safety
/// `groups > 0`; both rows readable for `4·groups` bytes; `x` is row 0 of a `Packed<2>` (row 1
/// starts 512 bytes later), readable for `2·groups` words.
#[inline(always)]
unsafe fn loop_2x2(rows: &[*const u8; 2], x: *const u32, groups: usize) -> [i32; 4] {
    let (mut a00, mut a01, mut a10, mut a11) = (0, 0, 0, 0);
    // SAFETY: (1) for the registers; the loads stay inside the rows and x by the contract (2).
    unsafe {
        asm!(
            "2:",
            "ldr {w}, [{p0}], #4",
            "ldrd {xa}, {xb}, [{px}, #512]",
            unpack_mac!("a01"),
            "ldrd {xa}, {xb}, [{px}], #8",
            mac!("a00"),
            "ldr {w}, [{p1}], #4",
            unpack_mac!("a10"),
            "ldrd {xa}, {xb}, [{px}, #504]",
            mac!("a11"),
            "subs {n}, {n}, #1",
            "bne 2b",
            a00 = inout(reg) a00,
            a01 = inout(reg) a01,
            a10 = inout(reg) a10,
            a11 = inout(reg) a11,
            p0 = inout(reg) rows[0] => _,
            p1 = inout(reg) rows[1] => _,
            px = inout(reg) x => _,
            n = inout(reg) groups => _,
            w = out(reg) _,
            t = out(reg) _,
            xa = out(reg) _,
            xb = out(reg) _,
            options(nostack, readonly),
        );
    }
    [a00, a01, a10, a11]
}

/// One group of four inputs for four rows × one candidate: 1 `LDRD` (inputs), 4 `LDR`
/// (weights; rows 1 and 3 as rows 0 and 2 plus the stride), 8 `SXTB16`, 8 `SMLAD`.
macro_rules! group_4x1 {
    () => {
        concat!(
            "ldrd {xa}, {xb}, [{px}], #8\n",
            "ldr {w}, [{p0}, {s}]\n",
            unpack_mac!("a1"),
            "\n",
            "ldr {w}, [{p0}], #4\n",
            unpack_mac!("a0"),
            "\n",
            "ldr {w}, [{p2}, {s}]\n",
            unpack_mac!("a3"),
            "\n",
            "ldr {w}, [{p2}], #4\n",
            unpack_mac!("a2")
        )
    };
}

/// [`tile_i8`]'s loop for four rows × one candidate, from the start values at `init` (four LE
/// i32 words, any alignment; the sums are exact in i32 in any order): an odd group first, then
/// two groups per iteration ([`group_4x1!`] twice, `SUBS`/`BNE`): 44 instructions for 32 MACs.
///
/// # Safety
/// `groups > 0`; four rows `p0 + k·stride` (`k < 4`), each readable for `4·groups` bytes; `x`
/// readable for `2·groups` words; `init` for 16 bytes.
#[inline(always)]
unsafe fn loop_4x1(
    p0: *const u8,
    stride: usize,
    x: *const u32,
    groups: usize,
    init: *const u8,
) -> [i32; 4] {
    let (a0, a1, a2, a3): (i32, i32, i32, i32);
    // Rows 1 and 3 are addressed as rows 0 and 2 plus the row stride (13 registers, the most an
    // `asm!` block gets here); `{w}` brings the start values' address, then is scratch.
    // SAFETY: (1) for the registers; the loads stay inside the rows, x and init by the
    // contract (2).
    unsafe {
        asm!(
            "ldr {a0}, [{w}]",
            "ldr {a1}, [{w}, #4]",
            "ldr {a2}, [{w}, #8]",
            "ldr {a3}, [{w}, #12]",
            "add {p2}, {p0}, {s}, lsl #1",
            "tst {n}, #1",
            "beq 2f",
            group_4x1!(),
            "2:",
            "lsrs {n}, {n}, #1",
            "beq 4f",
            "3:",
            group_4x1!(),
            group_4x1!(),
            "subs {n}, {n}, #1",
            "bne 3b",
            "4:",
            a0 = out(reg) a0,
            a1 = out(reg) a1,
            a2 = out(reg) a2,
            a3 = out(reg) a3,
            p0 = inout(reg) p0 => _,
            p2 = out(reg) _,
            s = in(reg) stride,
            px = inout(reg) x => _,
            n = inout(reg) groups => _,
            w = inout(reg) init => _,
            t = out(reg) _,
            xa = out(reg) _,
            xb = out(reg) _,
            options(nostack, readonly),
        );
    }
    [a0, a1, a2, a3]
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
    if R == 4 && (C == 1 || C == 2) {
        // SAFETY: the same contract.
        return unsafe { tile_f32_4(rows, x, init) };
    }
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

/// [`tile_f32`] for four rows and one or two candidates: one [`fused_tile`] (the whole
/// iterations in its hand-scheduled loop, then the remaining inputs, `j` ascending throughout)
/// into a flat `[row][candidate]` array, without the ReLU.
///
/// # Safety
/// As [`tile_f32`]; `R == 4` and `C ≤ 2`.
#[cfg(m4_fpu)]
#[inline(always)]
unsafe fn tile_f32_4<const R: usize, const C: usize>(
    rows: &[*const u8; R],
    x: &[[f32; C]],
    init: [f32; R],
) -> [[f32; C]; R] {
    let mut flat = [0.0f32; 8];
    let row = |k: usize| rows.get(k).copied().unwrap_or(core::ptr::null());
    let rs = [row(0), row(1), row(2), row(3)];
    // Word-aligned weights (every row is, when the first is: rows are 4·n_in bytes apart) are
    // loaded straight into FP registers; otherwise by unaligned LDR + VMOV.
    let aligned = rs.iter().all(|p| (*p as usize) % 4 == 0);
    let per = if aligned { 8 / C } else { 4 / C }; // inputs per iteration
                                                   // SAFETY: function contract (rows readable for 4·x.len() bytes, word-aligned when
                                                   // `aligned`); x holds C·x.len() floats, word-aligned; init holds R = 4 words, flat 8 floats.
    unsafe {
        fused_tile::<C>(
            aligned,
            &rs,
            x.as_ptr().cast(),
            x.len() / per,
            x.len() % per,
            init.as_ptr().cast(),
            false,
            flat.as_mut_ptr(),
        );
    }
    core::array::from_fn(|r| core::array::from_fn(|b| flat.get(r * C + b).copied().unwrap_or(0.0)))
}

/// Two weights of row `$p` (two `LDR`s, one `VMOV` into `s12`, `s13`), then candidate 0's and
/// candidate 1's accumulators `$a`, `$b` take inputs `j` (`s8`, `s9`) and `j + 1` (`s10`, `s11`).
#[cfg(m4_fpu)]
macro_rules! pair_row {
    ($p:literal, $a:literal, $b:literal) => {
        concat!(
            "ldr {w0}, [{",
            $p,
            "}], #4\n",
            "ldr {w1}, [{",
            $p,
            "}], #4\n",
            "vmov s12, s13, {w0}, {w1}\n",
            "vmla.f32 ",
            $a,
            ", s12, s8\n",
            "vmla.f32 ",
            $b,
            ", s12, s9\n",
            "vmla.f32 ",
            $a,
            ", s13, s10\n",
            "vmla.f32 ",
            $b,
            ", s13, s11"
        )
    };
}

/// Four weights of row `$p` (four `LDR`s, two `VMOV`s into `s12`–`s15`), then accumulator `$a`
/// takes inputs `j .. j + 4` (`s8`–`s11`) in order.
#[cfg(m4_fpu)]
macro_rules! quad_row {
    ($p:literal, $a:literal) => {
        concat!(
            "ldr {w0}, [{",
            $p,
            "}], #4\n",
            "ldr {w1}, [{",
            $p,
            "}], #4\n",
            "vmov s12, s13, {w0}, {w1}\n",
            "ldr {w0}, [{",
            $p,
            "}], #4\n",
            "ldr {w1}, [{",
            $p,
            "}], #4\n",
            "vmov s14, s15, {w0}, {w1}\n",
            "vmla.f32 ",
            $a,
            ", s12, s8\n",
            "vmla.f32 ",
            $a,
            ", s13, s9\n",
            "vmla.f32 ",
            $a,
            ", s14, s10\n",
            "vmla.f32 ",
            $a,
            ", s15, s11"
        )
    };
}

/// Four weights of the aligned row `$p` (one `VLDMIA` into `s16`–`s19`), then candidate 0's
/// and candidate 1's accumulators `$a`, `$b` take inputs `j .. j + 4` (`s8`–`s15`, candidates
/// interleaved) in order.
#[cfg(m4_fpu)]
macro_rules! aligned_pair_row {
    ($p:literal, $a:literal, $b:literal) => {
        concat!(
            "vldmia {",
            $p,
            "}!, {{s16-s19}}\n",
            "vmla.f32 ",
            $a,
            ", s16, s8\n",
            "vmla.f32 ",
            $b,
            ", s16, s9\n",
            "vmla.f32 ",
            $a,
            ", s17, s10\n",
            "vmla.f32 ",
            $b,
            ", s17, s11\n",
            "vmla.f32 ",
            $a,
            ", s18, s12\n",
            "vmla.f32 ",
            $b,
            ", s18, s13\n",
            "vmla.f32 ",
            $a,
            ", s19, s14\n",
            "vmla.f32 ",
            $b,
            ", s19, s15"
        )
    };
}

/// Eight weights of the aligned row `$p` (one `VLDMIA` into `s16`–`s23`), then accumulator
/// `$a` takes inputs `j .. j + 8` (`s8`–`s15`) in order.
#[cfg(m4_fpu)]
macro_rules! aligned_octo_row {
    ($p:literal, $a:literal) => {
        concat!(
            "vldmia {",
            $p,
            "}!, {{s16-s23}}\n",
            "vmla.f32 ",
            $a,
            ", s16, s8\n",
            "vmla.f32 ",
            $a,
            ", s17, s9\n",
            "vmla.f32 ",
            $a,
            ", s18, s10\n",
            "vmla.f32 ",
            $a,
            ", s19, s11\n",
            "vmla.f32 ",
            $a,
            ", s20, s12\n",
            "vmla.f32 ",
            $a,
            ", s21, s13\n",
            "vmla.f32 ",
            $a,
            ", s22, s14\n",
            "vmla.f32 ",
            $a,
            ", s23, s15"
        )
    };
}

/// The start values of four channels into the accumulators (`{pi}`: four f32 LE words, any
/// alignment, by `LDR`): one candidate, `s0`–`s3`.
#[cfg(m4_fpu)]
macro_rules! init_4x1 {
    () => {
        concat!(
            "ldr {w0}, [{pi}]\n",
            "ldr {w1}, [{pi}, #4]\n",
            "vmov s0, s1, {w0}, {w1}\n",
            "ldr {w0}, [{pi}, #8]\n",
            "ldr {w1}, [{pi}, #12]\n",
            "vmov s2, s3, {w0}, {w1}"
        )
    };
}

/// [`init_4x1!`] for two candidates: each start value into both of its channel's accumulators
/// (`s0`, `s1` for row 0 … `s6`, `s7` for row 3).
#[cfg(m4_fpu)]
macro_rules! init_4x2 {
    () => {
        concat!(
            "ldr {w0}, [{pi}]\n",
            "ldr {w1}, [{pi}, #4]\n",
            "vmov s0, s1, {w0}, {w0}\n",
            "vmov s2, s3, {w1}, {w1}\n",
            "ldr {w0}, [{pi}, #8]\n",
            "ldr {w1}, [{pi}, #12]\n",
            "vmov s4, s5, {w0}, {w0}\n",
            "vmov s6, s7, {w1}, {w1}"
        )
    };
}

/// One input of every row (weights `s16`–`s19`; word-aligned rows by `VLDMIA`, one each).
#[cfg(m4_fpu)]
macro_rules! one_weight_aligned {
    () => {
        concat!(
            "vldmia {p0}!, {{s16}}\n",
            "vldmia {p1}!, {{s17}}\n",
            "vldmia {p2}!, {{s18}}\n",
            "vldmia {p3}!, {{s19}}"
        )
    };
}

/// [`one_weight_aligned!`] for rows of any alignment (`LDR`, then pairs moved to the FPU).
#[cfg(m4_fpu)]
macro_rules! one_weight_unaligned {
    () => {
        concat!(
            "ldr {w0}, [{p0}], #4\n",
            "ldr {w1}, [{p1}], #4\n",
            "vmov s16, s17, {w0}, {w1}\n",
            "ldr {w0}, [{p2}], #4\n",
            "ldr {w1}, [{p3}], #4\n",
            "vmov s18, s19, {w0}, {w1}"
        )
    };
}

/// The remaining inputs one at a time, one candidate: input `s8`, weights by `$w`.
#[cfg(m4_fpu)]
macro_rules! rest_4x1 {
    ($w:ident) => {
        concat!(
            "vldmia {px}!, {{s8}}\n",
            $w!(),
            "\n",
            "vmla.f32 s0, s16, s8\n",
            "vmla.f32 s1, s17, s8\n",
            "vmla.f32 s2, s18, s8\n",
            "vmla.f32 s3, s19, s8"
        )
    };
}

/// [`rest_4x1!`] for two candidates (inputs `s8`, `s9`).
#[cfg(m4_fpu)]
macro_rules! rest_4x2 {
    ($w:ident) => {
        concat!(
            "vldmia {px}!, {{s8-s9}}\n",
            $w!(),
            "\n",
            "vmla.f32 s0, s16, s8\n",
            "vmla.f32 s1, s16, s9\n",
            "vmla.f32 s2, s17, s8\n",
            "vmla.f32 s3, s17, s9\n",
            "vmla.f32 s4, s18, s8\n",
            "vmla.f32 s5, s18, s9\n",
            "vmla.f32 s6, s19, s8\n",
            "vmla.f32 s7, s19, s9"
        )
    };
}

/// `fmlp::relu` on accumulator `$a`: `+0.0` unless `$a > 0` (`VCMP` with 0; `LE` holds for
/// `≤ 0`, `−0.0` and unordered, i.e. NaN), from the core register `{z}`, which holds 0.
#[cfg(m4_fpu)]
macro_rules! relu_s {
    ($a:literal) => {
        concat!(
            "vcmp.f32 ",
            $a,
            ", #0\n",
            "vmrs APSR_nzcv, fpscr\n",
            "it le\n",
            "vmovle ",
            $a,
            ", {z}"
        )
    };
}

/// A whole four-row tile of an f32 layer in one block: the start values ([`init_4x1!`] /
/// [`init_4x2!`]), the hand-scheduled loop over the whole iterations (the inputs `$xs` by one
/// `VLDMIA`, then `$row` for each of the rows `p0`–`p3`; `SUBS`/`BNE`), the remaining inputs
/// one at a time (`$rest`), the ReLU when `{rl}` is not 0, and one `VSTMIA` of the
/// accumulators (`[row][candidate]`, the block layout) to `{py}`. The accumulators take `j`
/// ascending throughout: the loop, then the rest. The loop is 39 instructions for 32 MACs with
/// word-aligned rows (one and two candidates), 31 for 16 (two) and 43 for 16 (one) without.
///
/// Registers: `{n}` whole iterations, `{z}` remaining inputs (both may be 0; both end at 0,
/// and `{z}` then serves as the zero of [`relu_s!`]); FP registers `$saved` pushed and popped.
///
/// Safety (of the expansion site): the asm reads its operands' memory (the rows, `x`, the four
/// start words) and writes only the tile's outputs at `{py}`; it restores the FP registers.
#[cfg(m4_fpu)]
macro_rules! fused_tile {
    ($saved:literal, $init:ident, $xs:literal, $row:ident,
     [$($a0:literal),+], [$($a1:literal),+], [$($a2:literal),+], [$($a3:literal),+],
     $rest:ident, $w:ident, [$($acc:literal),+], $accs:literal,
     $rows:ident, $x:ident, $iters:ident, $rem:ident, $init_ptr:ident, $relu:ident, $y:ident) => {
        asm!(
            concat!("vpush {{", $saved, "}}"),
            $init!(),
            "cmp {n}, #0",
            "beq 3f",
            "2:",
            concat!("vldmia {px}!, {{", $xs, "}}"),
            $row!("p0", $($a0),+),
            $row!("p1", $($a1),+),
            $row!("p2", $($a2),+),
            $row!("p3", $($a3),+),
            "subs {n}, {n}, #1",
            "bne 2b",
            "3:",
            "cmp {z}, #0",
            "beq 5f",
            "4:",
            $rest!($w),
            "subs {z}, {z}, #1",
            "bne 4b",
            "5:",
            "cmp {rl}, #0",
            "beq 6f",
            $(relu_s!($acc), )+
            "6:",
            concat!("vstmia {py}, {{", $accs, "}}"),
            concat!("vpop {{", $saved, "}}"),
            pi = in(reg) $init_ptr,
            py = in(reg) $y,
            rl = in(reg) u32::from($relu),
            p0 = inout(reg) $rows[0] => _,
            p1 = inout(reg) $rows[1] => _,
            p2 = inout(reg) $rows[2] => _,
            p3 = inout(reg) $rows[3] => _,
            px = inout(reg) $x => _,
            n = inout(reg) $iters => _,
            z = inout(reg) $rem => _,
            w0 = out(reg) _,
            w1 = out(reg) _,
        )
    };
}

/// One four-row tile of [`f32_layer`]: `y[r][b] = act(init[r] + Σ_j w_r[j]·x[j][b])` for rows
/// `r < 4` and candidates `b < C` (`C` 1 or 2), `j` ascending, written as `4·C` consecutive
/// floats at `y`. `iters` whole iterations of the loop (`8 / C` inputs each word-aligned, `4 / C`
/// otherwise), then `rem` inputs one at a time.
///
/// # Safety
/// The four rows readable for `4·(per·iters + rem)` bytes (and word-aligned when `aligned`);
/// `x` word-aligned and readable for `C·(per·iters + rem)` floats; `init` readable for 16
/// bytes; `y` word-aligned and writable for `4·C` floats.
#[cfg(m4_fpu)]
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn fused_tile<const C: usize>(
    aligned: bool,
    rows: &[*const u8; 4],
    x: *const f32,
    iters: usize,
    rem: usize,
    init: *const u8,
    relu: bool,
    y: *mut f32,
) {
    // SAFETY: (1) for the core registers, the FP registers restored; loads inside the rows, x
    // and init, stores inside y (the contract).
    unsafe {
        match (aligned, C) {
            (true, 1) => fused_tile!(
                "s0-s23",
                init_4x1,
                "s8-s15",
                aligned_octo_row,
                ["s0"],
                ["s1"],
                ["s2"],
                ["s3"],
                rest_4x1,
                one_weight_aligned,
                ["s0", "s1", "s2", "s3"],
                "s0-s3",
                rows,
                x,
                iters,
                rem,
                init,
                relu,
                y
            ),
            (true, _) => fused_tile!(
                "s0-s23",
                init_4x2,
                "s8-s15",
                aligned_pair_row,
                ["s0", "s1"],
                ["s2", "s3"],
                ["s4", "s5"],
                ["s6", "s7"],
                rest_4x2,
                one_weight_aligned,
                ["s0", "s1", "s2", "s3", "s4", "s5", "s6", "s7"],
                "s0-s7",
                rows,
                x,
                iters,
                rem,
                init,
                relu,
                y
            ),
            (false, 1) => fused_tile!(
                "s0-s19",
                init_4x1,
                "s8-s11",
                quad_row,
                ["s0"],
                ["s1"],
                ["s2"],
                ["s3"],
                rest_4x1,
                one_weight_unaligned,
                ["s0", "s1", "s2", "s3"],
                "s0-s3",
                rows,
                x,
                iters,
                rem,
                init,
                relu,
                y
            ),
            (false, _) => fused_tile!(
                "s0-s19",
                init_4x2,
                "s8-s11",
                pair_row,
                ["s0", "s1"],
                ["s2", "s3"],
                ["s4", "s5"],
                ["s6", "s7"],
                rest_4x2,
                one_weight_unaligned,
                ["s0", "s1", "s2", "s3", "s4", "s5", "s6", "s7"],
                "s0-s7",
                rows,
                x,
                iters,
                rem,
                init,
                relu,
                y
            ),
        }
    }
}

/// `fmlp::relu`: `v` when `v > 0`, else `+0.0` (negatives, `±0.0`, NaN).
#[cfg(m4_fpu)]
#[inline(always)]
fn relu(v: f32) -> f32 {
    if v > 0.0 {
        v
    } else {
        0.0
    }
}

/// See [`crate::f32_layer`]; the caller checked the shapes, `B ≤ 2`, `init` readable for
/// `4·n_out` bytes and `y` for `n_out` channels.
#[cfg(m4_fpu)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn f32_layer<const B: usize>(
    w: &[u8],
    n_in: usize,
    n_out: usize,
    j0: usize,
    x: &[[f32; B]],
    init: *const u8,
    relu_on: bool,
    y: &mut [[f32; B]],
) {
    // SAFETY (all row pointers): row c < n_out, input j0 is inside w (2).
    let row = |c: usize| unsafe { w.as_ptr().add(4 * (c * n_in + j0)) };
    // Rows are 4·n_in bytes apart: all word-aligned when the first is.
    let aligned = (row(0) as usize) % 4 == 0;
    let per = if aligned { 8 / B } else { 4 / B };
    let (iters, rem) = (x.len() / per, x.len() % per);
    let (xp, yp) = (x.as_ptr().cast::<f32>(), y.as_mut_ptr().cast::<f32>());
    let mut c = 0;
    while c + 4 <= n_out {
        let rows = [row(c), row(c + 1), row(c + 2), row(c + 3)];
        // SAFETY: rows c .. c + 4 < n_out hold x.len() weights from j0 (2); x is a slice of
        // [f32; B]; init holds 4·n_out bytes and y n_out channels of B floats (the caller).
        unsafe {
            fused_tile::<B>(
                aligned,
                &rows,
                xp,
                iters,
                rem,
                init.add(4 * c),
                relu_on,
                yp.add(B * c),
            );
        }
        c += 4;
    }
    while c < n_out {
        // SAFETY: init holds 4·n_out bytes (the caller); row c < n_out (2).
        let i0 = f32::from_bits(unsafe { init.add(4 * c).cast::<u32>().read_unaligned() });
        let [s] = unsafe { tile_f32::<1, B>(&[row(c)], x, [i0]) };
        if let Some(out) = y.get_mut(c) {
            *out = if relu_on { s.map(relu) } else { s };
        }
        c += 1;
    }
}
