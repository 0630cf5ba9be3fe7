//! Format v2: the fault policy after the v1 body. v1 bundles keep their bytes and still load;
//! each policy check has its typed error; the plausibility checks on hand-built frames.

mod support;

use bundle_build::{with_fault_policy, OwnedFaultPolicy};
use shield_core::{
    write_bundle, write_bundle_unchecked, Answer, Bundle, BundleError as E, DecodeKind,
    FaultPolicy, Implausible, WriteError, PREAMBLE_LEN,
};
use support::{recrc, Spec, Synth};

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
    let base = v1();
    let t = table(p);
    let parsed = Bundle::parse(&base).unwrap();
    let mut parts = parsed.parts().clone();
    parts.faults = Some(FaultPolicy {
        table: &t,
        stuck_frames: p.stuck_frames,
        repair: p.repair,
        repair_frames: p.repair_frames,
        answer: p.answer,
        safe_action: heapless::Vec::from_slice(&p.safe_action).unwrap(),
    });
    let mut buf = vec![0u8; shield_core::encoded_len(&parts)];
    let n = write_bundle_unchecked(&parts, &mut buf).unwrap();
    assert_eq!(n, buf.len(), "encoded_len is exact for v2");
    assert_eq!(Bundle::parse(&buf).unwrap_err(), want);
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
    b[n - 4 - 11] = 5; // the answer's variant index: 0..=4 exist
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
