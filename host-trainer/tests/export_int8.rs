//! The calibrated int8 export (`export --precision int8`): the written bundle parses and
//! re-encodes to the same bytes, the int8 margin's guarantee holds on the calibration pairs it
//! was fitted on, and a refused export writes nothing.

use host_trainer::calibrate::{calibration_pairs, calibration_set, CalibrateOptions};
use host_trainer::cli::train::{report_path, run_export, ExportArgs};
use host_trainer::experiment::{load_state, train, TrainOptions};
use shield_core::{encoded_len, write_bundle, Bundle, Precision};
use std::path::{Path, PathBuf};

mod support;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ht-int8-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A three-episode Cartpole-Move run with coverage rollouts (all three buffers filled).
fn tiny_run(dir: &Path) {
    let cfg = support::tiny(&["coverage_share=0.5"]);
    train(cfg, dir, &TrainOptions::default(), &mut |_, _| {}).unwrap();
}

fn args(run: &Path, out: &Path, min_agreement: f64) -> ExportArgs {
    ExportArgs {
        run: run.to_path_buf(),
        out: out.to_path_buf(),
        precision: "int8".into(),
        bundle: None,
        calibration: 256,
        held_out: 400,
        episodes: 2,
        seed: 3,
        min_agreement,
        max_unsafe_passes: usize::MAX,
        range_coverage: 1.0,
        held_out_csv: None,
    }
}

#[test]
fn int8_export_round_trips_holds_its_margin_and_writes_nothing_when_refused() {
    let d = tmp("export");
    let run = d.join("run");
    tiny_run(&run);

    // Accepted (thresholds lowered): bundle, report and the held-out pairs written.
    let out = d.join("shield-int8.bin");
    let csv = d.join("pairs.csv");
    let mut accepted = args(&run, &out, 0.0);
    accepted.held_out_csv = Some(csv.clone());
    assert!(run_export(&accepted).unwrap());
    let bytes = std::fs::read(&out).unwrap();
    let b = Bundle::parse(&bytes).unwrap();
    assert_eq!(b.header().precision, Precision::Int8);
    let mut again = vec![0u8; encoded_len(b.parts())];
    let n = write_bundle(b.parts(), &mut again).unwrap();
    assert_eq!(&again[..n], &bytes[..], "parse -> write is the identity");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report_path(&out)).unwrap()).unwrap();
    assert_eq!(report["int8_crc"], format!("{:08x}", b.crc()));
    assert!(report["held_out"]["pairs"].as_u64().unwrap() >= 400);

    // The CSV holds exactly the report's pairs, and its columns give the report's figures back.
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(&head[..5], ["obs0", "obs1", "obs2", "obs3", "act0"]);
    let rows: Vec<Vec<f64>> = lines
        .map(|l| {
            // Each value is an f32 in shortest round-trip form: parse as f32, then widen.
            l.split(',')
                .map(|x| f64::from(x.parse::<f32>().unwrap()))
                .collect()
        })
        .collect();
    let ho = &report["held_out"];
    assert_eq!(rows.len() as u64, ho["pairs"].as_u64().unwrap());
    let share = |f: &dyn Fn(&[f64]) -> bool| {
        rows.iter().filter(|r| f(r)).count() as f64 / rows.len() as f64
    };
    assert_eq!(
        share(&|r| r[7] == r[8]),
        ho["switch_agreement"].as_f64().unwrap()
    );
    assert_eq!(
        share(&|r| r[9] == r[10]),
        ho["k_agreement"].as_f64().unwrap()
    );
    let (thr, dc) = (
        f64::from(b.header().eval_threshold),
        f64::from(report["certification_margin"].as_f64().unwrap() as f32),
    );
    let near = ho["near_threshold"].as_array().unwrap();
    assert_eq!(near.len(), 4);
    for pair in near {
        let (dist, p) = (pair[0].as_f64().unwrap(), pair[1].as_f64().unwrap());
        assert_eq!(
            share(&|r| (r[5] + dc - thr).abs() <= dist),
            p,
            "within {dist}"
        );
    }

    // The guarantee, on the pairs the margin was fitted on: every pair the f32 bundle rejects,
    // the int8 bundle rejects.
    let state = load_state(&run).unwrap();
    let f32_bytes = host_trainer::experiment::current_bundle(
        &state,
        &tasks::spec(tasks::TaskId::CartpoleMove),
        "test",
    )
    .unwrap();
    let f = Bundle::parse(&f32_bytes).unwrap();
    let opts = CalibrateOptions {
        per_buffer: 256,
        seed: 3,
        ..CalibrateOptions::default()
    };
    let (obs, acts, counts) = calibration_set(&state, &opts).unwrap();
    assert!(counts.iter().all(|&c| c == 256), "{counts:?}");
    let (thr, dc, m) = (
        f.header().eval_threshold,
        f.header().margin,
        b.header().margin,
    );
    assert!(m >= dc);
    let (mut rejected, mut bad) = (0, 0);
    for (o, a) in calibration_pairs(&f, &b, &obs, &acts, 3).unwrap() {
        let (zf, zq) = (f.z_beta(&o, &a).unwrap(), b.z_beta(&o, &a).unwrap());
        if zf + dc > thr {
            rejected += 1;
            bad += usize::from(zq + m <= thr);
        }
    }
    assert!(rejected > 0, "the check must see f32 rejections");
    assert_eq!(
        bad, 0,
        "int8 passes of an f32 rejection on the calibration set"
    );

    // Refused: full agreement demanded of a synthetic shield that passes about half of all
    // proposals (so decisions sit near its threshold), quantized with ranges covering only the
    // middle half of each tensor's values (coarse on purpose): nothing written.
    let mixed = d.join("mixed-f32.bin");
    let synth = firmware_sim::synthetic::Synthetic {
        hidden: 16,
        certify: firmware_sim::synthetic::Certify::Mixed,
        ..firmware_sim::synthetic::Synthetic::new(tasks::TaskId::CartpoleMove)
    };
    std::fs::write(&mixed, firmware_sim::synthetic::bundle(&synth)).unwrap();
    let refused = d.join("refused.bin");
    let mut coarse = args(&run, &refused, 1.0);
    coarse.bundle = Some(mixed);
    coarse.range_coverage = 0.5;
    coarse.max_unsafe_passes = 0;
    assert!(!run_export(&coarse).unwrap());
    assert!(!refused.exists() && !report_path(&refused).exists());
}
