//! One test per `BundleError` variant, each made by corrupting a good bundle, plus writer tests.

mod support;

use shield_core::{
    write_bundle, Bundle, BundleError as E, DecodeKind, Field, I8Output, NetId, Tensor, Tensors,
    WriteError, PREAMBLE_LEN,
};
use support::{recrc, Owned, OwnedOut, OwnedTensors, Spec, Synth};

fn synth() -> Synth {
    Synth::new(&Spec::small(7))
}

fn f32_owned() -> Owned {
    synth().f32_owned()
}

fn int8_owned() -> Owned {
    synth().int8_owned(64)
}

/// Encode without validation (framing and CRC correct) and expect exactly `want` from parse.
#[track_caller]
fn expect(owned: &Owned, want: E) {
    let parts = owned.parts();
    let mut buf = vec![0u8; shield_core::encoded_len(&parts)];
    let n = shield_core::write_bundle_unchecked(&parts, &mut buf).unwrap();
    assert_eq!(Bundle::parse(&buf[..n]).unwrap_err(), want);
    assert!(!want.to_string().is_empty());
    // The checked writer refuses the same parts with the same error.
    assert_eq!(
        write_bundle(&parts, &mut buf).unwrap_err(),
        WriteError::Invalid(want)
    );
}

#[track_caller]
fn expect_bytes(bytes: &[u8], want: E) {
    assert_eq!(Bundle::parse(bytes).unwrap_err(), want);
    assert!(!want.to_string().is_empty());
}

#[test]
fn good_bundles_round_trip() {
    for owned in [f32_owned(), int8_owned()] {
        let bytes = owned.to_bytes();
        let b = Bundle::parse(&bytes).unwrap();
        assert_eq!(b.parts(), &owned.parts());
        assert_eq!(
            b.crc(),
            u32::from_le_bytes(bytes[bytes.len() - 4..].try_into().unwrap())
        );
        assert!(b.has_main_policy());
        assert_eq!(shield_core::bundle_len(&bytes).unwrap(), bytes.len());
        // bundle_len cuts a bundle out of a larger (erased) flash region.
        let mut flash = bytes.clone();
        flash.resize(bytes.len() + 100, 0xFF);
        let n = shield_core::bundle_len(&flash).unwrap();
        assert_eq!(Bundle::parse(&flash[..n]).unwrap().parts(), &owned.parts());
    }
}

#[test]
fn without_main_policy() {
    let mut o = int8_owned();
    o.main = None;
    let bytes = o.to_bytes();
    assert!(!Bundle::parse(&bytes).unwrap().has_main_policy());
}

#[test]
fn writer_buffer_too_small() {
    let o = f32_owned();
    let parts = o.parts();
    let need = shield_core::encoded_len(&parts);
    for cap in [0, 5, PREAMBLE_LEN + 4, need - 1] {
        let mut buf = vec![0u8; cap];
        assert_eq!(
            write_bundle(&parts, &mut buf).unwrap_err(),
            WriteError::BufferTooSmall {
                capacity: cap as u32
            }
        );
    }
    let mut buf = vec![0u8; need];
    assert_eq!(write_bundle(&parts, &mut buf).unwrap(), need);
}

// ---- framing ----

#[test]
fn too_short() {
    let bytes = f32_owned().to_bytes();
    expect_bytes(&bytes[..13], E::TooShort { len: 13 });
    expect_bytes(&[], E::TooShort { len: 0 });
}

#[test]
fn bad_magic() {
    let mut bytes = f32_owned().to_bytes();
    bytes[0] ^= 1;
    expect_bytes(&bytes, E::BadMagic);
}

#[test]
fn unsupported_version() {
    let mut bytes = f32_owned().to_bytes();
    bytes[4] = 4; // 1, 2 and 3 are read (docs/bundle-v3.md)
    expect_bytes(&bytes, E::UnsupportedVersion { found: 4 });
}

#[test]
fn truncated() {
    let bytes = f32_owned().to_bytes();
    let n = bytes.len() as u32;
    expect_bytes(
        &bytes[..bytes.len() - 1],
        E::Truncated {
            declared: n,
            available: n - 1,
        },
    );
}

#[test]
fn trailing_bytes() {
    let mut bytes = f32_owned().to_bytes();
    bytes.push(0);
    expect_bytes(&bytes, E::TrailingBytes { extra: 1 });
}

#[test]
fn crc_mismatch() {
    let mut bytes = f32_owned().to_bytes();
    let n = bytes.len();
    let stored = u32::from_le_bytes(bytes[n - 4..].try_into().unwrap());
    bytes[n - 1] ^= 0x80;
    expect_bytes(
        &bytes,
        E::CrcMismatch {
            stored: stored ^ 0x8000_0000,
            computed: stored,
        },
    );
}

#[test]
fn decode() {
    let mut bytes = f32_owned().to_bytes();
    // The first body byte is the `precision` enum tag (0 = F32, 1 = Int8).
    bytes[PREAMBLE_LEN] = 9;
    recrc(&mut bytes);
    expect_bytes(
        &bytes,
        E::Decode {
            kind: DecodeKind::Invalid,
        },
    );
}

#[test]
fn unused_body() {
    let mut bytes = f32_owned().to_bytes();
    let n = bytes.len();
    bytes.insert(n - 4, 0xAB);
    let body_len = u32::from_le_bytes(bytes[6..10].try_into().unwrap()) + 1;
    bytes[6..10].copy_from_slice(&body_len.to_le_bytes());
    recrc(&mut bytes);
    expect_bytes(&bytes, E::UnusedBody { extra: 1 });
}

// ---- header ----

#[test]
fn dim_out_of_range() {
    let mut o = f32_owned();
    o.header.rows = 0;
    expect(
        &o,
        E::DimOutOfRange {
            field: Field::Rows,
            value: 0,
            max: 8,
        },
    );
    o.header.rows = 3;
    o.header.obs_dim = 65;
    expect(
        &o,
        E::DimOutOfRange {
            field: Field::ObsDim,
            value: 65,
            max: 64,
        },
    );
}

#[test]
fn vector_length() {
    let mut o = f32_owned();
    o.header.obs_mean.pop();
    expect(
        &o,
        E::VectorLength {
            field: Field::ObsMean,
            expected: 7,
            found: 6,
        },
    );
}

#[test]
fn non_finite_header() {
    let mut o = f32_owned();
    o.header.act_low[1] = f32::NAN;
    expect(
        &o,
        E::NonFiniteHeader {
            field: Field::ActLow,
            index: 1,
        },
    );
    let mut o = f32_owned();
    o.header.phi_inv_beta = f32::INFINITY;
    expect(
        &o,
        E::NonFiniteHeader {
            field: Field::PhiInvBeta,
            index: 0,
        },
    );
}

#[test]
fn bounds_order() {
    let mut o = f32_owned();
    o.header.act_low[1] = o.header.act_high[1];
    expect(&o, E::BoundsOrder { index: 1 });
}

#[test]
fn non_positive_std() {
    let mut o = f32_owned();
    o.header.obs_std[3] = 0.0;
    expect(&o, E::NonPositiveStd { index: 3 });
}

#[test]
fn log_std_order() {
    let mut o = f32_owned();
    o.header.log_std_min = o.header.log_std_max;
    expect(&o, E::LogStdOrder);
}

#[test]
fn beta_out_of_range() {
    let mut o = f32_owned();
    o.header.beta = 1.0;
    expect(&o, E::BetaOutOfRange);
}

#[test]
fn line_search_n() {
    let mut o = f32_owned();
    o.header.line_search_n = 0;
    expect(&o, E::LineSearchN);
}

#[test]
fn negative_margin() {
    let mut o = f32_owned();
    o.header.margin = -0.1;
    expect(&o, E::NegativeMargin);
}

// ---- networks ----

#[test]
fn layer_count() {
    let mut o = f32_owned();
    o.shield.layers.clear();
    expect(
        &o,
        E::LayerCount {
            net: NetId::Shield,
            count: 0,
        },
    );
}

#[test]
fn width_out_of_range() {
    let mut o = f32_owned();
    o.trunk.layers[0].n_out = 0;
    expect(
        &o,
        E::WidthOutOfRange {
            net: NetId::Trunk,
            layer: 0,
            width: 0,
        },
    );
    o.trunk.layers[0].n_out = 257;
    expect(
        &o,
        E::WidthOutOfRange {
            net: NetId::Trunk,
            layer: 0,
            width: 257,
        },
    );
}

#[test]
fn shape_chain() {
    let mut o = f32_owned();
    o.trunk.layers[1].n_in += 1;
    expect(
        &o,
        E::ShapeChain {
            net: NetId::Trunk,
            layer: 1,
            expected: 37,
            found: 38,
        },
    );
}

#[test]
fn input_width() {
    let mut o = f32_owned();
    o.shield.layers[0].n_in += 1;
    expect(
        &o,
        E::InputWidth {
            net: NetId::Shield,
            expected: 7,
            found: 8,
        },
    );
}

#[test]
fn output_width() {
    // A head generated for one more constraint row: consistent tensors, wrong output width.
    let mut spec = Spec::small(7);
    spec.rows += 1;
    let other = Synth::new(&spec).f32_owned();
    let mut o = f32_owned();
    o.mu = other.mu;
    expect(
        &o,
        E::OutputWidth {
            net: NetId::MuHead,
            expected: 3,
            found: 4,
        },
    );
}

#[test]
fn byte_count() {
    let mut o = f32_owned();
    if let OwnedTensors::F32 { w, .. } = &mut o.trunk.layers[0].t {
        w.pop();
    }
    let expected = 4 * 9 * 37;
    expect(
        &o,
        E::ByteCount {
            net: NetId::Trunk,
            layer: 0,
            tensor: Tensor::Weights,
            expected,
            found: expected - 1,
        },
    );
    let mut o = int8_owned();
    if let OwnedTensors::I8 {
        out: OwnedOut::Requant { shift, .. },
        ..
    } = &mut o.trunk.layers[1].t
    {
        shift.push(0);
    }
    expect(
        &o,
        E::ByteCount {
            net: NetId::Trunk,
            layer: 1,
            tensor: Tensor::Shift,
            expected: 29,
            found: 30,
        },
    );
}

#[test]
fn precision_mismatch() {
    let mut o = f32_owned();
    o.header.precision = shield_core::Precision::Int8;
    expect(
        &o,
        E::PrecisionMismatch {
            net: NetId::Trunk,
            layer: 0,
        },
    );
}

#[test]
fn output_stage() {
    let mut o = int8_owned();
    // The trunk's last layer dequantizes: only heads and policies may end in f32.
    if let OwnedTensors::I8 { out, .. } = &mut o.trunk.layers[1].t {
        *out = OwnedOut::Dequant {
            scale: vec![0; 4 * 29],
        };
    }
    expect(
        &o,
        E::OutputStage {
            net: NetId::Trunk,
            layer: 1,
        },
    );
}

#[track_caller]
fn requant_of(o: &mut Owned, layer: usize) -> (&mut Vec<u8>, &mut Vec<u8>) {
    match &mut o.trunk.layers[layer].t {
        OwnedTensors::I8 {
            out: OwnedOut::Requant { q, shift, .. },
            ..
        } => (q, shift),
        _ => panic!("trunk layers requantize"),
    }
}

#[test]
fn shift_out_of_range() {
    for bad in [31i8, -32] {
        let mut o = int8_owned();
        requant_of(&mut o, 0).1[5] = bad as u8;
        expect(
            &o,
            E::ShiftOutOfRange {
                net: NetId::Trunk,
                layer: 0,
                channel: 5,
                shift: bad,
            },
        );
    }
    // The extremes are accepted.
    for ok in [30i8, -31] {
        let mut o = int8_owned();
        requant_of(&mut o, 0).1[5] = ok as u8;
        assert!(Bundle::parse(&o.to_bytes()).is_ok());
    }
}

#[test]
fn negative_multiplier() {
    let mut o = int8_owned();
    requant_of(&mut o, 1).0[4..8].copy_from_slice(&(-1i32).to_le_bytes());
    expect(
        &o,
        E::NegativeMultiplier {
            net: NetId::Trunk,
            layer: 1,
            channel: 1,
        },
    );
}

#[test]
fn accumulator_bound() {
    let mut o = int8_owned();
    let limit = (1i32 << 30) + ((1 << 30) - 1) - 9 * 127 * 255; // largest allowed |bias| for n_in = 9
    for (bias, ok) in [(limit, true), (limit + 1, false), (-limit - 1, false)] {
        if let OwnedTensors::I8 { b, .. } = &mut o.trunk.layers[0].t {
            b[8..12].copy_from_slice(&bias.to_le_bytes());
        }
        if ok {
            assert!(Bundle::parse(&o.to_bytes()).is_ok());
        } else {
            expect(
                &o,
                E::AccumulatorBound {
                    net: NetId::Trunk,
                    layer: 0,
                    channel: 2,
                },
            );
        }
    }
}

#[test]
fn weight_out_of_range() {
    let mut o = int8_owned();
    if let OwnedTensors::I8 { w, .. } = &mut o.shield.layers[0].t {
        w[10] = 0x80;
    }
    expect(
        &o,
        E::WeightOutOfRange {
            net: NetId::Shield,
            layer: 0,
            index: 10,
        },
    );
}

#[test]
fn non_finite_tensor() {
    let mut o = f32_owned();
    if let OwnedTensors::F32 { b, .. } = &mut o.log_sigma.layers[1].t {
        b[4..8].copy_from_slice(&f32::NAN.to_le_bytes());
    }
    expect(
        &o,
        E::NonFiniteTensor {
            net: NetId::LogSigmaHead,
            layer: 1,
            tensor: Tensor::Bias,
            index: 1,
        },
    );
    let mut o = int8_owned();
    if let OwnedTensors::I8 {
        out: OwnedOut::Dequant { scale },
        ..
    } = &mut o.mu.layers[1].t
    {
        scale[0..4].copy_from_slice(&f32::INFINITY.to_le_bytes());
    }
    expect(
        &o,
        E::NonFiniteTensor {
            net: NetId::MuHead,
            layer: 1,
            tensor: Tensor::Scale,
            index: 0,
        },
    );
}

#[test]
fn bad_input_scale() {
    let mut o = int8_owned();
    o.main.as_mut().unwrap().input_scale = 0.0;
    expect(&o, E::BadInputScale { net: NetId::Main });
}

#[test]
fn zero_point_mismatch() {
    let mut o = int8_owned();
    if let OwnedTensors::I8 { in_zero, .. } = &mut o.trunk.layers[1].t {
        *in_zero = in_zero.wrapping_add(1);
    }
    expect(
        &o,
        E::ZeroPointMismatch {
            net: NetId::Trunk,
            layer: 1,
        },
    );
    let mut o = int8_owned();
    o.log_sigma.input_zero = o.log_sigma.input_zero.wrapping_add(1);
    expect(
        &o,
        E::ZeroPointMismatch {
            net: NetId::LogSigmaHead,
            layer: 0,
        },
    );
}

#[test]
fn views_match_kinds() {
    // The parsed int8 bundle exposes the tensors it was written with.
    let o = int8_owned();
    let bytes = o.to_bytes();
    let b = Bundle::parse(&bytes).unwrap();
    match &b.parts().drc.mu.layers[1].tensors {
        Tensors::I8 {
            output: I8Output::Dequant { scale },
            ..
        } => assert_eq!(scale.len(), 4 * 3),
        other => panic!("mu head ends in a dequant layer, got {other:?}"),
    }
}
