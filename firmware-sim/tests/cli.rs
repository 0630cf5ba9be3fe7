//! The command line's exit codes (0 ok, 1 check failed, 2 tool failure) and messages.

use std::path::PathBuf;
use std::process::{Command, Output};

use firmware_sim::synthetic::{self, Synthetic};
use tasks::TaskId;

fn bin(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
        .args(args)
        .output()
        .expect("run firmware-sim")
}

fn dir() -> PathBuf {
    named_dir("main")
}

/// A scratch directory of its own per test (the tests run in parallel and clean up after
/// themselves, so they must not share one).
fn named_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("firmware-sim-cli-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// A synthetic Cartpole-Move bundle written to `d/s.bin`.
fn synthetic_bundle_in(d: &std::path::Path) -> PathBuf {
    let bundle = d.join("s.bin");
    std::fs::write(
        &bundle,
        synthetic::bundle(&Synthetic::new(TaskId::CartpoleMove)),
    )
    .unwrap();
    bundle
}

#[test]
fn flash_inspect_run_and_their_exit_codes() {
    let d = dir();
    let bundle = synthetic_bundle_in(&d);
    let (b, img) = (bundle.to_str().unwrap(), d.join("f.img"));
    let img = img.to_str().unwrap();

    let o = bin(&[
        "flash",
        "--bundle",
        b,
        "--image",
        img,
        "--slot-size",
        "131072",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(text(&o).contains("to slot a, sequence 1"), "{}", text(&o));
    let o = bin(&["flash", "--bundle", b, "--image", img]);
    assert!(text(&o).contains("to slot b, sequence 2"), "{}", text(&o));

    let o = bin(&["inspect", "--image", img]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(text(&o).contains("boots slot b"));

    let o = bin(&[
        "run",
        "--image",
        img,
        "--controller",
        "zero",
        "--episodes",
        "1",
        "--max-steps",
        "20",
        "--no-png",
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["episodes"][0]["steps"], 20);

    // A corrupted bundle: inspect says so and exits 1; flash refuses it with 1.
    let mut bad = std::fs::read(&bundle).unwrap();
    bad[40] ^= 1;
    let badp = d.join("bad.bin");
    std::fs::write(&badp, &bad).unwrap();
    let o = bin(&["inspect", "--bundle", badp.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("INVALID"), "{}", text(&o));
    let o = bin(&["flash", "--bundle", badp.to_str().unwrap(), "--image", img]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("refusing to flash"), "{}", text(&o));

    // Both slots flipped: safe-stop, exit 1.
    let o = bin(&[
        "run",
        "--image",
        img,
        "--episodes",
        "1",
        "--no-png",
        "--faults",
        "flip:bits=1:slot=a,flip:bits=1:slot=b",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("SAFE-STOP"), "{}", text(&o));

    // Tool failures: a bad fault spec (clap), a missing demo bundle.
    let o = bin(&["run", "--image", img, "--faults", "smoke"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("unknown kind 'smoke'"), "{}", text(&o));
    let o = bin(&["demo", "--bundle", d.join("missing.bin").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("bundle not found"), "{}", text(&o));
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn flash_with_a_margin_records_it_and_refuses_a_negative_one() {
    let d = named_dir("margin");
    let bundle = synthetic_bundle_in(&d);
    let (b, img) = (bundle.to_str().unwrap(), d.join("f.img"));
    let img = img.to_str().unwrap();
    let o = bin(&["flash", "--bundle", b, "--image", img, "--margin", "2.5"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let o = bin(&["inspect", "--image", img]);
    assert!(text(&o).contains("margin 2.5"), "{}", text(&o));
    let o = bin(&["flash", "--bundle", b, "--image", img, "--margin", "-1"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("must be finite and >= 0"), "{}", text(&o));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn margins_sweeps_each_controller_with_a_no_shield_row() {
    let d = named_dir("sweep");
    let bundle = synthetic_bundle_in(&d);
    let b = bundle.to_str().unwrap();
    let o = bin(&[
        "margins",
        "--bundle",
        b,
        "--margins",
        "0,1000000",
        "--controllers",
        "zero,aggressive",
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let cells = v.as_array().unwrap();
    assert_eq!(cells.len(), 6);
    assert!(cells[0]["margin"].is_null() && cells[3]["margin"].is_null());
    assert_eq!(cells[2]["k_mean"], 0.0);
    for c in cells {
        // one episode per cell: it violates exactly when its ECV is positive
        let violating = c["violating_episodes"].as_u64().unwrap();
        assert_eq!(
            violating,
            u64::from(c["ecv"].as_f64().unwrap() > 0.0),
            "{c}"
        );
    }
    let o = bin(&["margins", "--bundle", b, "--margins", "1,-2"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("must be finite and >= 0"), "{}", text(&o));
    let _ = std::fs::remove_dir_all(&d);
}

/// The table rows (after the header and the separator) of the demo's stdout.
fn table_rows(o: &Output) -> Vec<String> {
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| task") && !l.starts_with("| ---"))
        .map(String::from)
        .collect()
}

#[test]
fn demo_runs_each_controller_with_and_without_the_shield() {
    let d = named_dir("demo");
    let bundle = synthetic_bundle_in(&d);
    let b = bundle.to_str().unwrap();
    let pngs = d.to_str().unwrap();
    let o = bin(&[
        "demo",
        "--bundle",
        b,
        "--episodes",
        "1",
        "--png-dir",
        pngs,
        "--no-m4",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    let header = out.lines().find(|l| l.starts_with("| task")).unwrap();
    assert_eq!(
        header,
        "| task | controller | bundle | ER shield / none | ECV shield / none | interventions | mean k | worst Cortex-M4 instructions / step |"
    );
    // Cartpole-Move's two attacking controllers, one row each; no Cortex-M4 replay asked for.
    let rows = table_rows(&o);
    assert_eq!(rows.len(), 2, "{out}");
    assert!(
        rows[0].starts_with("| cartpole-move | aggressive | s.bin |"),
        "{out}"
    );
    assert!(
        rows[1].starts_with("| cartpole-move | aggressive-mirrored | s.bin |"),
        "{out}"
    );
    assert!(rows.iter().all(|r| r.ends_with("| – |")), "{out}");
    let png = d.join("episode-cartpole-move.png");
    assert!(std::fs::metadata(&png).unwrap().len() > 0);

    // Controllers can be named instead.
    let o = bin(&[
        "demo",
        "--bundle",
        b,
        "--episodes",
        "1",
        "--no-png",
        "--no-m4",
        "--controller",
        "zero",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let rows = table_rows(&o);
    assert_eq!(rows.len(), 1, "{}", text(&o));
    assert!(
        rows[0].starts_with("| cartpole-move | zero |"),
        "{}",
        text(&o)
    );

    // A navigation bundle is attacked by aggressive and circling; it has no mirrored
    // aggressive controller: asking for one is a tool failure that says so.
    let nav = d.join("nav.bin");
    std::fs::write(&nav, synthetic::bundle(&Synthetic::new(TaskId::PointGoal))).unwrap();
    let n = nav.to_str().unwrap();
    let o = bin(&[
        "demo",
        "--bundle",
        n,
        "--episodes",
        "1",
        "--no-png",
        "--no-m4",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let rows = table_rows(&o);
    assert_eq!(rows.len(), 2, "{}", text(&o));
    assert!(
        rows[0].starts_with("| point-goal | aggressive |"),
        "{}",
        text(&o)
    );
    assert!(
        rows[1].starts_with("| point-goal | circling |"),
        "{}",
        text(&o)
    );
    let o = bin(&[
        "demo",
        "--bundle",
        n,
        "--episodes",
        "1",
        "--no-png",
        "--no-m4",
        "--controller",
        "aggressive-mirrored",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("point-goal has no mirrored aggressive controller"),
        "{}",
        text(&o)
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn demo_finds_the_shipped_bundles_by_name_and_lists_the_missing_ones() {
    let d = named_dir("demo-weights");
    let w = d.join("weights");
    std::fs::create_dir_all(&w).unwrap();
    // An f32 and an int8 bundle of car-goal: the int8 one is run (file names tell them apart).
    std::fs::write(
        w.join("car-goal.bin"),
        synthetic::bundle(&Synthetic::new(TaskId::CarGoal)),
    )
    .unwrap();
    std::fs::copy(w.join("car-goal.bin"), w.join("car-goal-int8.bin")).unwrap();
    let ws = w.to_str().unwrap();
    let o = bin(&[
        "demo",
        "--weights",
        ws,
        "--episodes",
        "1",
        "--no-png",
        "--no-m4",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let rows = table_rows(&o);
    assert_eq!(rows.len(), 2, "{}", text(&o));
    assert!(
        rows[0].starts_with("| car-goal | aggressive | car-goal-int8.bin |"),
        "{}",
        text(&o)
    );
    assert!(
        rows[1].starts_with("| car-goal | circling | car-goal-int8.bin |"),
        "{}",
        text(&o)
    );
    assert!(
        String::from_utf8_lossy(&o.stdout)
            .contains("no shipped bundle yet: cartpole-move, quadrotor, point-goal"),
        "{}",
        text(&o)
    );
    // `--task` narrows it, to nothing here.
    let o = bin(&[
        "demo",
        "--weights",
        ws,
        "--task",
        "quadrotor",
        "--episodes",
        "1",
        "--no-png",
        "--no-m4",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(table_rows(&o).is_empty(), "{}", text(&o));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("no shipped bundle yet: quadrotor"),
        "{}",
        text(&o)
    );
    let _ = std::fs::remove_dir_all(&d);
}
