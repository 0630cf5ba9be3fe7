//! Golden determinism: the committed bundles and golden files are exactly what the generator
//! makes, every record of every file replays bit for bit, the files cover what
//! `weights/README-golden.md` says they cover, and any single-bit change of an output is detected.

mod support;

use shield_core::golden::{GoldenError, GoldenRecord, MainOutput, GOLDEN_VERSION_MAIN};
use shield_core::{Bundle, GoldenFile, Mode, Precision, Rounding};
use support::golden_gen::{golden_sets, GOLDEN_RECORDS, WIDE_RECORDS};

fn committed(name: &str) -> Vec<u8> {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../weights")
        .join(name);
    std::fs::read(&p)
        .unwrap_or_else(|e| panic!("{}: {e} (run the make_golden example)", p.display()))
}

/// `(bundle name, golden name)` of every committed golden file.
const FILES: [(&str, &str); 6] = [
    ("golden-v1.bin", "golden-v1.golden"),
    ("golden-v1.bin", "golden-v1-main.golden"),
    ("golden-v1-f32.bin", "golden-v1-f32.golden"),
    ("golden-v1-ties-double.bin", "golden-v1-ties-double.golden"),
    ("golden-v1-ties-single.bin", "golden-v1-ties-single.golden"),
    ("golden-v1-zero.bin", "golden-v1-zero.golden"),
];

#[track_caller]
fn golden(rec: &GoldenRecord, b: &Bundle<'_>, name: &str, i: usize) {
    if let Err(m) = rec.replay(b) {
        panic!("{name} record {i}: {m:?}");
    }
}

#[test]
fn committed_files_are_what_the_generator_makes() {
    let sets = golden_sets();
    let names: Vec<_> = sets
        .iter()
        .map(|s| (s.bundle_name, s.golden_name))
        .collect();
    assert_eq!(names, FILES);
    for set in &sets {
        assert!(
            committed(set.bundle_name) == set.bundle,
            "weights/{} differs from the generator",
            set.bundle_name
        );
        assert!(
            committed(set.golden_name) == set.golden,
            "weights/{} differs from the generator",
            set.golden_name
        );
    }
}

#[test]
fn every_record_of_every_file_replays_bit_for_bit() {
    for (bn, gn) in FILES {
        let bytes = committed(bn);
        let b = Bundle::parse(&bytes).unwrap();
        let gbytes = committed(gn);
        let g = GoldenFile::parse(&gbytes).unwrap();
        let v2 = g.version == GOLDEN_VERSION_MAIN;
        assert_eq!(
            g.count as usize,
            if v2 { WIDE_RECORDS } else { GOLDEN_RECORDS }
        );
        for (i, rec) in g.records().enumerate() {
            golden(&rec, &b, gn, i);
        }
        assert_eq!(g.replay_all(&b), Ok(g.count));
        // Every branch is covered.
        let recs: Vec<_> = g.records().collect();
        let n1 = b.header().line_search_n + 1;
        let has = |f: &dyn Fn(&GoldenRecord) -> bool| recs.iter().any(f);
        assert!(has(&|r| r.mode == Mode::Train && !r.decision.intervened));
        assert!(has(&|r| r.mode == Mode::Train
            && r.decision.intervened
            && r.decision.candidates == 1));
        assert!(has(&|r| r.mode == Mode::Eval && r.decision.candidates == 1));
        assert!(has(&|r| r.mode == Mode::Eval
            && r.decision.candidates > 1
            && r.decision.candidates < n1));
        assert!(has(&|r| r.mode == Mode::Eval && r.decision.candidates == n1));
        assert!(has(&|r| r.decision.candidates == 0 && r.z_beta.is_none()));
        if !v2 {
            assert!(recs.iter().all(|r| r.main == MainOutput::NotRecorded));
            continue;
        }
        // Version 2: the main policy on every record, and the signed zeros of the k = 1
        // candidate (the proposal itself, bit for bit) in both modes.
        assert!(recs.iter().all(|r| matches!(r.main, MainOutput::Action(_))));
        for mode in [Mode::Train, Mode::Eval] {
            for zero in [0x8000_0000u32, 0] {
                assert!(
                    has(&|r| r.mode == mode
                        && r.decision.k == 1.0
                        && !r.decision.intervened
                        && r.decision.action().iter().any(|a| a.to_bits() == zero)),
                    "{gn}: no {mode:?} record keeps a {zero:#x} proposal component at k = 1"
                );
            }
        }
    }
}

#[test]
fn the_files_pin_what_they_claim() {
    let header = |n: &str| {
        Bundle::parse(&committed(n))
            .map(|b| b.header().clone())
            .unwrap()
    };
    assert_eq!(header("golden-v1.bin").precision, Precision::Int8);
    assert_eq!(header("golden-v1.bin").rounding, Rounding::Double);
    assert_eq!(header("golden-v1-f32.bin").precision, Precision::F32);
    let (d, s) = (
        header("golden-v1-ties-double.bin"),
        header("golden-v1-ties-single.bin"),
    );
    assert_eq!(
        (d.precision, d.rounding),
        (Precision::Int8, Rounding::Double)
    );
    assert_eq!(
        (s.precision, s.rounding),
        (Precision::Int8, Rounding::Single)
    );
    // The two ties bundles differ only in the rounding mode, and it shows in the outputs.
    let (bd, bs) = (
        committed("golden-v1-ties-double.bin"),
        committed("golden-v1-ties-single.bin"),
    );
    let diff: Vec<usize> = bd
        .iter()
        .zip(&bs)
        .enumerate()
        .filter(|(_, (a, b))| a != b)
        .map(|(i, _)| i)
        .collect();
    assert_eq!(bd.len(), bs.len());
    assert_eq!(diff.first(), Some(&11), "byte 11 is the rounding field");
    assert!(
        diff.iter().skip(1).all(|&i| i >= bd.len() - 4),
        "beyond it only the CRC differs"
    );
    let (gd, gs) = (
        committed("golden-v1-ties-double.golden"),
        committed("golden-v1-ties-single.golden"),
    );
    let (gd, gs) = (
        GoldenFile::parse(&gd).unwrap(),
        GoldenFile::parse(&gs).unwrap(),
    );
    let differing = gd
        .records()
        .zip(gs.records())
        .filter(|(a, b)| {
            let bits = |r: &GoldenRecord| {
                let o: Vec<u32> = r
                    .obs
                    .iter()
                    .chain(&r.proposed)
                    .map(|x| x.to_bits())
                    .collect();
                (o, r.mode)
            };
            assert_eq!(bits(a), bits(b));
            a.z_beta != b.z_beta
        })
        .count();
    assert!(
        differing >= 50,
        "only {differing} certificates differ between the rounding modes"
    );
    // The signed-zero file: row 0's ReLU output is the certificate on many records, and it is
    // +0.0 (fmlp::relu), never -0.0.
    let gz = committed("golden-v1-zero.golden");
    let gz = GoldenFile::parse(&gz).unwrap();
    let zeros = gz.records().filter(|r| r.z_beta == Some(0)).count();
    assert!(zeros >= 50, "only {zeros} zero certificates");
    assert!(gz.records().all(|r| r.z_beta != Some(0x8000_0000)));
    assert_eq!(shield_core::fmlp::relu(-0.0).to_bits(), 0);
    assert_eq!(shield_core::fmlp::relu(f32::NAN).to_bits(), 0);
    assert_eq!(shield_core::fmlp::relu(-1.0).to_bits(), 0);
    assert_eq!(shield_core::fmlp::relu(2.5), 2.5);
    // The old file's records are the new main file's bundle: the main policy of golden-v1.bin is
    // pinned too.
    let g1 = committed("golden-v1.golden");
    let gm = committed("golden-v1-main.golden");
    assert_eq!(
        GoldenFile::parse(&g1).unwrap().bundle_crc,
        GoldenFile::parse(&gm).unwrap().bundle_crc
    );
}

#[test]
fn any_single_output_bit_flip_is_detected() {
    for (bn, gn) in FILES {
        let bytes = committed(bn);
        let b = Bundle::parse(&bytes).unwrap();
        let gbytes = committed(gn);
        let g = GoldenFile::parse(&gbytes).unwrap();
        let ad = usize::from(g.act_dim);
        let flip = |x: f32, bit: u32| f32::from_bits(x.to_bits() ^ (1 << bit));
        for (i, rec) in g
            .records()
            .enumerate()
            .step_by(if g.count > 600 { 13 } else { 29 })
        {
            for bit in 0..32 {
                let mut r = rec;
                r.z_beta = r.z_beta.map(|z| z ^ (1 << bit));
                if rec.z_beta.is_some() {
                    assert!(r.replay(&b).is_err(), "{gn} record {i}: z_beta bit {bit}");
                }
                let mut r = rec;
                r.decision.k = flip(r.decision.k, bit);
                assert!(r.replay(&b).is_err(), "{gn} record {i}: k bit {bit}");
                let mut r = rec;
                r.decision.z_beta = flip(r.decision.z_beta, bit);
                assert!(
                    r.replay(&b).is_err(),
                    "{gn} record {i}: decision z_beta bit {bit}"
                );
                for a in 0..ad {
                    let mut r = rec;
                    r.decision.action[a] = flip(r.decision.action[a], bit);
                    assert!(
                        r.replay(&b).is_err(),
                        "{gn} record {i}: action {a} bit {bit}"
                    );
                    let mut r = rec;
                    if let MainOutput::Action(m) = &mut r.main {
                        m[a] = flip(m[a], bit);
                        assert!(r.replay(&b).is_err(), "{gn} record {i}: main {a} bit {bit}");
                    }
                }
            }
            for bit in 0..8 {
                let mut r = rec;
                r.decision.candidates ^= 1 << bit;
                assert!(
                    r.replay(&b).is_err(),
                    "{gn} record {i}: candidates bit {bit}"
                );
            }
            let mut r = rec;
            r.decision.intervened = !r.decision.intervened;
            assert!(r.replay(&b).is_err(), "{gn} record {i}: intervened");
            if matches!(rec.main, MainOutput::Action(_)) {
                let mut r = rec;
                r.main = MainOutput::Error;
                assert!(r.replay(&b).is_err(), "{gn} record {i}: main error flag");
            }
        }
    }
}

#[test]
fn corrupted_golden_files_are_rejected() {
    for (_, gn) in FILES {
        let gbytes = committed(gn);
        let mut bad = gbytes.clone();
        bad[30] ^= 1;
        assert_eq!(
            GoldenFile::parse(&bad).unwrap_err(),
            GoldenError::CrcMismatch
        );
        assert_eq!(
            GoldenFile::parse(&gbytes[..gbytes.len() - 1]).unwrap_err(),
            GoldenError::Size
        );
        let mut bad = gbytes.clone();
        bad[0] = b'X';
        assert_eq!(GoldenFile::parse(&bad).unwrap_err(), GoldenError::BadMagic);
        let mut bad = gbytes.clone();
        bad[4] = 3;
        assert_eq!(
            GoldenFile::parse(&bad).unwrap_err(),
            GoldenError::UnsupportedVersion
        );
        // A version-1 file relabelled as version 2 (or back) no longer matches its size.
        let mut bad = gbytes.clone();
        bad[4] ^= 3;
        assert_eq!(GoldenFile::parse(&bad).unwrap_err(), GoldenError::Size);
    }
    assert_eq!(GoldenFile::parse(&[]).unwrap_err(), GoldenError::Size);
    // A golden file replayed against another bundle is refused up front.
    let other = support::Synth::new(&support::Spec::small(1))
        .int8_owned(16)
        .to_bytes();
    let ob = Bundle::parse(&other).unwrap();
    for (_, gn) in FILES {
        let gbytes = committed(gn);
        let g = GoldenFile::parse(&gbytes).unwrap();
        assert_eq!(g.replay_all(&ob).unwrap_err().0, u32::MAX);
    }
}

/// The explicit ReLU changes nothing on the x86-64 host, where `f32::max(-0.0, 0.0)` is already
/// `+0.0`: same bits as `max` for every sign, exponent and a spread of mantissas (so the shipped
/// bundles' host results are unchanged; only the Cortex-M4's `-0.0` became `+0.0`).
#[cfg(target_arch = "x86_64")]
#[test]
fn relu_has_the_bits_of_the_host_max() {
    for hi in 0u32..(1 << 9) {
        for lo in [0u32, 1, 0x1234, 0x40_0000, 0x7f_ffff] {
            let x = f32::from_bits((hi << 23) | lo);
            assert_eq!(
                shield_core::fmlp::relu(x).to_bits(),
                x.max(0.0).to_bits(),
                "{x:?}"
            );
        }
    }
}
