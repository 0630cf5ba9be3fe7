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
