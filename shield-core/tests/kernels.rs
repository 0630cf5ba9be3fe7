//! Kernel level: the blocked fast kernels equal the reference kernels bit for bit for every block
//! size (the 32-bit build uses a smaller block than the host), with and without first-layer
//! partial sums, including int8 layers driven to the accumulator extremes.

use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shield_core::fmlp::{self, F32Layer};
use shield_core::qmlp::{self, I8Layer, Out};
use shield_core::{I8Output, Layer, Rounding, Tensors, MAX_WIDTH};

fn f32_case<const B: usize>(r: &mut ChaCha8Rng, kernel: fmlp::F32Kernel) {
    let (n_in, n_out) = (r.random_range(1..=MAX_WIDTH), r.random_range(1..=40));
    let w: Vec<u8> = (0..n_in * n_out)
        .flat_map(|_| r.random_range(-1.0f32..1.0).to_le_bytes())
        .collect();
    let b: Vec<u8> = (0..n_out)
        .flat_map(|_| r.random_range(-1.0f32..1.0).to_le_bytes())
        .collect();
    let layer = Layer {
        n_in: n_in as u16,
        n_out: n_out as u16,
        relu: r.random(),
        tensors: Tensors::F32 {
            weights: &w,
            bias: &b,
        },
    };
    let l = F32Layer::of(&layer).unwrap();
    let xs: Vec<Vec<f32>> = (0..B)
        .map(|_| (0..n_in).map(|_| r.random_range(-3.0..3.0)).collect())
        .collect();
    let j0 = r.random_range(0..n_in);
    let mut block = [[0.0f32; B]; MAX_WIDTH];
    let mut tail = [[0.0f32; B]; MAX_WIDTH];
    for (bi, x) in xs.iter().enumerate() {
        for j in 0..n_in {
            block[j][bi] = x[j];
            if j >= j0 {
                tail[j - j0][bi] = x[j];
            }
        }
    }
    let mut y = [[0.0f32; B]; MAX_WIDTH];
    fmlp::dense_f32_block_with(kernel, &l, fmlp::Start::Bias, &block, &mut y);
    let mut yp = [[0.0f32; B]; MAX_WIDTH];
    // The transposed-panel kernel (`shield_kernels::f32_sums_panel`), layout as documented:
    // panel[(g·n_in + j)·8 + l] = w[8g + l][j] for whole groups of eight channels.
    let groups = n_out / 8;
    let mut panel = vec![0.0f32; groups * 8 * n_in];
    for g in 0..groups {
        for j in 0..n_in {
            for lane in 0..8 {
                let at = ((8 * g + lane) * n_in + j) * 4;
                panel[(g * n_in + j) * 8 + lane] =
                    f32::from_le_bytes(w[at..at + 4].try_into().unwrap());
            }
        }
    }
    let bias = |c: usize| f32::from_le_bytes(b[4 * c..4 * c + 4].try_into().unwrap());
    let act = |v: f32| if l.relu { fmlp::relu(v) } else { v };
    let mut yk = [[f32::NAN; B]; MAX_WIDTH];
    let ran = shield_kernels::f32_sums_panel(
        &w,
        &panel,
        n_in,
        n_out,
        0,
        &block[..n_in],
        &bias,
        &mut |c, s: [f32; B]| {
            yk[c] = s.map(act);
        },
    );
    assert_eq!(
        ran,
        shield_kernels::accelerated() && cfg!(target_arch = "x86_64")
    );
    for (bi, x) in xs.iter().enumerate() {
        let mut want = vec![0.0f32; n_out];
        fmlp::reference::dense_f32(&l, x, &mut want);
        let mut partial = vec![0.0f32; n_out];
        fmlp::reference::partial_f32(&l, &x[..j0], &mut partial);
        if ran {
            let mut ykp = [[f32::NAN; B]; MAX_WIDTH];
            let init = |c: usize| partial[c];
            shield_kernels::f32_sums_panel(
                &w,
                &panel,
                n_in,
                n_out,
                j0,
                &tail[..n_in - j0],
                &init,
                &mut |c, s: [f32; B]| {
                    ykp[c] = s.map(act);
                },
            );
            for c in 0..n_out {
                assert_eq!(
                    yk[c][bi].to_bits(),
                    want[c].to_bits(),
                    "f32 panel B={B} c={c}"
                );
                assert_eq!(
                    ykp[c][bi].to_bits(),
                    want[c].to_bits(),
                    "f32 panel partial B={B} c={c}"
                );
            }
        }
        fmlp::dense_f32_block_with(
            kernel,
            &l,
            fmlp::Start::Partial(&partial, j0),
            &tail,
            &mut yp,
        );
        for c in 0..n_out {
            assert_eq!(
                y[c][bi].to_bits(),
                want[c].to_bits(),
                "f32 {kernel:?} B={B} c={c}"
            );
            assert_eq!(
                yp[c][bi].to_bits(),
                want[c].to_bits(),
                "f32 {kernel:?} partial B={B} c={c}"
            );
        }
    }
}

fn i8_case<const B: usize>(r: &mut ChaCha8Rng, extreme: bool, kernel: qmlp::I8Kernel) {
    let n_in = if extreme {
        MAX_WIDTH
    } else {
        r.random_range(1..=MAX_WIDTH)
    };
    // Multiples of 8 often: the fused packed kernel takes whole groups of eight channels.
    let n_out = if r.random() {
        8 * r.random_range(1..=5)
    } else {
        r.random_range(1..=40)
    };
    let w: Vec<u8> = (0..n_in * n_out)
        .map(|_| if extreme { 127i8 } else { r.random_range(-127i8..=127) } as u8)
        .collect();
    let limit = (1i32 << 30) + ((1 << 30) - 1) - (n_in as i32) * 127 * 255;
    let b: Vec<u8> = (0..n_out)
        .flat_map(|_| r.random_range(-limit..=limit).to_le_bytes())
        .collect();
    let q: Vec<u8> = (0..n_out)
        .flat_map(|_| r.random_range(0..i32::MAX).to_le_bytes())
        .collect();
    let shift: Vec<u8> = (0..n_out)
        .map(|_| r.random_range(-31i8..=30) as u8)
        .collect();
    let scale: Vec<u8> = (0..n_out)
        .flat_map(|_| r.random_range(1e-6f32..1e-2).to_le_bytes())
        .collect();
    let in_zero: i8 = if extreme { 127 } else { r.random() };
    let out_zero: i8 = r.random();
    let dequant = r.random::<bool>();
    let output = if dequant {
        I8Output::Dequant { scale: &scale }
    } else {
        I8Output::Requant {
            multiplier: &q,
            shift: &shift,
            out_zero,
        }
    };
    let layer = Layer {
        n_in: n_in as u16,
        n_out: n_out as u16,
        relu: r.random(),
        tensors: Tensors::I8 {
            weights: &w,
            bias: &b,
            in_zero,
            output,
        },
    };
    let l = I8Layer::of(&layer).unwrap();
    let mode = if r.random() {
        Rounding::Double
    } else {
        Rounding::Single
    };
    // Extreme inputs: x = -128 with zero point 127 gives x - z = -255 everywhere.
    let xs: Vec<Vec<i8>> = (0..B)
        .map(|_| {
            (0..n_in)
                .map(|_| if extreme { -128 } else { r.random() })
                .collect()
        })
        .collect();
    let j0 = r.random_range(0..n_in);
    let mut block = [[0.0f32; B]; MAX_WIDTH];
    let mut tail = [[0.0f32; B]; MAX_WIDTH];
    for (bi, x) in xs.iter().enumerate() {
        for j in 0..n_in {
            let c = f32::from(i16::from(x[j]) - i16::from(in_zero));
            block[j][bi] = c;
            if j >= j0 {
                tail[j - j0][bi] = c;
            }
        }
    }
    let mut y = [[0.0f32; B]; MAX_WIDTH];
    qmlp::dense_i8_block_with(kernel, &l, mode, qmlp::Start::Bias, &block, &mut y, B);
    let mut yp = [[0.0f32; B]; MAX_WIDTH];
    for (bi, x) in xs.iter().enumerate() {
        let mut partial = vec![0i32; n_out];
        qmlp::reference::partial_i8(&l, &x[..j0], &mut partial);
        qmlp::dense_i8_block_with(
            kernel,
            &l,
            mode,
            qmlp::Start::Partial(&partial, j0),
            &tail,
            &mut yp,
            B,
        );
        let mut want_q = vec![0i8; n_out];
        let mut want_f = vec![0f32; n_out];
        if dequant {
            qmlp::reference::dense_i8(&l, mode, x, Out::Float(&mut want_f));
        } else {
            qmlp::reference::dense_i8(&l, mode, x, Out::Int8(&mut want_q));
            for (f, q) in want_f.iter_mut().zip(&want_q) {
                *f = f32::from(i16::from(*q) - i16::from(out_zero));
            }
        }
        for c in 0..n_out {
            assert_eq!(
                y[c][bi].to_bits(),
                want_f[c].to_bits(),
                "i8 {kernel:?} B={B} c={c} extreme={extreme}"
            );
            assert_eq!(
                yp[c][bi].to_bits(),
                want_f[c].to_bits(),
                "i8 {kernel:?} partial B={B} c={c}"
            );
        }
        // The packed path (activations kept as i16 between int8 layers): from the bias over
        // the whole input and from this candidate's partial sums over the tail, for the first
        // `lanes` candidates; the others keep their values.
        let lanes = r.random_range(1..=B);
        let mut xp = qmlp::Packed::<B>::new();
        let mut xt = qmlp::Packed::<B>::new();
        for (b, x) in xs.iter().enumerate() {
            for (j, xj) in x.iter().enumerate() {
                let c = i16::from(*xj) - i16::from(in_zero);
                xp.set(j, b, c);
                if j >= j0 {
                    xt.set(j - j0, b, c);
                }
            }
        }
        let mut partial = vec![0i32; n_out];
        qmlp::reference::partial_i8(&l, &x[..j0], &mut partial);
        for (start, input) in [
            (qmlp::Start::Bias, &xp),
            (qmlp::Start::Partial(&partial, j0), &xt),
        ] {
            const KEEP: i16 = 777;
            let mut yq = qmlp::Packed::<B>::new();
            let mut yf = [[f32::from(KEEP); B]; MAX_WIDTH];
            for c in 0..MAX_WIDTH {
                for b in 0..B {
                    yq.set(c, b, KEEP);
                }
            }
            let out = if dequant {
                qmlp::PackedOut::Float(&mut yf)
            } else {
                qmlp::PackedOut::Packed(&mut yq)
            };
            qmlp::dense_i8_packed(&l, mode, start, input, out, lanes);
            for c in 0..n_out {
                let got = if dequant {
                    yf[c][bi]
                } else {
                    f32::from(yq.get(c, bi))
                };
                let want = if bi < lanes {
                    want_f[c]
                } else {
                    f32::from(KEEP)
                };
                assert_eq!(
                    got.to_bits(),
                    want.to_bits(),
                    "i8 packed B={B} lanes={lanes} c={c} bi={bi} extreme={extreme} {mode:?}"
                );
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn blocked_kernels_equal_reference(seed in any::<u64>()) {
        let mut r = ChaCha8Rng::seed_from_u64(seed);
        // Both f32 loops and all three int8 loops, whichever this target's defaults are; block
        // sizes of both targets (1, 2 on the Cortex-M4; 1, 10 on 64-bit hosts) and others.
        for kernel in [fmlp::F32Kernel::Portable, fmlp::F32Kernel::Simd] {
            f32_case::<1>(&mut r, kernel);
            f32_case::<2>(&mut r, kernel);
            f32_case::<3>(&mut r, kernel);
            f32_case::<4>(&mut r, kernel);
            f32_case::<10>(&mut r, kernel);
        }
        for kernel in [qmlp::I8Kernel::Dot, qmlp::I8Kernel::Pairs, qmlp::I8Kernel::Simd] {
            for extreme in [false, true] {
                i8_case::<1>(&mut r, extreme, kernel);
                i8_case::<2>(&mut r, extreme, kernel);
                i8_case::<4>(&mut r, extreme, kernel);
                i8_case::<5>(&mut r, extreme, kernel);
                i8_case::<10>(&mut r, extreme, kernel);
            }
        }
    }
}

/// The accelerated kernels above really ran where the CPU allows: `shield_kernels`' own `cpuid`
/// detection (it is `no_std`) agrees with std's.
#[cfg(target_arch = "x86_64")]
#[test]
fn accelerated_kernels_run_where_the_cpu_has_avx2() {
    assert_eq!(
        shield_kernels::accelerated(),
        std::is_x86_feature_detected!("avx2")
    );
}

/// The vectorised output stage (`shield_kernels::requant_double_centred`, AVX2) equals the
/// scalar rule (`qmlp::requant_clamp`, centred) on random and extreme accumulators, every
/// shift and multipliers up to `i32::MAX`, with and without ReLU.
#[test]
fn vector_requantization_equals_the_scalar_rule() {
    let mut r = ChaCha8Rng::seed_from_u64(13);
    let edges = [i32::MIN, i32::MIN + 1, -1, 0, 1, i32::MAX - 1, i32::MAX];
    for case in 0..20_000 {
        let q = match case % 4 {
            0 => i32::MAX,
            1 => 1 << 30,
            _ => r.random_range(0..=i32::MAX),
        };
        let shift = r.random_range(-31i8..=30);
        let out_zero: i8 = r.random();
        let relu: bool = r.random();
        let lo = if relu { i32::from(out_zero) } else { -128 };
        let acc: [i32; 10] = std::array::from_fn(|i| match r.random_range(0..4) {
            0 => edges[(case + i) % edges.len()],
            1 => r.random(),
            _ => r.random_range(-70_000..70_000),
        });
        let mut got = [0.0f32; 10];
        if !shield_kernels::requant_double_centred(&acc, q, shift, out_zero, lo, &mut got) {
            return; // no AVX2 here: the scalar rule is the only one
        }
        for (a, g) in acc.iter().zip(got) {
            let want = qmlp::requant_clamp(*a, q, shift, out_zero, relu, Rounding::Double);
            let want = (i32::from(want) - i32::from(out_zero)) as f32;
            assert_eq!(
                g.to_bits(),
                want.to_bits(),
                "acc={a} q={q} shift={shift} oz={out_zero}"
            );
        }
    }
}
