//! Line-search and switch semantics, fail-safe behaviour and run-time input errors.

mod support;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use shield_core::filter::candidate;
use shield_core::{Bundle, FilterError, Mode, MAX_ACT};
use support::{Owned, Spec, Synth};

fn bundles() -> Vec<(Synth, Owned)> {
    (0..4u64)
        .flat_map(|seed| {
            let s = Synth::new(&Spec::small(100 + seed));
            let f = s.f32_owned();
            let q = s.int8_owned(64);
            [(s.clone(), f), (s, q)]
        })
        .collect()
}

fn with_thresholds(o: &Owned, train: f32, eval: f32, margin: f32) -> Vec<u8> {
    let mut o = o.clone();
    o.header.train_threshold = train;
    o.header.eval_threshold = eval;
    o.header.margin = margin;
    o.to_bytes()
}

fn arr(a: &[f32]) -> [f32; MAX_ACT] {
    let mut o = [0.0; MAX_ACT];
    o[..a.len()].copy_from_slice(a);
    o
}

/// z_beta of every candidate in scan order, and a_h.
fn scan(b: &Bundle, obs: &[f32], a: &[f32]) -> (Vec<f32>, [f32; MAX_ACT]) {
    let n = b.header().line_search_n;
    let act = a.len();
    let mut a_h = vec![0.0; act];
    b.shield_action(obs, &mut a_h).unwrap();
    let (a, a_h) = (arr(a), arr(&a_h));
    let zs = (0..=n)
        .map(|i| {
            let c = if i == 0 {
                a
            } else {
                candidate(i, n, &a, &a_h).1
            };
            b.z_beta(obs, &c[..act]).unwrap()
        })
        .collect();
    (zs, a_h)
}

#[test]
fn eval_k1_when_proposed_passes() {
    for (s, o) in bundles() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..10 {
            let obs = s.random_obs(&mut rng);
            let a = s.random_act(&mut rng);
            let base = Bundle::parse(&o.to_bytes())
                .unwrap()
                .z_beta(&obs, &a)
                .unwrap();
            // Threshold exactly at z(a): passes (<=), with and without a margin.
            for (thr, margin) in [(base, 0.0), (base + 0.25, 0.25)] {
                let bytes = with_thresholds(&o, 0.0, thr, margin);
                let b = Bundle::parse(&bytes).unwrap();
                let d = b.filter(&obs, &a, Mode::Eval).unwrap();
                assert_eq!((d.k, d.candidates, d.intervened), (1.0, 1, false));
                assert_eq!(d.action(), &a[..]);
                assert_eq!(d.z_beta.to_bits(), base.to_bits());
            }
        }
    }
}

#[test]
fn eval_largest_passing_k() {
    let mut checked = 0;
    for (s, o) in bundles() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for _ in 0..20 {
            let obs = s.random_obs(&mut rng);
            let a = s.random_act(&mut rng);
            let b0_bytes = o.to_bytes();
            let b0 = Bundle::parse(&b0_bytes).unwrap();
            let (zs, a_h) = scan(&b0, &obs, &a);
            // Threshold at the first global minimum j: every earlier candidate is strictly
            // above it, so the first pass is j.
            let (j, &zmin) = zs
                .iter()
                .enumerate()
                .min_by(|x, y| x.1.total_cmp(y.1).then(x.0.cmp(&y.0)))
                .unwrap();
            if j == 0 {
                continue;
            }
            let bytes = with_thresholds(&o, 0.0, zmin, 0.0);
            let b = Bundle::parse(&bytes).unwrap();
            let d = b.filter(&obs, &a, Mode::Eval).unwrap();
            let n = b.header().line_search_n;
            let (k, c) = candidate(j as u8, n, &arr(&a), &a_h);
            assert_eq!(d.candidates as usize, j + 1);
            assert_eq!(d.k.to_bits(), k.to_bits());
            assert_eq!(d.k, (n as f32 - j as f32) / n as f32);
            assert_eq!(d.action, c);
            assert!(d.intervened);
            assert_eq!(d.z_beta.to_bits(), zmin.to_bits());
            checked += 1;
        }
    }
    assert!(checked >= 20, "only {checked} cases reached a k < 1");
}

#[test]
fn eval_shield_action_when_none_passes() {
    for (s, o) in bundles() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..5 {
            let obs = s.random_obs(&mut rng);
            let a = s.random_act(&mut rng);
            let b0_bytes = o.to_bytes();
            let b0 = Bundle::parse(&b0_bytes).unwrap();
            let (zs, a_h) = scan(&b0, &obs, &a);
            let below = zs.iter().copied().fold(f32::INFINITY, f32::min) - 1.0;
            let bytes = with_thresholds(&o, 0.0, below, 0.0);
            let b = Bundle::parse(&bytes).unwrap();
            let d = b.filter(&obs, &a, Mode::Eval).unwrap();
            let n = b.header().line_search_n;
            assert_eq!(d.action, a_h);
            assert_eq!((d.k, d.intervened, d.candidates), (0.0, true, n + 1));
            assert_eq!(d.z_beta.to_bits(), zs[n as usize].to_bits());
        }
    }
}

#[test]
fn train_switch() {
    for (s, o) in bundles() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for _ in 0..5 {
            let obs = s.random_obs(&mut rng);
            let a = s.random_act(&mut rng);
            let z = Bundle::parse(&o.to_bytes())
                .unwrap()
                .z_beta(&obs, &a)
                .unwrap();
            let b_bytes = with_thresholds(&o, z, 0.0, 0.0);
            let b = Bundle::parse(&b_bytes).unwrap();
            let d = b.filter(&obs, &a, Mode::Train).unwrap();
            assert_eq!((d.k, d.intervened, d.candidates), (1.0, false, 1));
            assert_eq!(d.action(), &a[..]);
            // Just below z(a): the switch executes a_h.
            let b_bytes = with_thresholds(&o, z.next_down(), 0.0, 0.0);
            let b = Bundle::parse(&b_bytes).unwrap();
            let d = b.filter(&obs, &a, Mode::Train).unwrap();
            let mut a_h = vec![0.0; a.len()];
            b.shield_action(&obs, &mut a_h).unwrap();
            assert_eq!((d.k, d.intervened, d.candidates), (0.0, true, 1));
            assert_eq!(d.action(), &a_h[..]);
            assert_eq!(d.z_beta.to_bits(), z.to_bits());
        }
    }
}

#[test]
fn proposed_action_is_clipped() {
    let (s, o) = bundles().remove(0);
    let b_bytes = o.to_bytes();
    let b = Bundle::parse(&b_bytes).unwrap();
    let obs = s.random_obs(&mut ChaCha8Rng::seed_from_u64(5));
    let h = b.header();
    let wild = [h.act_high[0] + 100.0, h.act_low[1] - 100.0];
    let clipped = [h.act_high[0], h.act_low[1]];
    for mode in [Mode::Train, Mode::Eval] {
        let d1 = b.filter(&obs, &wild, mode).unwrap();
        let d2 = b.filter(&obs, &clipped, mode).unwrap();
        assert!(d1.same_bits(&d2));
    }
}

#[test]
fn fail_safe_on_non_finite_proposed_action() {
    for (s, o) in bundles() {
        let b_bytes = o.to_bytes();
        let b = Bundle::parse(&b_bytes).unwrap();
        let obs = s.random_obs(&mut ChaCha8Rng::seed_from_u64(6));
        let mut a_h = vec![0.0; 2];
        b.shield_action(&obs, &mut a_h).unwrap();
        for bad in [
            [f32::NAN, 0.0],
            [0.0, f32::INFINITY],
            [f32::NEG_INFINITY, f32::NAN],
        ] {
            for mode in [Mode::Train, Mode::Eval] {
                let d = b.filter(&obs, &bad, mode).unwrap();
                assert_eq!(d.action(), &a_h[..]);
                assert_eq!((d.k, d.intervened, d.candidates), (0.0, true, 0));
                assert_eq!(d.z_beta.to_bits(), b.z_beta(&obs, &a_h).unwrap().to_bits());
            }
            assert_eq!(
                b.z_beta(&obs, &bad).unwrap_err(),
                FilterError::NonFiniteAction {
                    index: if bad[0].is_finite() { 1 } else { 0 }
                }
            );
        }
    }
}

#[test]
fn typed_errors_on_bad_observations() {
    let (s, o) = bundles().remove(1);
    let b_bytes = o.to_bytes();
    let b = Bundle::parse(&b_bytes).unwrap();
    let good = s.random_obs(&mut ChaCha8Rng::seed_from_u64(7));
    let a = [0.0f32, 0.0];
    let mut out = [0.0f32; 2];
    for (i, bad) in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY]
        .into_iter()
        .enumerate()
    {
        let mut obs = good.clone();
        obs[i + 2] = bad;
        let want = FilterError::NonFiniteObs {
            index: (i + 2) as u8,
        };
        assert_eq!(b.filter(&obs, &a, Mode::Eval).unwrap_err(), want);
        assert_eq!(b.filter(&obs, &a, Mode::Train).unwrap_err(), want);
        assert_eq!(b.z_beta(&obs, &a).unwrap_err(), want);
        assert_eq!(b.shield_action(&obs, &mut out).unwrap_err(), want);
        assert_eq!(b.main_action(&obs, &mut out).unwrap_err(), want);
    }
    let short = &good[..6];
    assert_eq!(
        b.filter(short, &a, Mode::Eval).unwrap_err(),
        FilterError::ObsLength {
            expected: 7,
            found: 6
        }
    );
    assert_eq!(
        b.filter(&good, &[0.0], Mode::Eval).unwrap_err(),
        FilterError::ActLength {
            expected: 2,
            found: 1
        }
    );
    assert_eq!(
        b.z_beta(&good, &[0.0; 3]).unwrap_err(),
        FilterError::ActLength {
            expected: 2,
            found: 3
        }
    );
    assert_eq!(
        b.shield_action(&good, &mut [0.0; 1]).unwrap_err(),
        FilterError::ActLength {
            expected: 2,
            found: 1
        }
    );
    let mut no_main = o.clone();
    no_main.main = None;
    let bytes = no_main.to_bytes();
    let b2 = Bundle::parse(&bytes).unwrap();
    assert_eq!(
        b2.main_action(&good, &mut out).unwrap_err(),
        FilterError::NoMainPolicy
    );
    assert!(b.main_action(&good, &mut out).is_ok());
    for e in [
        FilterError::NoMainPolicy,
        FilterError::ObsLength {
            expected: 7,
            found: 6,
        },
    ] {
        assert!(!e.to_string().is_empty());
    }
}

#[test]
fn actions_stay_in_bounds() {
    for (s, o) in bundles() {
        let b_bytes = o.to_bytes();
        let b = Bundle::parse(&b_bytes).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        for _ in 0..50 {
            // Far outside the normaliser range: saturated networks still give in-bound actions.
            let obs: Vec<f32> = s.random_obs(&mut rng).iter().map(|x| x * 1e3).collect();
            let mut a = [0.0f32; 2];
            b.shield_action(&obs, &mut a).unwrap();
            let h = b.header();
            for ((x, lo), hi) in a.iter().zip(&h.act_low).zip(&h.act_high) {
                assert!(x >= lo && x <= hi);
            }
        }
    }
}
