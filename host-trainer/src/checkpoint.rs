//! Crash-safe files: every write goes to a temporary file in the same directory, is flushed to
//! disk, then renamed over the target, so a kill at any instant leaves either the old file or the
//! new one, never half of one. Checkpoints are postcard-encoded (compact, exact for f32).

use anyhow::{Context, Result};
use serde::{de::DeserializeOwned, Serialize};
use std::io::Write as _;
use std::path::{Path, PathBuf};

/// The checkpoint file of a run directory.
pub fn checkpoint_path(run_dir: &Path) -> PathBuf {
    run_dir.join("checkpoint.bin")
}

/// Write `bytes` to `path` atomically (temp file + fsync + rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .context("write_atomic: path has no file name")?;
    let tmp = dir.join(format!(".{}.tmp", name.to_string_lossy()));
    {
        let mut f =
            std::fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
        f.write_all(bytes)
            .with_context(|| format!("writing {}", tmp.display()))?;
        f.sync_all()
            .with_context(|| format!("syncing {}", tmp.display()))?;
    }
    std::fs::rename(&tmp, path)
        .with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))?;
    Ok(())
}

/// Serialise `state` and write it atomically to `path`.
pub fn save<T: Serialize>(path: &Path, state: &T) -> Result<()> {
    let bytes = postcard::to_allocvec(state).context("encoding checkpoint")?;
    write_atomic(path, &bytes)
}

/// Read a checkpoint written by [`save`].
pub fn load<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    postcard::from_bytes(&bytes).with_context(|| {
        format!(
            "{}: not a checkpoint of this trainer version",
            path.display()
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn save_load_round_trip_and_no_temp_left() {
        let dir = std::env::temp_dir().join(format!("ckpt-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("c.bin");
        let state = (
            vec![1.5f32, -0.0, f32::MIN_POSITIVE],
            42u64,
            "x".to_string(),
        );
        save(&p, &state).unwrap();
        save(&p, &state).unwrap(); // overwrite works
        let back: (Vec<f32>, u64, String) = load(&p).unwrap();
        assert_eq!(back, state);
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 1);
        let bad = load::<(Vec<f32>, u64, String)>(&dir.join("missing.bin")).unwrap_err();
        assert!(format!("{bad:#}").contains("missing.bin"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
