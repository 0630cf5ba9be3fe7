//! The independent Python reader (`tools/python/`, numpy and the standard library only) must
//! reproduce every golden file bit for bit: `python3 tools/python/check_golden.py`, run from the
//! workspace root, checks each one (`weights/README-golden.md`) and exits 0.
//!
//! Without a Python 3 that imports numpy the test prints why it was skipped and passes; CI
//! installs `python3-numpy`.

use cross_tests::{say, workspace};
use std::process::Command;

/// The first interpreter that imports numpy: `$PYTHON` if set, else `python3` on `PATH`, else
/// `/usr/bin/python3` (Debian's `python3-numpy` installs there, which a `python3` earlier on
/// `PATH`, e.g. a pyenv shim, does not see). `Err` says why none would do.
fn python_with_numpy() -> Result<String, String> {
    let mut candidates: Vec<String> = Vec::new();
    if let Ok(p) = std::env::var("PYTHON") {
        candidates.push(p);
    }
    candidates.push("python3".into());
    candidates.push("/usr/bin/python3".into());
    let mut why = Vec::new();
    for py in candidates {
        match Command::new(&py).args(["-c", "import numpy"]).output() {
            Ok(out) if out.status.success() => return Ok(py),
            Ok(out) => why.push(format!(
                "`{py} -c 'import numpy'` failed ({})",
                String::from_utf8_lossy(&out.stderr)
                    .lines()
                    .last()
                    .unwrap_or("no message")
                    .trim()
            )),
            Err(e) => why.push(format!("no `{py}` ({e})")),
        }
    }
    Err(why.join("; "))
}

#[test]
fn python_reader_reproduces_the_golden_vectors() {
    let py = match python_with_numpy() {
        Ok(py) => py,
        Err(why) => {
            say(&format!(
                "python reader test SKIPPED: {why} (install python3-numpy)"
            ));
            return;
        }
    };
    let out = Command::new(&py)
        .arg("tools/python/check_golden.py")
        .current_dir(workspace())
        .output()
        .expect("run check_golden.py");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "`{py} tools/python/check_golden.py` failed ({}):\n{stdout}{stderr}",
        out.status
    );
    // One OK line per committed golden file, each naming it.
    let golden: Vec<String> = std::fs::read_dir(workspace().join("weights"))
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.starts_with("golden-") && n.ends_with(".golden"))
        .collect();
    assert_eq!(golden.len(), 6, "golden files under weights/: {golden:?}");
    for name in &golden {
        assert!(
            stdout
                .lines()
                .any(|l| l.starts_with("check_golden: OK") && l.contains(&format!(" of {name} "))),
            "{name} was not reproduced:\n{stdout}{stderr}"
        );
    }
    assert!(
        stdout.lines().all(|l| l.starts_with("check_golden: OK")),
        "unexpected output:\n{stdout}{stderr}"
    );
    for line in stdout.lines() {
        say(&format!("python reader ({py}): {}", line.trim()));
    }
}
