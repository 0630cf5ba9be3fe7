//! Format v2: the fault policy after the v1 body. v1 bundles keep their bytes and still load;
//! each policy check has its typed error; the plausibility checks on hand-built frames.

mod support;

use bundle_build::{with_fault_policy, OwnedFaultPolicy, OwnedPredictor};
use shield_core::{
    write_bundle, write_bundle_unchecked, Answer, Bundle, BundleError as E, DecodeKind,
    FaultPolicy, Implausible, WriteError, PREAMBLE_LEN,
};
use support::{rebody, recrc, Spec, Synth};

/// A v1 bundle with obs 3, act 2 (synthetic, f32).
fn v1() -> Vec<u8> {
    let mut spec = Spec::small(11);
    spec.obs = 3;
    Synth::new(&spec).f32_owned().to_bytes()
}

fn policy() -> OwnedFaultPolicy {
    OwnedFaultPolicy {
        low: vec![-1.0, 0.0, -5.0],
        high: vec![1.0, 2.0, 5.0],
        max_step: vec![0.1, 0.5, 0.0],
        stuck_frames: 1,
        repair: 0,
        repair_frames: 4,
        answer: Answer::HoldShield { frames: 4 },
        safe_action: vec![0.0, 0.0],
        predictor: None,
    }
}

/// The policy's table bytes, kept alive for parts that borrow them.
fn table(p: &OwnedFaultPolicy) -> Vec<u8> {
    p.table_bytes()
}

/// Write `bundle` with a (possibly invalid) policy without validation, expect `want` from parse
/// and from the checked writer.
#[track_caller]
fn expect(p: &OwnedFaultPolicy, want: E) {
    expect_written(p, want, want);
}

/// Like [`expect`], for a policy whose bytes the parser reads otherwise: `want` from the checked
/// writer, `parsed` from parsing what the unchecked one wrote.
#[track_caller]
fn expect_written(p: &OwnedFaultPolicy, want: E, parsed: E) {
    let base = v1();
    let (t, m) = (table(p), p.predictor_bytes());
    let mut parts = Bundle::parse(&base).unwrap().parts().clone();
    parts.faults = Some(FaultPolicy {
        table: &t,
        stuck_frames: p.stuck_frames,
        repair: p.repair,
        repair_frames: p.repair_frames,
        answer: p.answer,
        safe_action: heapless::Vec::from_slice(&p.safe_action).unwrap(),
        predictor: p.predictor_view(m.as_deref()),
    });
    let mut buf = vec![0u8; shield_core::encoded_len(&parts)];
    let n = write_bundle_unchecked(&parts, &mut buf).unwrap();
    assert_eq!(n, buf.len(), "encoded_len is exact for v2");
    assert_eq!(Bundle::parse(&buf).unwrap_err(), parsed);
    assert!(!want.to_string().is_empty());
    assert_eq!(
        write_bundle(&parts, &mut buf).unwrap_err(),
        WriteError::Invalid(want)
    );
}

#[test]
fn a_v1_bundle_stays_v1_and_a_policy_makes_it_v2_after_the_same_body() {
    let base = v1();
    assert_eq!(&base[4..6], &[1, 0]);
    let b1 = Bundle::parse(&base).unwrap();
    assert_eq!(b1.format_version(), 1);
    assert!(b1.fault_policy().is_none());
    // Removing a policy from a v1 bundle gives back its bytes exactly.
    assert_eq!(with_fault_policy(&base, None).unwrap(), base);

    let v2 = with_fault_policy(&base, Some(&policy())).unwrap();
    assert_eq!(&v2[4..6], &[2, 0]);
    let b2 = Bundle::parse(&v2).unwrap();
    assert_eq!(b2.format_version(), 2);
    let f = b2.fault_policy().unwrap();
    assert_eq!(f.table, &policy().table_bytes()[..]);
    assert_eq!(f.entry(1), (0.0, 2.0, 0.5));
    assert_eq!(f.stuck_frames, 1);
    assert_eq!(f.answer, Answer::HoldShield { frames: 4 });
    assert_eq!(&f.safe_action[..], &[0.0, 0.0]);
    // Everything else is the v1 bundle's: the v1 body is a prefix of the v2 body.
    let l1 = base.len() - PREAMBLE_LEN - 4;
    assert_eq!(
        &v2[PREAMBLE_LEN..PREAMBLE_LEN + l1],
        &base[PREAMBLE_LEN..PREAMBLE_LEN + l1]
    );
    assert_eq!(b2.parts().drc, b1.parts().drc);
    assert_eq!(b2.header(), b1.header());
    // The tail: table (varint 36, 36 bytes), stuck 1, repair 0, repair frames 4, answer variant
    // 1 and frames 4, safe action (length 2, two f32 zeros).
    let tail = &v2[PREAMBLE_LEN + l1..v2.len() - 4];
    assert_eq!(tail[0], 36);
    assert_eq!(&tail[1..37], &policy().table_bytes()[..]);
    assert_eq!(&tail[37..], &[1, 0, 4, 1, 4, 2, 0, 0, 0, 0, 0, 0, 0, 0]);
    // And back to v1, byte for byte.
    assert_eq!(with_fault_policy(&v2, None).unwrap(), base);
}

#[test]
fn a_body_that_does_not_match_its_version_is_refused_with_a_typed_error() {
    let base = v1();
    // A v1 body labelled v2: the policy is missing.
    let mut b = base.clone();
    b[4] = 2;
    recrc(&mut b);
    assert_eq!(
        Bundle::parse(&b).unwrap_err(),
        E::Decode {
            kind: DecodeKind::UnexpectedEnd
        }
    );
    // A v2 body labelled v1: the policy is left over.
    let mut b = with_fault_policy(&base, Some(&policy())).unwrap();
    b[4] = 1;
    recrc(&mut b);
    assert_eq!(Bundle::parse(&b).unwrap_err(), E::UnusedBody { extra: 51 });
    // An unknown answer variant.
    let mut b = with_fault_policy(&base, Some(&policy())).unwrap();
    let n = b.len();
    b[n - 4 - 11] = 6; // the answer's variant index: 0..=5 exist
    recrc(&mut b);
    assert_eq!(
        Bundle::parse(&b).unwrap_err(),
        E::Decode {
            kind: DecodeKind::Invalid
        }
    );
    for found in [0u16, 4, 0xffff] {
        // 3 is format v3 (tests/line_search_rule.rs)
        let mut b = base.clone();
        b[4..6].copy_from_slice(&found.to_le_bytes());
        assert_eq!(
            Bundle::parse(&b).unwrap_err(),
            E::UnsupportedVersion { found }
        );
    }
}

#[test]
fn each_policy_check_has_its_error() {
    let mut p = policy();
    p.low.pop();
    p.high.pop();
    p.max_step.pop();
    expect(
        &p,
        E::FaultTableLength {
            expected: 36,
            found: 24,
        },
    );
    let mut p = policy();
    p.high[1] = f32::INFINITY;
    expect(&p, E::FaultTableNonFinite { component: 1 });
    let mut p = policy();
    p.max_step[2] = f32::NAN;
    expect(&p, E::FaultTableNonFinite { component: 2 });
    let mut p = policy();
    p.low[2] = 6.0;
    expect(&p, E::FaultTableOrder { component: 2 });
    let mut p = policy();
    p.max_step[0] = -0.1;
    expect(&p, E::FaultTableStep { component: 0 });
    let mut p = policy();
    p.safe_action.push(0.0);
    expect(
        &p,
        E::SafeActionLength {
            expected: 2,
            found: 3,
        },
    );
    let mut p = policy();
    p.safe_action[1] = f32::NAN;
    expect(&p, E::SafeActionOutOfBounds { index: 1 });
    let mut p = policy();
    p.safe_action[0] = 1e9;
    expect(&p, E::SafeActionOutOfBounds { index: 0 });
    // Equal bounds and a zero step are allowed (a component that never moved).
    let mut p = policy();
    p.low[0] = 1.0;
    assert!(with_fault_policy(&v1(), Some(&p)).is_ok());
}

#[test]
fn the_checks_raise_their_fault_on_hand_built_frames() {
    let bytes = with_fault_policy(&v1(), Some(&policy())).unwrap();
    let b = Bundle::parse(&bytes).unwrap();
    let f = b.fault_policy().unwrap();
    let ok = [0.5, 1.0, 5.0];
    assert_eq!(f.check(&ok, None), Ok(()));
    // Range: the bounds themselves are plausible, just past them is not; first component wins.
    assert_eq!(f.check(&[1.0, 0.0, -5.0], None), Ok(()));
    assert_eq!(
        f.check(&[1.0 + 1e-6, 0.0, 9.0], None),
        Err(Implausible::OutOfRange { index: 0 })
    );
    assert_eq!(
        f.check(&[0.0, -1e-7, 0.0], None),
        Err(Implausible::OutOfRange { index: 1 })
    );
    assert_eq!(
        f.check(&[0.0, f32::NAN, 0.0], None),
        Err(Implausible::OutOfRange { index: 1 })
    );
    // Change: at most max_step per step since the last trusted frame.
    let last = [0.5, 1.0, 5.0];
    assert_eq!(f.check(&[0.59, 1.5, 5.0], Some((&last, 1))), Ok(()));
    assert_eq!(
        f.check(&[0.65, 1.0, 5.0], Some((&last, 1))),
        Err(Implausible::Jump { index: 0 })
    );
    assert_eq!(f.check(&[0.65, 1.0, 5.0], Some((&last, 2))), Ok(()));
    assert_eq!(
        f.check(&[0.5, 1.0, 4.999], Some((&last, 1000))),
        Err(Implausible::Jump { index: 2 })
    );
    // A blind count of 0 is read as 1.
    assert_eq!(
        f.check(&[0.65, 1.0, 5.0], Some((&last, 0))),
        Err(Implausible::Jump { index: 0 })
    );
    assert_eq!(f.clamp(0, 7.0), 1.0);
    assert_eq!(f.clamp(1, -7.0), 0.0);
    assert_eq!(f.clamp(2, 3.0), 3.0);
}

/// [`policy`] with the answer `Predict` and a predictor of `knots` knots whose value `k`
/// (coefficients, then the tolerance) is `k / 8` (obs 3, act 2).
fn predict_policy(knots: u8) -> OwnedFaultPolicy {
    let len = shield_core::predictor_len(3, 2, knots);
    OwnedFaultPolicy {
        answer: Answer::Predict { frames: 6 },
        predictor: Some(OwnedPredictor {
            knots,
            coefficients: (0..len).map(|k| k as f32 / 8.0).collect(),
        }),
        ..policy()
    }
}

#[test]
fn a_predictor_follows_the_policy_only_with_the_answer_predict() {
    let base = v1();
    let p = predict_policy(0);
    let v2 = with_fault_policy(&base, Some(&p)).unwrap();
    let b = Bundle::parse(&v2).unwrap();
    let f = b.fault_policy().unwrap();
    assert_eq!(f.answer, Answer::Predict { frames: 6 });
    let pr = f.predictor.unwrap();
    assert_eq!(pr.knots, 0);
    assert_eq!(pr.model, &p.predictor_bytes().unwrap()[..]);
    assert_eq!(pr.coefficient(17), 17.0 / 8.0);
    assert_eq!(pr.tolerance(2, 3, 2), 20.0 / 8.0);
    assert_eq!(pr.coefficient(21), 0.0, "past the end");
    // The tail after the policy's safe action: knots 0, the model's length (3·(3+2+2) = 21
    // values, 84 bytes: one varint byte), the model.
    let l1 = base.len() - PREAMBLE_LEN - 4;
    let tail = &v2[PREAMBLE_LEN + l1..v2.len() - 4];
    let policy_len = 1 + 36 + 5 + 1 + 8; // table, stuck..frames (answer 5, frames 6), safe action
    assert_eq!(
        &tail[37..policy_len],
        &[1, 0, 4, 5, 6, 2, 0, 0, 0, 0, 0, 0, 0, 0]
    );
    assert_eq!(&tail[policy_len..policy_len + 2], &[0, 84]);
    assert_eq!(&tail[policy_len + 2..], pr.model);
    assert_eq!(tail.len(), policy_len + 2 + 84);
    // Every other answer: no predictor, so the bytes of a policy without one are unchanged.
    let hold = with_fault_policy(&base, Some(&policy())).unwrap();
    assert!(Bundle::parse(&hold)
        .unwrap()
        .fault_policy()
        .unwrap()
        .predictor
        .is_none());
    // Removing the policy gives back the v1 bytes.
    assert_eq!(with_fault_policy(&v2, None).unwrap(), base);
    // A `Predict` policy cut before its predictor ends early.
    let cut = rebody(&v2[..v2.len() - 4 - 86], &[]);
    assert_eq!(
        Bundle::parse(&cut).unwrap_err(),
        E::Decode {
            kind: DecodeKind::UnexpectedEnd
        }
    );
}

#[test]
fn each_predictor_check_has_its_error() {
    // A predictor missing or unused: only the writer sees the policy as such (the parser reads
    // a predictor exactly after `Predict`, so the same bytes fail to decode).
    let mut p = predict_policy(0);
    p.predictor = None;
    expect_written(
        &p,
        E::PredictorMissing,
        E::Decode {
            kind: DecodeKind::UnexpectedEnd,
        },
    );
    let mut p = predict_policy(0);
    p.answer = Answer::HoldShield { frames: 4 };
    expect_written(&p, E::PredictorUnused, E::UnusedBody { extra: 86 });
    for knots in [1u8, 17] {
        let mut p = predict_policy(2);
        p.predictor.as_mut().unwrap().knots = knots;
        expect(&p, E::PredictorKnots { knots });
    }
    let mut p = predict_policy(0);
    p.predictor.as_mut().unwrap().coefficients.pop();
    expect(
        &p,
        E::PredictorLength {
            expected: 84,
            found: 80,
        },
    );
    // With 4 knots per action component: 3·(3 + 8 + 2) values.
    let mut p = predict_policy(4);
    p.predictor.as_mut().unwrap().coefficients.push(0.0);
    expect(
        &p,
        E::PredictorLength {
            expected: 156,
            found: 160,
        },
    );
    let mut p = predict_policy(0);
    p.predictor.as_mut().unwrap().coefficients[9] = f32::NEG_INFINITY;
    expect(&p, E::PredictorNonFinite { index: 9 });
    let mut p = predict_policy(0);
    p.predictor.as_mut().unwrap().coefficients[19] = -0.5; // the tolerance of component 1
    expect(&p, E::PredictorTolerance { component: 1 });
    assert!(with_fault_policy(&v1(), Some(&predict_policy(16))).is_ok());
}

#[test]
fn a_predictor_for_more_than_16_components_is_refused() {
    let mut spec = Spec::small(11);
    spec.obs = 17;
    let base = Synth::new(&spec).f32_owned().to_bytes();
    let len = shield_core::predictor_len(17, spec.act, 0);
    let p = OwnedFaultPolicy {
        low: vec![-1.0; 17],
        high: vec![1.0; 17],
        max_step: vec![0.1; 17],
        safe_action: vec![0.0; spec.act],
        answer: Answer::Predict { frames: 2 },
        predictor: Some(OwnedPredictor {
            knots: 0,
            coefficients: vec![0.0; len],
        }),
        ..policy()
    };
    let e = with_fault_policy(&base, Some(&p)).unwrap_err();
    assert_eq!(
        e.to_string(),
        format!(
            "writing the fault policy: {}",
            WriteError::Invalid(E::PredictorTooLarge {
                obs_dim: 17,
                max: 16
            })
        )
    );
}

#[test]
fn the_prediction_is_the_model_clamped_into_the_range() {
    // A = 0.5·I, B = [[1, 0], [0, 1], [0, 0]], c = (0, 0.25, 3): component 2 is pushed past its
    // high (5) from 4.9 and is clamped; component 0 follows 0.5·s + a_0.
    let mut coefficients = vec![0.0f32; 21];
    for i in 0..3 {
        coefficients[i * 3 + i] = 0.5;
    }
    coefficients[9] = 1.0; // B[0][0]
    coefficients[12] = 1.0; // B[1][1]
    coefficients[15..18].copy_from_slice(&[0.0, 0.25, 3.0]);
    coefficients[18..].copy_from_slice(&[0.1, 0.0, 0.5]); // tolerance; component 1 unchecked
    let p = OwnedFaultPolicy {
        predictor: Some(OwnedPredictor {
            knots: 0,
            coefficients,
        }),
        ..predict_policy(0)
    };
    let bytes = with_fault_policy(&v1(), Some(&p)).unwrap();
    let b = Bundle::parse(&bytes).unwrap();
    let f = b.fault_policy().unwrap();
    let h = b.header();
    let act = (&h.act_low[..], &h.act_high[..]);
    let mut out = [0.0f32; 3];
    f.predict(&[0.4, 1.0, 4.9], &[0.1, 0.5], act, &mut out);
    assert_eq!(out, [0.5 * 0.4 + 0.1, 0.5 + 0.25 + 0.5, 5.0]);
    // Component 0 below its low (−1) is clamped there too.
    f.predict(&[-1.0, 0.0, 0.0], &[-1.0, 0.0], act, &mut out);
    assert_eq!(out, [-1.0, 0.25, 3.0]);
    // A non-finite action leaves the component where it was (clamped).
    f.predict(&[0.4, 1.0, 4.9], &[f32::NAN, 0.5], act, &mut out);
    assert_eq!(out[0], 0.4);
    // The prediction check: within blind · tolerance of the prediction, first component off
    // named; a tolerance of 0 checks nothing.
    let predicted = [0.3, 1.25, 5.0];
    assert_eq!(
        f.check_prediction(&[0.39, 9.0, 4.6], &predicted, 2, 1),
        Ok(())
    );
    assert_eq!(
        f.check_prediction(&[0.41, 1.25, 5.0], &predicted, 2, 1),
        Err(Implausible::Jump { index: 0 })
    );
    assert_eq!(
        f.check_prediction(&[0.41, 1.25, 5.0], &predicted, 2, 2),
        Ok(())
    );
    assert_eq!(
        f.check_prediction(&[0.3, 1.25, 3.9], &predicted, 2, 2),
        Err(Implausible::Jump { index: 2 })
    );
    // A policy without a predictor passes every frame.
    let hold = with_fault_policy(&v1(), Some(&policy())).unwrap();
    let hb = Bundle::parse(&hold).unwrap();
    let hf = hb.fault_policy().unwrap();
    assert_eq!(hf.check_prediction(&[9.0; 3], &predicted, 2, 1), Ok(()));
}

#[test]
fn the_input_map_on_knots_is_piecewise_linear_in_each_action_component() {
    // Hat functions on 3 knots over [-1, 1]: knots -1, 0, 1.
    assert_eq!(shield_core::hat(-1.0, -1.0, 1.0, 3), (0, 0.0));
    assert_eq!(
        shield_core::hat(-2.0, -1.0, 1.0, 3),
        (0, 0.0),
        "clamped below"
    );
    assert_eq!(shield_core::hat(-0.5, -1.0, 1.0, 3), (0, 0.5));
    assert_eq!(shield_core::hat(0.0, -1.0, 1.0, 3), (1, 0.0));
    assert_eq!(shield_core::hat(0.5, -1.0, 1.0, 3), (1, 0.5));
    assert_eq!(shield_core::hat(1.0, -1.0, 1.0, 3), (1, 1.0));
    assert_eq!(
        shield_core::hat(9.0, -1.0, 1.0, 3),
        (1, 1.0),
        "clamped above"
    );
    assert_eq!(
        shield_core::hat(0.3, 1.0, 1.0, 3),
        (0, 0.0),
        "zero-width range"
    );
    // A predictor of 3 knots: row i of B holds, per action component, its value at each knot;
    // with A = 0 and c = 0 the prediction interpolates them. Component 0: a saturating map of
    // action 0 (values 0.5, 2, 2 at the knots: it saturates above the middle).
    let inputs = shield_core::predictor_inputs(2, 3);
    assert_eq!(inputs, 6);
    let mut coefficients = vec![0.0f32; shield_core::predictor_len(3, 2, 3)];
    coefficients[9..12].copy_from_slice(&[0.5, 2.0, 2.0]);
    let p = OwnedFaultPolicy {
        high: vec![1.0, 2.0, 5.0],
        predictor: Some(OwnedPredictor {
            knots: 3,
            coefficients,
        }),
        ..predict_policy(3)
    };
    let bytes = with_fault_policy(&v1(), Some(&p)).unwrap();
    let b = Bundle::parse(&bytes).unwrap();
    let f = b.fault_policy().unwrap();
    let h = b.header();
    let act = (&h.act_low[..], &h.act_high[..]);
    // The synthetic bundle's bounds: knots at low, the middle and high.
    let (lo, hi) = (h.act_low[0], h.act_high[0]);
    let mid = 0.5 * (lo + hi);
    let mut out = [0.0f32; 3];
    let quarter = 0.5 * (lo + mid);
    let above = 0.5 * (mid + hi);
    for (a, want) in [
        (lo, 0.5f32),
        (quarter, 1.25),
        (mid, 2.0),
        (above, 2.0),
        (hi, 2.0),
    ] {
        f.predict(&[0.0, 0.0, 0.0], &[a, 0.0], act, &mut out);
        // Clamped into component 0's range [-1, 1].
        assert!((out[0] - want.min(1.0)).abs() < 1e-5, "a = {a}: {}", out[0]);
    }
    // Component 1 of the prediction depends on nothing: c = 0.
    assert_eq!(out[1], 0.0);
}
