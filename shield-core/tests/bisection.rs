//! The bisection line search (format v3): exactly the scan's decision whenever the passing
//! candidates form an interval containing `k = 0`; otherwise a candidate that passes or `a_h`,
//! never a failing candidate; at most `2 + ⌈log₂ N⌉` certificates; every evaluation strategy
//! gives the same bits.

mod support;

use bundle_build::with_line_search;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shield_core::bisection::{bisect, worst_candidates};
use shield_core::filter::candidate;
use shield_core::{Bundle, Decision, LineSearch, LineSearchRule, Mode, MAX_ACT};
use support::{Owned, Spec, Synth};

/// Every pass pattern of candidates `1..=n` for `n ≤ 12`, certificates `z_i = i`: the scan's
/// answer on interval patterns, a passing candidate or `a_h` (only when `k = 0` fails) on the
/// others, never more calls than the bound, each on a candidate index in `1..=n`.
#[test]
fn bisect_on_every_pass_pattern() {
    for n in 1u8..=12 {
        let mut worst = 0;
        for mask in 0u32..(1 << n) {
            let pass = |i: u8| mask >> (i - 1) & 1 == 1;
            let mut calls = 0u8;
            let b = bisect(
                n,
                |i| {
                    assert!((1..=n).contains(&i), "candidate {i} of {n}");
                    calls += 1;
                    f32::from(i)
                },
                |z| pass(z as u8),
            );
            assert_eq!(calls, b.evaluated);
            worst = worst.max(b.evaluated + 1);
            let scan = (1..=n).find(|&i| pass(i));
            let interval = (1..=n).all(|i| pass(i) == scan.is_some_and(|m| i >= m));
            match b.winner {
                Some((i, z)) => {
                    assert!(pass(i), "n {n} mask {mask:b}: failing candidate {i}");
                    assert_eq!(z, f32::from(i));
                }
                None => {
                    assert!(!pass(n), "n {n} mask {mask:b}: a_h although k = 0 passes");
                    assert_eq!(b.last_z, f32::from(n), "a_h reports k = 0's certificate");
                }
            }
            if interval {
                assert_eq!(b.winner.map(|w| w.0), scan, "n {n} mask {mask:b}");
            }
        }
        assert_eq!(worst, worst_candidates(n), "the bound is reached, n {n}");
    }
    assert_eq!(worst_candidates(10), 6);
    assert_eq!(worst_candidates(1), 2);
    assert_eq!(worst_candidates(100), 9);
}

fn arr(a: &[f32]) -> [f32; MAX_ACT] {
    let mut o = [0.0; MAX_ACT];
    o[..a.len()].copy_from_slice(a);
    o
}

/// Certificates of every candidate in scan order (`i = 0` the proposal), each candidate, `a_h`.
fn along(b: &Bundle, obs: &[f32], a: &[f32]) -> (Vec<f32>, Vec<[f32; MAX_ACT]>, [f32; MAX_ACT]) {
    let n = b.header().line_search_n;
    let act = a.len();
    let mut a_h = vec![0.0; act];
    b.shield_action(obs, &mut a_h).unwrap();
    let (a, a_h) = (arr(a), arr(&a_h));
    let cands: Vec<_> = (0..=n)
        .map(|i| {
            if i == 0 {
                a
            } else {
                candidate(i, n, &a, &a_h).1
            }
        })
        .collect();
    let zs = cands
        .iter()
        .map(|c| b.z_beta(obs, &c[..act]).unwrap())
        .collect();
    (zs, cands, a_h)
}

fn bundles() -> Vec<(Synth, Owned)> {
    (0..6u64)
        .flat_map(|seed| {
            let s = Synth::new(&Spec::small(300 + seed));
            let f = s.f32_owned();
            let q = s.int8_owned(64);
            [(s.clone(), f), (s, q)]
        })
        .collect()
}

/// The scan's bundle and the bisection copy, with the given Eval threshold and margin.
fn pair(o: &Owned, thr: f32, margin: f32) -> (Vec<u8>, Vec<u8>) {
    let mut o = o.clone();
    o.header.eval_threshold = thr;
    o.header.margin = margin;
    let scan = o.to_bytes();
    let bis = with_line_search(&scan, LineSearchRule::Bisection).unwrap();
    (scan, bis)
}

/// The bisection decision under every strategy (asserted identical).
fn bisected(bytes: &[u8], obs: &[f32], a: &[f32], mode: Mode) -> Decision {
    let b = Bundle::parse(bytes).unwrap();
    assert_eq!(b.line_search_rule(), LineSearchRule::Bisection);
    let d = b.filter(obs, a, mode).unwrap();
    for how in [LineSearch::Scratch, LineSearch::Reuse, LineSearch::Blocked] {
        let e = b.filter_with(obs, a, mode, how).unwrap();
        assert!(d.same_bits(&e), "{how:?}: {d:?} vs {e:?}");
    }
    d
}

/// Same action bits, `k`, certificate and intervention (the count of candidates differs by
/// definition: the scan counts its position, bisection its evaluations).
fn same_answer(x: &Decision, y: &Decision) -> bool {
    let mut y = *y;
    y.candidates = x.candidates;
    x.same_bits(&y)
}

/// Thresholds placed so that the passing set is exactly `{m, …, N}` (`m = N + 1`: empty), on
/// real networks: bisection returns the scan's decision bit for bit.
#[test]
fn equals_the_scan_on_constructed_intervals() {
    let mut cases = 0;
    let mut interior = 0;
    for (s, o) in bundles() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let base_bytes = o.to_bytes();
        let base = Bundle::parse(&base_bytes).unwrap();
        let n = usize::from(base.header().line_search_n);
        for _ in 0..12 {
            let obs = s.random_obs(&mut rng);
            let a = s.random_act(&mut rng);
            let (zs, _, _) = along(&base, &obs, &a);
            for m in 1..=n + 1 {
                let thr = if m <= n {
                    zs[m..].iter().copied().fold(f32::NEG_INFINITY, f32::max)
                } else {
                    zs.iter().copied().fold(f32::INFINITY, f32::min) - 1.0
                };
                // The candidates before m (and the proposal) must fail it.
                if zs[..m].iter().any(|z| *z <= thr) {
                    continue;
                }
                let (scan, bis) = pair(&o, thr, 0.0);
                let ds = Bundle::parse(&scan)
                    .unwrap()
                    .filter_with(&obs, &a, Mode::Eval, LineSearch::Scratch)
                    .unwrap();
                assert_eq!(usize::from(ds.candidates), (m + 1).min(n + 1));
                let db = bisected(&bis, &obs, &a, Mode::Eval);
                assert!(
                    same_answer(&ds, &db),
                    "m {m}: scan {ds:?}, bisection {db:?}"
                );
                assert!(db.candidates <= worst_candidates(n as u8));
                cases += 1;
                if (2..n).contains(&m) {
                    interior += 1;
                }
            }
        }
    }
    assert!(
        cases >= 100 && interior >= 30,
        "{cases} cases, {interior} interior"
    );
}

/// Seeded random bundles (f32 and int8, both roundings, N in 1..=20), inputs (some outside the
/// bounds, some non-finite) and thresholds: never a panic or an error; Train and the fail-safe
/// as the scan; Eval the scan's answer on interval patterns, else a passing candidate or `a_h`
/// with `k = 0` failing; every strategy the same bits.
#[test]
fn random_bundles_and_inputs() {
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let (mut equal, mut other) = (0, 0);
    for case in 0..160u64 {
        let mut spec = Spec::small(1000 + case);
        spec.line_search_n = rng.random_range(1..=20);
        if case % 3 == 0 {
            spec.rounding = shield_core::Rounding::Single;
        }
        let s = Synth::new(&spec);
        let o = if case % 2 == 0 {
            s.f32_owned()
        } else {
            s.int8_owned(32)
        };
        let base_bytes = o.to_bytes();
        let base = Bundle::parse(&base_bytes).unwrap();
        let n = base.header().line_search_n;
        for _ in 0..4 {
            let obs = s.random_obs(&mut rng);
            let mut a = s.random_act(&mut rng);
            match rng.random_range(0..8) {
                0 => a[0] = f32::NAN,
                1 => a.iter_mut().for_each(|x| *x *= 4.0),
                _ => {}
            }
            let (zs, cands, a_h) = if a.iter().all(|x| x.is_finite()) {
                let clamped: Vec<f32> = a
                    .iter()
                    .zip(
                        base.header()
                            .act_low
                            .iter()
                            .zip(base.header().act_high.iter()),
                    )
                    .map(|(x, (lo, hi))| x.clamp(*lo, *hi))
                    .collect();
                along(&base, &obs, &clamped)
            } else {
                (vec![], vec![], [0.0; MAX_ACT])
            };
            // A threshold among the certificates (or just around them), a margin or none.
            let thr = match zs.get(rng.random_range(0..=usize::from(n))) {
                Some(z) => z + rng.random_range(-0.05f32..0.05),
                None => 0.0,
            };
            let margin = if rng.random_bool(0.5) { 0.0 } else { 0.03 };
            let (scan, bis) = pair(&o, thr, margin);
            let scan_bytes = scan;
            let scan = Bundle::parse(&scan_bytes).unwrap();
            for mode in [Mode::Train, Mode::Eval] {
                let ds = scan.filter(&obs, &a, mode).unwrap();
                let db = bisected(&bis, &obs, &a, mode);
                if mode == Mode::Train || zs.is_empty() {
                    assert!(ds.same_bits(&db), "{mode:?}: {ds:?} vs {db:?}");
                    continue;
                }
                assert!(db.candidates >= 1 && db.candidates <= worst_candidates(n));
                let pass: Vec<bool> = zs.iter().map(|z| z + margin <= thr).collect();
                let first = pass.iter().position(|p| *p);
                let interval = first.is_none_or(|m| pass[m..].iter().all(|p| *p));
                if interval {
                    assert!(same_answer(&ds, &db), "scan {ds:?}, bisection {db:?}");
                    equal += 1;
                    continue;
                }
                other += 1;
                let act = usize::from(db.act_dim);
                let hit = cands.iter().position(|c| {
                    c[..act]
                        .iter()
                        .zip(db.action())
                        .all(|(x, y)| x.to_bits() == y.to_bits())
                });
                let is_ah = db
                    .action()
                    .iter()
                    .zip(&a_h)
                    .all(|(x, y)| x.to_bits() == y.to_bits());
                match hit {
                    Some(i) if pass[i] => assert_eq!(db.z_beta.to_bits(), zs[i].to_bits()),
                    _ => {
                        assert!(is_ah && db.k == 0.0 && !pass[usize::from(n)], "{db:?}");
                        assert_eq!(db.z_beta.to_bits(), zs[usize::from(n)].to_bits());
                    }
                }
            }
        }
    }
    assert!(
        equal >= 100 && other >= 5,
        "{equal} interval, {other} other"
    );
}
