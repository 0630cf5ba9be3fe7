//! The golden-vector generator (used by `examples/make_golden.rs` and by `tests/golden.rs`, which
//! checks that the committed files are exactly what this code produces).
//!
//! Five golden files over four bundles ([`golden_sets`], `weights/README-golden.md`): the
//! original int8 file (version 1, kept bit for bit) and four version-2 files whose records also
//! pin the main policy's action: more inputs for the original bundle (signed-zero proposals), the
//! same networks as an f32 bundle, and one int8 bundle whose last trunk layer requantizes without
//! ReLU with power-of-two multipliers (so negative ties occur), in both rounding modes.

use super::{Owned, OwnedOut, OwnedTensors, Spec, Synth};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shield_core::golden::{GOLDEN_VERSION, GOLDEN_VERSION_MAIN};
use shield_core::qmlp::{self, I8Layer, Out};
use shield_core::{requantize, Bundle, I8Output, Mode, Rounding, Tensors};

/// Seed of golden v1.
pub const GOLDEN_SEED: u64 = 20_261_212;
/// Records in golden v1.
pub const GOLDEN_RECORDS: usize = 1200;

/// The golden bundle: the small odd-width spec, int8, double rounding, with one trunk channel at
/// shift 30 and one at shift −31 (the extremes of the valid range).
pub fn golden_bundle() -> Vec<u8> {
    let s = Synth::new(&Spec::small(GOLDEN_SEED));
    let mut o = s.int8_owned(256);
    if let OwnedTensors::I8 {
        out: OwnedOut::Requant { q, shift, .. },
        ..
    } = &mut o.trunk.layers[1].t
    {
        shift[0] = 30u8;
        q[0..4].copy_from_slice(&(1i32 << 30).to_le_bytes());
        shift[1] = (-31i8) as u8;
    }
    o.header.task = heapless::String::try_from("golden-v1").unwrap();
    o.header.margin = 0.01;
    o.to_bytes()
}

/// The edge case of record `i` shared by every golden file (records `i % 40 < 14`): the
/// normalised-zero observation, ×1000 observations, actions on and beyond the bounds, NaN and −inf
/// proposals. Returns whether record `i` is one (the NaN case draws its component from `rng`).
fn edge_case(
    i: usize,
    h: &shield_core::Header,
    obs: &mut Vec<f32>,
    act: &mut Vec<f32>,
    rng: &mut ChaCha8Rng,
) -> bool {
    match i % 40 {
        0 | 1 => *obs = h.obs_mean.to_vec(),
        2 | 3 => obs.iter_mut().for_each(|x| *x *= 1e3),
        4 | 5 => *act = h.act_low.to_vec(),
        6 | 7 => *act = h.act_high.to_vec(),
        8 | 9 => act[0] = 1e6,
        10 | 11 => {
            let j = rng.random_range(0..act.len());
            act[j] = f32::NAN;
        }
        12 | 13 => act[0] = f32::NEG_INFINITY,
        _ => return false,
    }
    true
}

/// The inputs: random observations and actions, plus edge cases (normalised-zero observation,
/// observations far outside the calibrated range, actions on and beyond the bounds, non-finite
/// proposals for the fail-safe path); modes alternate.
pub fn golden_inputs(b: &Bundle<'_>) -> Vec<(Vec<f32>, Vec<f32>, Mode)> {
    let s = Synth::new(&Spec::small(GOLDEN_SEED));
    let h = b.header();
    let mut rng = ChaCha8Rng::seed_from_u64(GOLDEN_SEED ^ 0x601D);
    (0..GOLDEN_RECORDS)
        .map(|i| {
            let mode = if i % 2 == 0 { Mode::Train } else { Mode::Eval };
            let mut obs = s.random_obs(&mut rng);
            let mut act = s.random_act(&mut rng);
            edge_case(i, h, &mut obs, &mut act, &mut rng);
            (obs, act, mode)
        })
        .collect()
}

/// The golden file (version 1) for `bundle_bytes`.
pub fn golden_file(bundle_bytes: &[u8]) -> Vec<u8> {
    let b = Bundle::parse(bundle_bytes).unwrap();
    encode_file(GOLDEN_VERSION, &b, &golden_inputs(&b))
}

/// A golden file of `version` with the records of `inputs` computed with `b`.
pub fn encode_file(version: u16, b: &Bundle<'_>, inputs: &[(Vec<f32>, Vec<f32>, Mode)]) -> Vec<u8> {
    bundle_build::golden_file(version, b, inputs).unwrap()
}

/// Records in each version-2 golden file.
pub const WIDE_RECORDS: usize = 600;
/// Seed of the version-2 inputs (xor-ed with the bundle's seed).
pub const WIDE_SEED: u64 = 0x0057_1DE5;
/// Seed of the ties bundles' networks.
pub const TIES_SEED: u64 = 20_261_213;

/// One committed golden file and the bundle it belongs to.
pub struct GoldenSet {
    /// File name of the bundle under `weights/`.
    pub bundle_name: &'static str,
    /// File name of the golden file under `weights/`.
    pub golden_name: &'static str,
    pub bundle: Vec<u8>,
    pub golden: Vec<u8>,
}

/// The inputs of a version-2 file: [`golden_inputs`]' mix (normalised-zero and ×1000
/// observations, actions on and beyond the bounds, NaN and −inf proposals) plus proposals with
/// `−0.0` and `+0.0` components, some at the normalised-zero observation; modes alternate.
pub fn wide_inputs(s: &Synth, h: &shield_core::Header) -> Vec<(Vec<f32>, Vec<f32>, Mode)> {
    let mut rng = ChaCha8Rng::seed_from_u64(s.spec.seed ^ WIDE_SEED);
    (0..WIDE_RECORDS)
        .map(|i| {
            let mode = if i % 2 == 0 { Mode::Train } else { Mode::Eval };
            let mut obs = s.random_obs(&mut rng);
            let mut act = s.random_act(&mut rng);
            let last = act.len() - 1;
            if edge_case(i, h, &mut obs, &mut act, &mut rng) {
                return (obs, act, mode);
            }
            match i % 40 {
                14..=17 => act[0] = -0.0,
                18..=21 => act[last] = -0.0,
                22..=25 => act.fill(-0.0),
                26..=29 => act.fill(0.0),
                30 | 31 => {
                    obs = h.obs_mean.to_vec();
                    act.fill(-0.0);
                }
                _ => {}
            }
            (obs, act, mode)
        })
        .collect()
}

/// The f32 bundle: the golden networks unquantized (same header, margin 0.01).
pub fn f32_bundle() -> Vec<u8> {
    let s = Synth::new(&Spec::small(GOLDEN_SEED));
    let mut o = s.f32_owned();
    o.header.task = heapless::String::try_from("golden-v1-f32").unwrap();
    o.header.margin = 0.01;
    o.to_bytes()
}

/// The networks of the ties bundles: the small spec from [`TIES_SEED`] with the last trunk layer
/// linear (no ReLU).
pub fn ties_synth() -> Synth {
    let mut s = Synth::new(&Spec::small(TIES_SEED));
    s.trunk.layers[1].relu = false;
    s.set_median_thresholds();
    s
}

/// Coarsening of the linear trunk layer's integer weights in the ties bundles (weights and bias
/// divided by it, multipliers multiplied by it): smaller accumulators, larger multipliers, so an
/// exact tie (`1 / 2^(1 − shift)` of the accumulators) is frequent.
pub const TIES_COARSEN: i32 = 16;

/// The ties bundle, int8 in `rounding`: [`ties_synth`] quantized, the linear trunk layer
/// coarsened by [`TIES_COARSEN`], then each of its multipliers rounded to a power of two
/// (`q = 2^30`, real multiplier `2^(shift − 1)`), so an accumulator ≡ `2^-shift` modulo
/// `2^(1 − shift)` is an exact tie of the requantization. Thresholds at the median int8
/// certificate of the double-rounding bundle (the same header numbers in both modes), margin 0.01.
pub fn ties_bundle(rounding: Rounding) -> Vec<u8> {
    let s = ties_synth();
    let mut o = s.int8_owned(256);
    if let OwnedTensors::I8 {
        w,
        b,
        out: OwnedOut::Requant { q, shift, .. },
        ..
    } = &mut o.trunk.layers[1].t
    {
        let k = f64::from(TIES_COARSEN);
        for x in w.iter_mut() {
            *x = ((f64::from(*x as i8) / k).round() as i8) as u8;
        }
        for bc in b.chunks_exact_mut(4) {
            let v = f64::from(i32::from_le_bytes([bc[0], bc[1], bc[2], bc[3]]));
            bc.copy_from_slice(&((v / k).round() as i32).to_le_bytes());
        }
        for (qc, sc) in q.chunks_exact_mut(4).zip(shift.iter_mut()) {
            let m = k
                * f64::from(i32::from_le_bytes([qc[0], qc[1], qc[2], qc[3]]))
                * 2f64.powi(i32::from(*sc as i8) - 31);
            let e = m.log2().round() as i32;
            assert!(
                (-30..=-1).contains(&e),
                "multiplier {m} out of the tie-friendly range"
            );
            qc.copy_from_slice(&(1i32 << 30).to_le_bytes());
            *sc = ((e + 1) as i8) as u8;
        }
    } else {
        unreachable!("the trunk's last layer requantizes")
    }
    o.header.task = heapless::String::try_from("golden-v1-ties").unwrap();
    o.header.margin = 0.01;
    o.header.rounding = Rounding::Double;
    let med = median_z(&s, &o);
    o.header.train_threshold = med;
    o.header.eval_threshold = med;
    o.header.rounding = rounding;
    o.to_bytes()
}

/// The signed-zero bundle: [`golden_bundle`]'s networks with a ReLU on the μ head's
/// dequantizing output layer, row 0 of that layer all zero (weights, bias) with a negative scale,
/// and Φ⁻¹(β) = −0.0. Row 0's pre-activation is then `f32(0) × (negative scale) = −0.0` on every
/// input, and `z_r = μ_r + (−0.0 × σ_r) = μ_r` keeps the sign of μ; whenever the other rows'
/// ReLU outputs are zero too, `z_beta` is row 0's zero. `f32::max(−0.0, 0.0)` made that `+0.0` on
/// x86-64 and `−0.0` on the Cortex-M4 (`fmaxf`); `fmlp::relu` makes it `+0.0` on both.
/// Thresholds at the median certificate, margin 0.01.
pub fn zero_bundle() -> Vec<u8> {
    let s = Synth::new(&Spec::small(GOLDEN_SEED));
    let mut o = s.int8_owned(256);
    let last = o.mu.layers.last_mut().unwrap();
    last.relu = true;
    let n_in = usize::from(last.n_in);
    if let OwnedTensors::I8 {
        w,
        b,
        out: OwnedOut::Dequant { scale },
        ..
    } = &mut last.t
    {
        w[..n_in].fill(0);
        b[..4].fill(0);
        let s0 = f32::from_le_bytes([scale[0], scale[1], scale[2], scale[3]]);
        scale[..4].copy_from_slice(&(-s0.abs()).to_le_bytes());
    } else {
        unreachable!("the μ head's last layer dequantizes")
    }
    o.header.task = heapless::String::try_from("golden-v1-zero").unwrap();
    o.header.phi_inv_beta = -0.0;
    o.header.margin = 0.01;
    let med = median_z(&s, &o);
    o.header.train_threshold = med;
    o.header.eval_threshold = med;
    o.to_bytes()
}

/// Median certificate of `o` on random inputs (so the switch and the line search take every
/// branch).
fn median_z(s: &Synth, o: &Owned) -> f32 {
    let bytes = o.to_bytes();
    let b = Bundle::parse(&bytes).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(s.spec.seed ^ 0x5EED);
    let mut zs: Vec<f32> = (0..201)
        .map(|_| {
            let (obs, act) = (s.random_obs(&mut rng), s.random_act(&mut rng));
            b.z_beta(&obs, &act).unwrap()
        })
        .collect();
    zs.sort_by(f32::total_cmp);
    zs[zs.len() / 2]
}

/// Exact requantization ties of the last trunk layer over the `z_beta(obs, proposed)`
/// evaluations of `inputs` (finite proposals), recomputed from the bundle's integers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Ties {
    /// Ties with a positive accumulator.
    pub positive: usize,
    /// Ties with a negative accumulator whose output lands inside the int8 range.
    pub negative: usize,
    /// Of those, ties where the two rounding modes give different outputs (−1.5 ↦ −2 / −1).
    pub negative_differing: usize,
}

/// Count the ties of the linear trunk layer (layer 1) of `b`, run in `b`'s own rounding mode.
pub fn count_ties(b: &Bundle<'_>, inputs: &[(Vec<f32>, Vec<f32>, Mode)]) -> Ties {
    let h = b.header();
    let mode = h.rounding;
    let trunk = &b.parts().drc.trunk;
    let (l0, l1) = (&trunk.layers[0], &trunk.layers[1]);
    assert!(l0.relu && !l1.relu);
    let (v0, v1) = (I8Layer::of(l0).unwrap(), I8Layer::of(l1).unwrap());
    let Tensors::I8 {
        output:
            I8Output::Requant {
                multiplier,
                shift,
                out_zero,
            },
        ..
    } = &l1.tensors
    else {
        unreachable!()
    };
    let mut t = Ties::default();
    for (obs, act, _) in inputs {
        if act.iter().any(|a| !a.is_finite()) {
            continue;
        }
        let mut x: Vec<f32> = (0..obs.len())
            .map(|i| (obs[i] - h.obs_mean[i]) / h.obs_std[i])
            .collect();
        x.extend_from_slice(act);
        let mut xq = vec![0i8; x.len()];
        qmlp::quantize_input(&x, trunk.input_scale, trunk.input_zero, &mut xq);
        let mut y0 = vec![0i8; v0.n_out];
        qmlp::reference::dense_i8(&v0, mode, &xq, Out::Int8(&mut y0));
        let mut acc = vec![0i32; v1.n_out];
        qmlp::reference::partial_i8(&v1, &y0, &mut acc);
        for (c, &a) in acc.iter().enumerate() {
            let q = i32::from_le_bytes(multiplier[4 * c..4 * c + 4].try_into().unwrap());
            let s = shift[c] as i8;
            let tb = 31 - i32::from(s);
            let p = i128::from(a) * i128::from(q);
            if p.rem_euclid(1i128 << tb) != 1i128 << (tb - 1) {
                continue;
            }
            if a > 0 {
                t.positive += 1;
                continue;
            }
            let out = |m| requantize(a, q, s, m).saturating_add(i32::from(*out_zero));
            if (-128..=127).contains(&out(mode)) {
                t.negative += 1;
                if out(Rounding::Double) != out(Rounding::Single) {
                    t.negative_differing += 1;
                }
            }
        }
    }
    t
}

/// Every committed golden file, in order: the version-1 file, then the version-2 files.
pub fn golden_sets() -> Vec<GoldenSet> {
    let v1 = golden_bundle();
    let mut sets = vec![GoldenSet {
        bundle_name: "golden-v1.bin",
        golden_name: "golden-v1.golden",
        golden: golden_file(&v1),
        bundle: v1.clone(),
    }];
    let main_synth = Synth::new(&Spec::small(GOLDEN_SEED));
    let ties_synth = ties_synth();
    for (bundle_name, golden_name, bundle, synth) in [
        ("golden-v1.bin", "golden-v1-main.golden", v1, &main_synth),
        (
            "golden-v1-f32.bin",
            "golden-v1-f32.golden",
            f32_bundle(),
            &main_synth,
        ),
        (
            "golden-v1-ties-double.bin",
            "golden-v1-ties-double.golden",
            ties_bundle(Rounding::Double),
            &ties_synth,
        ),
        (
            "golden-v1-ties-single.bin",
            "golden-v1-ties-single.golden",
            ties_bundle(Rounding::Single),
            &ties_synth,
        ),
        (
            "golden-v1-zero.bin",
            "golden-v1-zero.golden",
            zero_bundle(),
            &main_synth,
        ),
    ] {
        let golden = {
            let b = Bundle::parse(&bundle).unwrap();
            let inputs = wide_inputs(synth, b.header());
            if golden_name.contains("ties") {
                let t = count_ties(&b, &inputs);
                assert!(
                    t.negative >= 100 && t.negative_differing >= 100 && t.positive >= 100,
                    "{golden_name}: too few requantization ties: {t:?}"
                );
            }
            let file = encode_file(GOLDEN_VERSION_MAIN, &b, &inputs);
            if golden_name.contains("zero") {
                // Enough certificates are row 0's zero (+0.0 now on every target).
                let zeros = inputs
                    .iter()
                    .filter(|(o, a, _)| b.z_beta(o, a).is_ok_and(|z| z.to_bits() == 0))
                    .count();
                assert!(zeros >= 50, "{golden_name}: only {zeros} zero certificates");
            }
            file
        };
        sets.push(GoldenSet {
            bundle_name,
            golden_name,
            bundle,
            golden,
        });
    }
    sets
}
