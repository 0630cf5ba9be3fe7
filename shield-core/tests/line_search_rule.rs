//! Format v3: the line-search rule byte after the optional fault policy. v1 and v2 bundles keep
//! their bytes; setting and clearing the rule round-trips byte for byte; a bad rule byte, a
//! truncated or over-long v3 tail each have their typed error.

mod support;

use bundle_build::{parse_rule, with_fault_policy, with_line_search, OwnedFaultPolicy, RuleError};
use shield_core::{Answer, Bundle, BundleError as E, DecodeKind, LineSearchRule, RULE_BISECTION};
use support::{rebody, recrc, Spec, Synth};

fn v1() -> Vec<u8> {
    Synth::new(&Spec::small(21)).f32_owned().to_bytes()
}

fn policy(obs: usize) -> OwnedFaultPolicy {
    OwnedFaultPolicy {
        low: vec![-10.0; obs],
        high: vec![10.0; obs],
        max_step: vec![1.0; obs],
        stuck_frames: 2,
        repair: 1,
        repair_frames: 3,
        answer: Answer::HoldShield { frames: 4 },
        safe_action: vec![0.0, 0.0],
        predictor: None,
    }
}

fn version(bytes: &[u8]) -> u16 {
    u16::from_le_bytes([bytes[4], bytes[5]])
}

/// Replace the last body byte (v3: the rule byte) and fix the CRC.
fn with_rule_byte(bytes: &[u8], b: u8) -> Vec<u8> {
    let mut out = bytes.to_vec();
    let at = out.len() - 5;
    out[at] = b;
    recrc(&mut out);
    out
}

#[test]
fn bisection_is_v3_and_the_scan_gives_back_the_v1_and_v2_bytes() {
    let v1 = v1();
    let obs = usize::from(Bundle::parse(&v1).unwrap().header().obs_dim);
    let v2 = with_fault_policy(&v1, Some(&policy(obs))).unwrap();
    for (orig, want_version, with_policy) in [(&v1, 1u16, false), (&v2, 2, true)] {
        let b = Bundle::parse(orig).unwrap();
        assert_eq!(b.line_search_rule(), LineSearchRule::Scan);
        assert_eq!(b.format_version(), want_version);
        // The scan set on a v1/v2 bundle changes nothing.
        assert_eq!(&with_line_search(orig, LineSearchRule::Scan).unwrap(), orig);
        let v3 = with_line_search(orig, LineSearchRule::Bisection).unwrap();
        assert_eq!(version(&v3), 3);
        // The v1 body is kept byte for byte; the tail is the optional policy and the rule byte.
        let body = |b: &[u8]| b[10..b.len() - 4].to_vec();
        let (b_orig, b_v3) = (body(orig), body(&v3));
        let v1_len = body(&v1).len();
        assert_eq!(b_v3[..v1_len], b_orig[..v1_len]);
        assert_eq!(*b_v3.last().unwrap(), RULE_BISECTION);
        assert_eq!(b_v3[v1_len], u8::from(with_policy), "Option tag");
        if with_policy {
            assert_eq!(b_v3[v1_len + 1..b_v3.len() - 1], b_orig[v1_len..]);
        }
        let p = Bundle::parse(&v3).unwrap();
        assert_eq!(p.line_search_rule(), LineSearchRule::Bisection);
        assert_eq!(p.format_version(), 3);
        assert_eq!(p.fault_policy().is_some(), with_policy);
        assert_eq!(p.header(), b.header());
        assert_eq!(shield_core::encoded_len(p.parts()), v3.len());
        // Back to the scan: the original bytes exactly.
        assert_eq!(&with_line_search(&v3, LineSearchRule::Scan).unwrap(), orig);
        // A fault policy written onto a v3 bundle keeps the rule.
        let again = with_fault_policy(&v3, Some(&policy(obs))).unwrap();
        let again = Bundle::parse(&again).unwrap();
        assert_eq!(again.line_search_rule(), LineSearchRule::Bisection);
        assert!(again.fault_policy().is_some());
    }
}

#[test]
fn a_rule_byte_other_than_bisection_is_refused_with_its_value() {
    let v3 = with_line_search(&v1(), LineSearchRule::Bisection).unwrap();
    for found in [0u8, 2, 3, 0x7f, 0xff] {
        let bad = with_rule_byte(&v3, found);
        let err = Bundle::parse(&bad).unwrap_err();
        assert_eq!(err, E::LineSearchRule { found });
        assert!(err.to_string().contains(&format!("rule {found} ")), "{err}");
    }
    assert!(Bundle::parse(&with_rule_byte(&v3, RULE_BISECTION)).is_ok());
}

#[test]
fn the_rule_is_checked_after_every_other_check() {
    // A v3 bundle with a negative margin and a bad rule byte reports the margin first.
    let v3 = with_line_search(&v1(), LineSearchRule::Bisection).unwrap();
    let b = Bundle::parse(&v3).unwrap();
    let mut parts = b.parts().clone();
    parts.header.margin = -1.0;
    let mut buf = vec![0u8; shield_core::encoded_len(&parts)];
    let n = shield_core::write_bundle_unchecked(&parts, &mut buf).unwrap();
    let bad = with_rule_byte(&buf[..n], 9);
    assert_eq!(Bundle::parse(&bad).unwrap_err(), E::NegativeMargin);
}

#[test]
fn a_v3_tail_that_is_short_or_long_has_its_decode_error() {
    let v1 = v1();
    let v3 = with_line_search(&v1, LineSearchRule::Bisection).unwrap();
    // A v1 body labelled 3: the optional policy's tag is missing.
    let mut short = v1.clone();
    short[4] = 3;
    recrc(&mut short);
    assert_eq!(
        Bundle::parse(&short).unwrap_err(),
        E::Decode {
            kind: DecodeKind::UnexpectedEnd
        }
    );
    // The tag without the rule byte.
    let cut = rebody(&v3[..v3.len() - 5], &[]);
    assert_eq!(
        Bundle::parse(&cut).unwrap_err(),
        E::Decode {
            kind: DecodeKind::UnexpectedEnd
        }
    );
    // A byte after the rule.
    let long = rebody(&v3[..v3.len() - 4], &[RULE_BISECTION]);
    assert_eq!(
        Bundle::parse(&long).unwrap_err(),
        E::UnusedBody { extra: 1 }
    );
    // A v3 bundle labelled 1 or 2 leaves its tail over or misreads it.
    let mut as_v1 = v3.clone();
    as_v1[4] = 1;
    recrc(&mut as_v1);
    assert_eq!(
        Bundle::parse(&as_v1).unwrap_err(),
        E::UnusedBody { extra: 2 }
    );
    // Version 4 is unknown.
    let mut v4 = v3.clone();
    v4[4] = 4;
    recrc(&mut v4);
    assert_eq!(
        Bundle::parse(&v4).unwrap_err(),
        E::UnsupportedVersion { found: 4 }
    );
}

#[test]
fn rule_names_round_trip_and_an_unknown_name_is_a_typed_error() {
    for r in [LineSearchRule::Scan, LineSearchRule::Bisection] {
        assert_eq!(parse_rule(r.name()), Ok(r));
    }
    assert_eq!(
        parse_rule("golden-section"),
        Err(RuleError::UnknownName("golden-section".into()))
    );
    assert!(matches!(
        with_line_search(&[0u8; 3], LineSearchRule::Bisection),
        Err(RuleError::Parse(E::TooShort { len: 3 }))
    ));
}
