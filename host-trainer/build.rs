//! Records the git commit the trainer is built from as `GIT_REV`, so every bundle it exports says
//! which source produced it (`firmware-sim inspect` shows it as the provenance revision).
//!
//! An explicit `GIT_REV` in the environment wins; outside a git checkout (a source tarball) the
//! trainer falls back to its crate version. Uncommitted changes are not marked: the revision is
//! the commit the tree started from.

use std::process::Command;

fn main() {
    println!("cargo:rerun-if-env-changed=GIT_REV");
    // A new commit moves HEAD or the branch it points to; both live under .git.
    println!("cargo:rerun-if-changed=../.git/HEAD");
    println!("cargo:rerun-if-changed=../.git/refs/heads");
    if std::env::var_os("GIT_REV").is_some() {
        return;
    }
    let out = Command::new("git")
        .args(["rev-parse", "--short=12", "HEAD"])
        .output();
    if let Ok(out) = out {
        let rev = String::from_utf8_lossy(&out.stdout).trim().to_string();
        if out.status.success() && !rev.is_empty() {
            println!("cargo:rustc-env=GIT_REV=host-trainer@{rev}");
        }
    }
}
