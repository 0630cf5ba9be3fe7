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

/// A Python with numpy, or `None` after saying that `test` is skipped and why.
fn python_or_skip(test: &str) -> Option<String> {
    python_with_numpy()
        .map_err(|why| say(&format!("{test} SKIPPED: {why} (install python3-numpy)")))
        .ok()
}

#[test]
fn python_reader_reproduces_the_golden_vectors() {
    let Some(py) = python_or_skip("python reader test") else {
        return;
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

/// `fault_policy.py BUNDLE` as JSON (`None` with the reason when no numpy Python is found).
fn python_policy(py: &str, path: &std::path::Path) -> (bool, String) {
    let out = Command::new(py)
        .arg("tools/python/fault_policy.py")
        .arg(path)
        .current_dir(workspace())
        .output()
        .expect("run fault_policy.py");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).trim().to_string(),
    )
}

/// `fault_policy.py` refuses `bytes` (a bundle shield-core refuses) with `variant` and
/// shield-core's error text.
#[track_caller]
fn python_refuses_as_shield_core(py: &str, bytes: &[u8], variant: &str) {
    let err = shield_core::Bundle::parse(bytes).unwrap_err();
    let path = std::env::temp_dir().join(format!("bad-{variant}-{}.bin", std::process::id()));
    std::fs::write(&path, bytes).unwrap();
    let (ok, got) = python_policy(py, &path);
    let _ = std::fs::remove_file(&path);
    assert!(!ok);
    assert!(
        got.ends_with(&format!("{variant}: {err}")),
        "{got} vs {err}"
    );
}

fn hex(xs: impl IntoIterator<Item = f32>) -> Vec<String> {
    xs.into_iter()
        .map(|x| format!("{:08x}", x.to_bits()))
        .collect()
}

/// What `fault_policy.py` must print for `b`, from shield-core.
fn rust_policy(b: &shield_core::Bundle<'_>) -> serde_json::Value {
    let policy = b.fault_policy().map(|f| {
        let n = usize::from(b.header().obs_dim);
        let col = |k: usize| hex((0..n).map(|i| [f.entry(i).0, f.entry(i).1, f.entry(i).2][k]));
        let answer = match f.answer {
            shield_core::Answer::SafeDefault => "SafeDefault",
            shield_core::Answer::HoldShield { .. } => "HoldShield",
            shield_core::Answer::ExtrapolateShield { .. } => "ExtrapolateShield",
            shield_core::Answer::HoldMeanCommand { .. } => "HoldMeanCommand",
            shield_core::Answer::FilterSafeDefault { .. } => "FilterSafeDefault",
            shield_core::Answer::Predict { .. } => "Predict",
        };
        let predictor = f.predictor.map(|p| {
            let len = shield_core::predictor_len(n, usize::from(b.header().act_dim), p.knots);
            serde_json::json!({
                "knots": p.knots,
                "coefficients": hex((0..len).map(|k| p.coefficient(k))),
            })
        });
        serde_json::json!({
            "low": col(0), "high": col(1), "max_step": col(2),
            "stuck_frames": f.stuck_frames, "repair": f.repair, "repair_frames": f.repair_frames, "answer": answer, "frames": f.answer.frames(),
            "safe_action": hex(f.safe_action.iter().copied()),
            "predictor": predictor,
        })
    });
    let rule = match b.line_search_rule() {
        shield_core::LineSearchRule::Scan => "Scan",
        shield_core::LineSearchRule::Bisection => "Bisection",
    };
    serde_json::json!({
        "version": b.format_version(),
        "crc": format!("{:#010x}", b.crc()),
        "line_search": rule,
        "policy": policy,
    })
}

/// Format v2 (docs/bundle-v2.md): the Python reader reads every bundle under `weights/` as
/// shield-core does (version, CRC, and each fault-policy value bit for bit), and refuses a
/// corrupted policy with shield-core's error text.
#[test]
fn python_reader_reads_every_bundles_fault_policy_as_shield_core() {
    let Some(py) = python_or_skip("python fault-policy test") else {
        return;
    };
    let mut v2 = 0;
    let mut last_v2: Option<Vec<u8>> = None;
    for e in std::fs::read_dir(workspace().join("weights")).unwrap() {
        let path = e.unwrap().path();
        if path.extension().and_then(|x| x.to_str()) != Some("bin") {
            continue;
        }
        let bytes = std::fs::read(&path).unwrap();
        let b = shield_core::Bundle::parse(&bytes).unwrap();
        let want = rust_policy(&b);
        let (ok, got) = python_policy(&py, &path);
        assert!(ok, "{}: {got}", path.display());
        let got: serde_json::Value = serde_json::from_str(&got).unwrap();
        assert_eq!(got, want, "{}", path.display());
        if b.fault_policy().is_some() {
            v2 += 1;
            last_v2 = Some(bytes.clone());
        }
    }
    say(&format!(
        "python reader: {v2} bundles of format v2 read as shield-core reads them"
    ));
    // A corrupted policy: a NaN max_step in component 0, the CRC recomputed.
    if let Some(mut bytes) = last_v2 {
        let b = shield_core::Bundle::parse(&bytes).unwrap();
        let table = b.fault_policy().unwrap().table;
        let at = table.as_ptr() as usize - bytes.as_ptr() as usize + 8;
        drop(b);
        bytes[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
        let n = bytes.len() - 4;
        let crc = shield_core::crc32(&bytes[..n]);
        bytes[n..].copy_from_slice(&crc.to_le_bytes());
        python_refuses_as_shield_core(&py, &bytes, "FaultTableNonFinite");
    }
}

/// `precision_study.py` re-implements the DRC, `π_h` and the Eval line search in float64 and
/// refuses (exit 1) when that model does not reproduce the CSV's f32 certificates and chosen `k`.
/// On pairs whose int8 columns are the f32 ones it must run through and report the exact
/// (f64/f64) scheme as deciding every pair like f32 with no unsafe pass.
#[test]
fn precision_study_reproduces_the_f32_bundle_it_studies() {
    let Some(py) = python_or_skip("precision study test") else {
        return;
    };
    let path = workspace().join("weights/cartpole-move.bin");
    let bytes = std::fs::read(&path).unwrap();
    let b = shield_core::Bundle::parse(&bytes).unwrap();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(7);
    let mut rows = Vec::new();
    for _ in 0..400 {
        use rand::Rng as _;
        let obs: Vec<f32> = (0..4)
            .map(|i| rng.random_range(-1.0..1.0) * [0.9, 2.0, 0.2, 2.0][i])
            .collect();
        let action = vec![rng.random_range(-1.0f32..1.0)];
        let z = b.z_beta(&obs, &action).unwrap();
        let d = b.filter(&obs, &action, shield_core::Mode::Eval).unwrap();
        rows.push(host_trainer::calibrate::HeldOutRow {
            obs,
            action,
            z_f32: z,
            z_int8: z,
            k_f32: d.k,
            k_int8: d.k,
            intervened_f32: d.intervened,
            intervened_int8: d.intervened,
        });
    }
    let csv = std::env::temp_dir().join(format!("precision-study-{}.csv", std::process::id()));
    std::fs::write(&csv, host_trainer::calibrate::held_out_csv(&rows)).unwrap();
    let out = Command::new(&py)
        .arg("tools/python/precision_study.py")
        .arg(&path)
        .arg(&csv)
        .current_dir(workspace())
        .output()
        .expect("run precision_study.py");
    let _ = std::fs::remove_file(&csv);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "precision_study.py failed:\n{stdout}{stderr}"
    );
    let exact: Vec<&str> = stdout
        .lines()
        .find(|l| l.trim_start().starts_with("f64/f64"))
        .unwrap_or_else(|| panic!("no f64/f64 row:\n{stdout}"))
        .split_whitespace()
        .collect();
    assert_eq!(exact[5..], ["100.00", "100.00", "0"], "{stdout}");
    let shipped: Vec<&str> = stdout
        .lines()
        .find(|l| l.contains("shipped int8"))
        .unwrap_or_else(|| panic!("no shipped row:\n{stdout}"))
        .split_whitespace()
        .collect();
    // Its |dz| columns compare the CSV's f32 values with the float64 model (≈ 1e-4 here).
    assert_eq!(shipped[6..], ["100.00", "100.00"], "{stdout}");
}

/// `n` seeded inputs for `h`'s bundle: observations `mean + std·u`, `u` in `[-2.5, 2.5)`, actions
/// uniform in the bounds, every tenth in Train mode.
fn random_inputs(
    h: &shield_core::Header,
    rng: &mut rand_chacha::ChaCha8Rng,
    n: usize,
) -> Vec<(Vec<f32>, Vec<f32>, shield_core::Mode)> {
    use rand::Rng as _;
    (0..n)
        .map(|i| {
            let obs: Vec<f32> = (0..usize::from(h.obs_dim))
                .map(|j| h.obs_mean[j] + h.obs_std[j] * rng.random_range(-2.5f32..2.5))
                .collect();
            let act: Vec<f32> = (0..usize::from(h.act_dim))
                .map(|j| rng.random_range(h.act_low[j]..h.act_high[j]))
                .collect();
            let mode = if i % 10 == 0 {
                shield_core::Mode::Train
            } else {
                shield_core::Mode::Eval
            };
            (obs, act, mode)
        })
        .collect()
}

/// `check_golden.py` reproduces, bit for bit, a golden file that shield-core computes for
/// `bytes` on `inputs` (written to temporary files tagged with `what` and `path`'s name);
/// returns its OK line.
#[track_caller]
fn python_replays_as_shield_core(
    py: &str,
    path: &std::path::Path,
    what: &str,
    bytes: &[u8],
    inputs: &[(Vec<f32>, Vec<f32>, shield_core::Mode)],
) -> String {
    let b = shield_core::Bundle::parse(bytes).unwrap();
    let dir = std::env::temp_dir();
    let tag = format!(
        "{what}-{}-{}",
        std::process::id(),
        path.file_stem().unwrap().to_string_lossy()
    );
    let (bp, gp) = (
        dir.join(format!("{tag}.bin")),
        dir.join(format!("{tag}.golden")),
    );
    std::fs::write(&bp, bytes).unwrap();
    std::fs::write(&gp, bundle_build::golden_file(1, &b, inputs).unwrap()).unwrap();
    let out = Command::new(py)
        .arg("tools/python/check_golden.py")
        .args([&bp, &gp])
        .current_dir(workspace())
        .output()
        .expect("run check_golden.py");
    let _ = (std::fs::remove_file(&bp), std::fs::remove_file(&gp));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success()
            && stdout.starts_with(&format!("check_golden: OK: {} records", inputs.len())),
        "{} ({what}): {stdout}{}",
        path.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    stdout.trim().to_string()
}

/// Word-aligned f32 weights (`bundle_build::with_aligned_f32_weights`: redundant varint bytes,
/// docs/bundle-v1.md section 2): the Python reader parses the padded bundles and evaluates them
/// bit for bit as shield-core does.
#[test]
fn python_reader_reads_bundles_with_aligned_f32_weights() {
    use rand::SeedableRng as _;
    let Some(py) = python_or_skip("python aligned-weights test") else {
        return;
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(37);
    for name in ["golden-v1-f32.bin", "cartpole-move.bin", "car-goal.bin"] {
        let path = workspace().join("weights").join(name);
        let bytes = bundle_build::with_aligned_f32_weights(&std::fs::read(&path).unwrap()).unwrap();
        let h = shield_core::Bundle::parse(&bytes).unwrap().header().clone();
        let inputs = random_inputs(&h, &mut rng, 100);
        let line = python_replays_as_shield_core(&py, &path, "aligned", &bytes, &inputs);
        say(&format!("python reader, aligned copy of {name}: {line}"));
    }
}

/// Format v3 (docs/bundle-v3.md): the Python reader evaluates bisection bundles bit for bit as
/// shield-core does (every decision, its `k`, certificate and count of candidates), on
/// bisection copies of golden and shipped bundles (int8 and f32, one with a fault policy), with
/// inputs on which bisection and the scan disagree among them.
#[test]
fn python_reader_evaluates_bisection_bundles_as_shield_core() {
    use rand::SeedableRng as _;
    use shield_core::{Bundle, LineSearchRule};
    let Some(py) = python_or_skip("python bisection test") else {
        return;
    };
    let weights = workspace().join("weights");
    let v2 = std::fs::read_dir(&weights)
        .unwrap()
        .filter_map(|e| Some(e.ok()?.path()))
        .filter(|p| p.extension().and_then(|x| x.to_str()) == Some("bin"))
        .find(|p| {
            Bundle::parse(&std::fs::read(p).unwrap())
                .unwrap()
                .format_version()
                == 2
        });
    let mut names: Vec<std::path::PathBuf> = [
        "golden-v1.bin",
        "golden-v1-f32.bin",
        "cartpole-move-int8.bin",
    ]
    .iter()
    .map(|n| weights.join(n))
    .collect();
    names.extend(v2);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(31);
    let mut differ = 0;
    for path in names {
        let scan_bytes = std::fs::read(&path).unwrap();
        let bytes = bundle_build::with_line_search(&scan_bytes, LineSearchRule::Bisection).unwrap();
        let (b, scan) = (
            Bundle::parse(&bytes).unwrap(),
            Bundle::parse(&scan_bytes).unwrap(),
        );
        let inputs = random_inputs(b.header(), &mut rng, 150);
        for (obs, act, mode) in &inputs {
            let (x, y) = (
                b.filter(obs, act, *mode).unwrap(),
                scan.filter(obs, act, *mode).unwrap(),
            );
            differ += usize::from(x.action != y.action || x.k != y.k);
        }
        let line = python_replays_as_shield_core(&py, &path, "bisection", &bytes, &inputs);
        say(&format!(
            "python reader, bisection copy of {}: {line}",
            path.display()
        ));
    }
    assert!(
        differ > 0,
        "no input on which bisection and the scan disagree"
    );
    // A rule byte this format does not define: the Python reader refuses it with shield-core's
    // error text.
    let scan_bytes = std::fs::read(weights.join("golden-v1.bin")).unwrap();
    let mut bad = bundle_build::with_line_search(&scan_bytes, LineSearchRule::Bisection).unwrap();
    let n = bad.len();
    bad[n - 5] = 2;
    let crc = shield_core::crc32(&bad[..n - 4]);
    bad[n - 4..].copy_from_slice(&crc.to_le_bytes());
    python_refuses_as_shield_core(&py, &bad, "LineSearchRule");
    say(&format!(
        "python reader: bisection differs from the scan on {differ} of the inputs"
    ));
}

/// Write `bytes` to a temporary file, run `fault_policy.py` on it, remove it.
fn python_policy_of(py: &str, bytes: &[u8], tag: &str) -> (bool, String) {
    let path = std::env::temp_dir().join(format!("{tag}-{}.bin", std::process::id()));
    std::fs::write(&path, bytes).unwrap();
    let out = python_policy(py, &path);
    let _ = std::fs::remove_file(&path);
    out
}

/// The answer `Predict` (docs/bundle-v2.md, section 2): the Python reader reads a policy with a
/// predictor (linear and with knots) bit for bit as shield-core does, and refuses a NaN
/// coefficient, a negative tolerance and a knot count of 1 with shield-core's error text.
#[test]
fn python_reader_reads_a_predictor_as_shield_core() {
    let Some(py) = python_or_skip("python predictor test") else {
        return;
    };
    for knots in [0u8, 5] {
        let len = shield_core::predictor_len(4, 1, knots);
        // The last 4 values are the tolerance (≥ 0).
        let coefficients = (0..len).map(|k| k as f32 * 0.37 - 1.5).collect();
        let mut bytes = cross_tests::cartpole_predict_bundle(6, knots, coefficients);
        let b = shield_core::Bundle::parse(&bytes).unwrap();
        let want = rust_policy(&b);
        let (ok, got) = python_policy_of(&py, &bytes, "predictor");
        assert!(ok, "{got}");
        let got: serde_json::Value = serde_json::from_str(&got).unwrap();
        assert_eq!(got, want, "knots {knots}");
        // Format v3 (a bisection copy): the predictor follows the policy there too, before the
        // rule byte, and both readers still read it.
        let v3 =
            bundle_build::with_line_search(&bytes, shield_core::LineSearchRule::Bisection).unwrap();
        let b3 = shield_core::Bundle::parse(&v3).unwrap();
        assert_eq!(b3.format_version(), 3);
        assert_eq!(
            b3.fault_policy().unwrap().predictor,
            b.fault_policy().unwrap().predictor
        );
        let (ok, got3) = python_policy_of(&py, &v3, "predictor-v3");
        assert!(ok, "{got3}");
        let got3: serde_json::Value = serde_json::from_str(&got3).unwrap();
        assert_eq!(got3, rust_policy(&b3), "v3, knots {knots}");
        assert_eq!(
            bundle_build::with_line_search(&v3, shield_core::LineSearchRule::Scan).unwrap(),
            bytes,
            "the scan gives the v2 bytes back"
        );
        // Corruptions, the CRC recomputed each time: a NaN coefficient 3, then 1 knot.
        let model = b.fault_policy().unwrap().predictor.unwrap().model;
        let at = model.as_ptr() as usize - bytes.as_ptr() as usize;
        drop(b);
        let recrc = |bytes: &mut Vec<u8>| {
            let n = bytes.len() - 4;
            let crc = shield_core::crc32(&bytes[..n]);
            bytes[n..].copy_from_slice(&crc.to_le_bytes());
        };
        let mut nan = bytes.clone();
        nan[at + 12..at + 16].copy_from_slice(&f32::NAN.to_le_bytes());
        recrc(&mut nan);
        let mut negative = bytes.clone();
        let tol = model.len() - 8; // the tolerance of component 2
        negative[at + tol..at + tol + 4].copy_from_slice(&(-1.0f32).to_le_bytes());
        recrc(&mut negative);
        // The knots byte sits just before the model's length varint (1 byte below 128, else 2).
        let varint = if model.len() < 128 { 1 } else { 2 };
        bytes[at - varint - 1] = 1;
        recrc(&mut bytes);
        let bad = [
            (nan, "PredictorNonFinite"),
            (negative, "PredictorTolerance"),
            (bytes, "PredictorKnots"),
        ];
        for (bad, variant) in bad {
            let err = shield_core::Bundle::parse(&bad).unwrap_err();
            let (ok, got) = python_policy_of(&py, &bad, "bad-predictor");
            assert!(!ok);
            assert!(
                got.ends_with(&format!("{variant}: {err}")),
                "{got} vs {err}"
            );
        }
    }
    say("python reader: predictors (linear, 5 knots) read as shield-core reads them");
}
