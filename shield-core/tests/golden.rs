//! Golden determinism: the committed bundle and golden file are exactly what the generator makes,
//! every record replays bit for bit, and any single-bit change of an output is detected.

mod support;

use shield_core::golden::{GoldenError, GoldenRecord};
use shield_core::{Bundle, GoldenFile, Mode};
use support::golden_gen::{golden_bundle, golden_file, GOLDEN_RECORDS};

fn committed(name: &str) -> Vec<u8> {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../weights")
        .join(name);
    std::fs::read(&p)
        .unwrap_or_else(|e| panic!("{}: {e} (run the make_golden example)", p.display()))
}

#[track_caller]
fn golden(rec: &GoldenRecord, b: &Bundle<'_>, i: usize) {
    if let Err(m) = rec.replay(b) {
        panic!("golden record {i}: {m:?}");
    }
}

#[test]
fn committed_files_are_what_the_generator_makes() {
    let bundle = golden_bundle();
    assert!(
        committed("golden-v1.bin") == bundle,
        "weights/golden-v1.bin differs from the generator"
    );
    assert!(
        committed("golden-v1.golden") == golden_file(&bundle),
        "weights/golden-v1.golden differs"
    );
}

#[test]
fn every_record_replays_bit_for_bit() {
    let bytes = committed("golden-v1.bin");
    let b = Bundle::parse(&bytes).unwrap();
    let gbytes = committed("golden-v1.golden");
    let g = GoldenFile::parse(&gbytes).unwrap();
    assert_eq!(g.count as usize, GOLDEN_RECORDS);
    assert!(g.count >= 1000);
    for (i, rec) in g.records().enumerate() {
        golden(&rec, &b, i);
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
}

#[test]
fn any_single_output_bit_flip_is_detected() {
    let bytes = committed("golden-v1.bin");
    let b = Bundle::parse(&bytes).unwrap();
    let gbytes = committed("golden-v1.golden");
    let g = GoldenFile::parse(&gbytes).unwrap();
    let ad = usize::from(g.act_dim);
    let flip = |x: f32, bit: u32| f32::from_bits(x.to_bits() ^ (1 << bit));
    for (i, rec) in g.records().enumerate().step_by(13) {
        for bit in 0..32 {
            let mut r = rec;
            r.z_beta = r.z_beta.map(|z| z ^ (1 << bit));
            if rec.z_beta.is_some() {
                assert!(r.replay(&b).is_err(), "record {i}: z_beta bit {bit}");
            }
            let mut r = rec;
            r.decision.k = flip(r.decision.k, bit);
            assert!(r.replay(&b).is_err(), "record {i}: k bit {bit}");
            let mut r = rec;
            r.decision.z_beta = flip(r.decision.z_beta, bit);
            assert!(
                r.replay(&b).is_err(),
                "record {i}: decision z_beta bit {bit}"
            );
            for a in 0..ad {
                let mut r = rec;
                r.decision.action[a] = flip(r.decision.action[a], bit);
                assert!(r.replay(&b).is_err(), "record {i}: action {a} bit {bit}");
            }
        }
        for bit in 0..8 {
            let mut r = rec;
            r.decision.candidates ^= 1 << bit;
            assert!(r.replay(&b).is_err(), "record {i}: candidates bit {bit}");
        }
        let mut r = rec;
        r.decision.intervened = !r.decision.intervened;
        assert!(r.replay(&b).is_err(), "record {i}: intervened");
    }
}

#[test]
fn corrupted_golden_files_are_rejected() {
    let gbytes = committed("golden-v1.golden");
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
    assert_eq!(GoldenFile::parse(&[]).unwrap_err(), GoldenError::Size);
    // A golden file replayed against another bundle is refused up front.
    let other = support::Synth::new(&support::Spec::small(1))
        .int8_owned(16)
        .to_bytes();
    let ob = Bundle::parse(&other).unwrap();
    let g = GoldenFile::parse(&gbytes).unwrap();
    assert_eq!(g.replay_all(&ob).unwrap_err().0, u32::MAX);
}
