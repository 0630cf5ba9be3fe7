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
