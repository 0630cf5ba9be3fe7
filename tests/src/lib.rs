//! Cross-crate tests live in `tests/tests/`; this library holds what several of them share.

use std::io::Write as _;
use std::path::{Path, PathBuf};

/// Print past the test harness's capture, so skips and figures show in a plain `cargo test`.
pub fn say(msg: &str) {
    let _ = writeln!(std::io::stderr(), "{msg}");
}

/// The workspace root (the directory above this crate).
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap_or(Path::new(".."))
        .to_path_buf()
}

/// One firmware step at `now_us` with a frame stamped `frame_us` (the firmware tests' shape).
pub fn fw_step(
    fw: &mut shield_firmware::control::Firmware<'_, '_>,
    now_us: u64,
    frame_us: u64,
    obs: &[f32],
    applied: Option<&[f32]>,
    main: shield_firmware::control::MainSource<'_>,
) -> shield_firmware::control::Command {
    use shield_firmware::control::{SensorFrame, StepInput};
    fw.step(
        &StepInput {
            now_us,
            frame: SensorFrame {
                timestamp_us: frame_us,
                obs,
            },
            applied,
        },
        main,
    )
}

/// The synthetic Cartpole-Move bundle (obs 4, act 1) with the answer `predict:frames`, the
/// predictor `(knots, coefficients)`, a table of ±1 per component with steps of 0.1, stuck
/// after 1 frame and the safe action −0.5.
pub fn cartpole_predict_bundle(frames: u16, knots: u8, coefficients: Vec<f32>) -> Vec<u8> {
    use firmware_sim::synthetic::{self, Synthetic};
    let base = synthetic::bundle(&Synthetic::new(tasks::TaskId::CartpoleMove));
    let p = bundle_build::OwnedFaultPolicy {
        low: vec![-1.0; 4],
        high: vec![1.0; 4],
        max_step: vec![0.1; 4],
        stuck_frames: 1,
        repair: 0,
        repair_frames: 4,
        answer: shield_core::Answer::Predict { frames },
        safe_action: vec![-0.5],
        predictor: Some(bundle_build::OwnedPredictor {
            knots,
            coefficients,
        }),
    };
    bundle_build::with_fault_policy(&base, Some(&p)).unwrap_or_default()
}
