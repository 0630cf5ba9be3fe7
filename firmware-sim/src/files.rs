//! Files the commands read and write, and where the workspace is (so `cargo run` and the installed
//! binary find the shipped bundles and the Cortex-M4 crate from any directory).

use std::path::{Path, PathBuf};

use anyhow::Context as _;

/// The workspace root: the directory above this crate's manifest.
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Locate a file: as given, or relative to the workspace root.
pub fn locate(path: &Path) -> Option<PathBuf> {
    if path.exists() {
        return Some(path.to_path_buf());
    }
    let in_repo = workspace_root().join(path);
    in_repo.exists().then_some(in_repo)
}

/// [`locate`] a bundle.
///
/// # Errors
/// `<path>: bundle not found`.
pub fn locate_bundle(path: &Path) -> anyhow::Result<PathBuf> {
    locate(path).with_context(|| format!("{}: bundle not found", path.display()))
}

/// Read a file, naming it in the error.
///
/// # Errors
/// The file cannot be read.
pub fn read(path: &Path) -> anyhow::Result<Vec<u8>> {
    std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))
}

/// Write a file, naming it in the error.
///
/// # Errors
/// The file cannot be written.
pub fn write(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    std::fs::write(path, bytes).with_context(|| format!("{}: cannot write", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locate_finds_workspace_files_from_anywhere() {
        let rel = Path::new("firmware-sim/Cargo.toml");
        let found = locate(rel).expect("the manifest is in the workspace");
        assert!(found.ends_with(rel));
        assert!(workspace_root().join("Cargo.toml").exists());
        assert!(locate(Path::new("no/such/file.bin")).is_none());
        let e = locate_bundle(Path::new("no/such/file.bin")).unwrap_err();
        assert_eq!(format!("{e:#}"), "no/such/file.bin: bundle not found");
    }

    #[test]
    fn read_and_write_name_the_file() {
        let e = read(Path::new("/no/such/dir/x.bin")).unwrap_err();
        assert!(format!("{e:#}").starts_with("/no/such/dir/x.bin: cannot read"));
        let e = write(Path::new("/no/such/dir/x.bin"), b"x").unwrap_err();
        assert!(format!("{e:#}").starts_with("/no/such/dir/x.bin: cannot write"));
    }
}
