//! The golden-vector generator (used by `examples/make_golden.rs` and by `tests/golden.rs`, which
//! checks that the committed files are exactly what this code produces).

use super::{OwnedOut, OwnedTensors, Spec, Synth};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shield_core::golden::{encode_header, record_len, GoldenRecord, GOLDEN_HEADER_LEN};
use shield_core::{Bundle, Mode};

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
            match i % 40 {
                0 | 1 => obs = h.obs_mean.to_vec(),
                2 | 3 => obs.iter_mut().for_each(|x| *x *= 1e3),
                4 | 5 => act = h.act_low.to_vec(),
                6 | 7 => act = h.act_high.to_vec(),
                8 | 9 => act[0] = 1e6,
                10 | 11 => {
                    let j = rng.random_range(0..act.len());
                    act[j] = f32::NAN;
                }
                12 | 13 => act[0] = f32::NEG_INFINITY,
                _ => {}
            }
            (obs, act, mode)
        })
        .collect()
}

/// The golden file for `bundle_bytes`.
pub fn golden_file(bundle_bytes: &[u8]) -> Vec<u8> {
    let b = Bundle::parse(bundle_bytes).unwrap();
    let h = b.header();
    let (od, ad) = (usize::from(h.obs_dim), usize::from(h.act_dim));
    let inputs = golden_inputs(&b);
    let rl = record_len(od, ad);
    let mut out = vec![0u8; GOLDEN_HEADER_LEN + inputs.len() * rl + 4];
    encode_header(h.obs_dim, h.act_dim, b.crc(), inputs.len() as u32, &mut out);
    for (i, (obs, act, mode)) in inputs.iter().enumerate() {
        let rec = GoldenRecord::compute(&b, obs, act, *mode).unwrap();
        let at = GOLDEN_HEADER_LEN + i * rl;
        assert_eq!(rec.encode(od, ad, &mut out[at..at + rl]), rl);
    }
    let n = out.len() - 4;
    let crc = shield_core::crc32(&out[..n]);
    out[n..].copy_from_slice(&crc.to_le_bytes());
    out
}
