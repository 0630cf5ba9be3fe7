//! `fast == reference`, bit for bit: the three line-search strategies (scratch with the reference
//! kernels = the spec, first-layer reuse, reuse + blocked kernels) on random bundles and inputs,
//! f32 and int8, both rounding modes.

mod support;

use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shield_core::{Bundle, LineSearch, Mode, Precision, Rounding};
use support::{Spec, Synth};

fn random_spec(seed: u64) -> Spec {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    let widths = |r: &mut ChaCha8Rng, lo: usize, hi: usize| -> Vec<usize> {
        (0..r.random_range(lo..=hi))
            .map(|_| r.random_range(1..=40))
            .collect()
    };
    Spec {
        obs: r.random_range(1..=12),
        act: r.random_range(1..=4),
        rows: r.random_range(1..=5),
        trunk: widths(&mut r, 1, 3),
        head: widths(&mut r, 0, 2),
        policy: widths(&mut r, 0, 2),
        with_main: r.random(),
        rounding: if r.random() {
            Rounding::Double
        } else {
            Rounding::Single
        },
        line_search_n: r.random_range(1..=12),
        phi_inv_beta: r.random_range(-1.0..3.0),
        seed,
    }
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

const HOW: [LineSearch; 3] = [LineSearch::Scratch, LineSearch::Reuse, LineSearch::Blocked];

fn check_bundle(s: &Synth, bytes: &[u8], inputs: u64) {
    let b = Bundle::parse(bytes).unwrap();
    // Transposed f32 weights (`filter_with_panels`): this bundle's own, and, to exercise the
    // weight-identity check, panels of another copy of an f32 bundle (never used for `b`).
    let mut own = vec![0.0f32; b.f32_panels_len()];
    let own = b.f32_panels(&mut own);
    assert_eq!(own.is_some(), b.header().precision == Precision::F32);
    let other_bytes = s.f32_owned().to_bytes();
    let other = Bundle::parse(&other_bytes).unwrap();
    let mut other_buf = vec![0.0f32; other.f32_panels_len()];
    let other = other.f32_panels(&mut other_buf).unwrap();
    assert!(b.f32_panels(&mut []).is_none() || b.f32_panels_len() == 0);
    let mut rng = ChaCha8Rng::seed_from_u64(s.spec.seed ^ 0xF00D);
    for i in 0..inputs {
        let obs = s.random_obs(&mut rng);
        let mut act = s.random_act(&mut rng);
        // Some proposals outside the bounds (clipped by the filter) and some non-finite.
        if i % 7 == 3 {
            act[0] = 10.0;
        }
        if i % 11 == 5 {
            act[0] = f32::NAN;
        }
        let mut a_ref = vec![0.0f32; act.len()];
        let mut a_fast = a_ref.clone();
        b.shield_action_with(&obs, &mut a_ref, LineSearch::Scratch)
            .unwrap();
        b.shield_action(&obs, &mut a_fast).unwrap();
        assert_eq!(bits(&a_ref), bits(&a_fast), "shield action");
        if b.has_main_policy() {
            b.main_action_with(&obs, &mut a_ref, LineSearch::Scratch)
                .unwrap();
            b.main_action(&obs, &mut a_fast).unwrap();
            assert_eq!(bits(&a_ref), bits(&a_fast), "main action");
        }
        let z: Vec<_> = HOW
            .iter()
            .map(|&h| b.z_beta_with(&obs, &act, h).map(f32::to_bits))
            .collect();
        assert_eq!(z[0], z[1], "reuse z_beta differs from reference");
        assert_eq!(z[0], z[2], "blocked z_beta differs from reference");
        for mode in [Mode::Train, Mode::Eval] {
            let d: Vec<_> = HOW
                .iter()
                .map(|&h| b.filter_with(&obs, &act, mode, h).unwrap())
                .collect();
            assert!(
                d[0].same_bits(&d[1]),
                "{mode:?} reuse {:?} != reference {:?}",
                d[1],
                d[0]
            );
            assert!(
                d[0].same_bits(&d[2]),
                "{mode:?} blocked {:?} != reference {:?}",
                d[2],
                d[0]
            );
            assert!(d[0].same_bits(&b.filter(&obs, &act, mode).unwrap()));
            for p in own.iter().chain([&other]) {
                let dp = b.filter_with_panels(&obs, &act, mode, p).unwrap();
                assert!(
                    d[0].same_bits(&dp),
                    "{mode:?} with panels {dp:?} != reference {:?}",
                    d[0]
                );
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn strategies_agree_f32(seed in any::<u64>()) {
        let s = Synth::new(&random_spec(seed));
        check_bundle(&s, &s.f32_owned().to_bytes(), 24);
    }

    #[test]
    fn strategies_agree_int8(seed in any::<u64>()) {
        let s = Synth::new(&random_spec(seed));
        check_bundle(&s, &s.int8_owned(32).to_bytes(), 24);
    }
}

/// The paper's size, where the blocked kernels take their vector paths (widths 256).
#[test]
fn strategies_agree_paper_size() {
    let s = Synth::new(&Spec::paper(3));
    check_bundle(&s, &s.f32_owned().to_bytes(), 12);
    check_bundle(&s, &s.int8_owned(64).to_bytes(), 12);
}
