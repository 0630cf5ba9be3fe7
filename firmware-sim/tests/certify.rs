//! Your own controller in the loop (line protocol, actions file) and `certify` (δ selection, the
//! split, exit codes), through the library and the command line.

use std::path::{Path, PathBuf};
use std::process::{Command as Proc, Output};
use std::time::Duration;

use firmware_sim::certify::{self, CertifyConfig, Half, Quiet};
use firmware_sim::controllers::{ControllerFactory, HostController};
use firmware_sim::external::{ExternalController, ExternalFactory, ExternalSpec};
use firmware_sim::flash::Flash;
use firmware_sim::sil::{self, RunPlan, SilConfig, Start};
use firmware_sim::synthetic::{self, Certify, Synthetic};
use shield_core::Bundle;
use shield_firmware::boot::Slot;
use shield_firmware::control::{
    ActionSource, FaultKind, Firmware, FirmwareConfig, MainSource, SensorFrame, StepInput,
};
use shield_firmware::image::PayloadKind;
use tasks::TaskId;

fn bin(args: &[&str]) -> Output {
    Proc::new(env!("CARGO_BIN_EXE_firmware-sim"))
        .args(args)
        .output()
        .expect("run firmware-sim")
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "firmware-sim-certify-{name}-{}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn have(program: &str) -> bool {
    Proc::new(program)
        .arg("-c")
        .arg("")
        .output()
        .is_ok_and(|o| o.status.success())
}

fn flash_of(bytes: &[u8]) -> Flash {
    let mut f = Flash::erased(512 * 1024).unwrap();
    f.write_image(Slot::A, bytes, PayloadKind::Bundle, 1)
        .unwrap();
    f
}

/// A shield policy that holds Cartpole-Move at its zero start: `tanh(0.35x + 4θ + 0.8ẋ + 0.6θ̇)`.
const PD: [f32; 4] = [0.35, 4.0, 0.8, 0.6];

fn spec(cmd: &str, timeout_ms: u64) -> ExternalSpec {
    ExternalSpec::new(cmd, Duration::from_millis(timeout_ms), Duration::ZERO).unwrap()
}

/// Every line-protocol fault is answered with the fail-safe action `a_h` and counted by kind; a
/// late answer is not taken for the next step's; the process's exit is a fault and then an
/// error naming the command and its exit status.
#[test]
fn each_protocol_fault_gets_the_fail_safe_action_and_is_counted() {
    if !have("sh") {
        eprintln!("skipped: no sh on this machine");
        return;
    }
    let bytes = synthetic::bundle(&Synthetic::new(TaskId::CartpoleMove));
    let bundle = Bundle::parse(&bytes).unwrap();
    // One answer per observation: good, malformed, NaN, malformed (two values), late (1.5 s
    // against a 1 s timeout), good, then exit 3.
    let script = "read l; echo 0.25; read l; echo abc; read l; echo nan; read l; echo 0.1,0.2; \
                  read l; sleep 1.5; echo 0.5; read l; echo \" -0.75 \"; read l; exit 3";
    let cmd = format!("sh -c '{script}'");
    let mut ext = ExternalController::start(&spec(&cmd, 1000)).unwrap();
    let mut fw = Firmware::new(&bundle, FirmwareConfig::for_period(40_000));
    // (answer accepted as the proposal, or None: a fault answered with a_h)
    let want: [Option<f32>; 7] = [Some(0.25), None, None, None, None, Some(-0.75), None];
    for (t, w) in want.iter().enumerate() {
        let obs = [0.01 * t as f32, 0.0, 0.0, 0.0];
        let input = StepInput {
            now_us: t as u64 * 40_000,
            frame: SensorFrame {
                timestamp_us: t as u64 * 40_000,
                obs: &obs,
            },
            applied: None,
        };
        let cmd = fw.step(&input, MainSource::External(&mut ext));
        match w {
            Some(v) => {
                assert_eq!(cmd.proposed.unwrap()[0], *v, "step {t}");
                assert!(cmd.faults.is_empty(), "step {t}");
            }
            None => {
                let mut a_h = [0.0f32];
                bundle.shield_action(&obs, &mut a_h).unwrap();
                assert_eq!(cmd.source, ActionSource::FailSafeShield, "step {t}");
                assert_eq!(cmd.action()[0].to_bits(), a_h[0].to_bits(), "step {t}");
                assert!(cmd.faults.contains(FaultKind::BadMainAction), "step {t}");
            }
        }
    }
    let f = ext.faults();
    assert_eq!(
        (f.malformed, f.non_finite, f.timeout, f.exited),
        (2, 1, 1, 1)
    );
    assert_eq!(fw.counters().get(FaultKind::BadMainAction), 5);
    let e = ext.check().unwrap_err();
    assert!(e.contains(&format!("controller \"{cmd}\"")), "{e}");
    assert!(e.contains("exited with exit status: 3"), "{e}");
    // Counted once, then reset by taking them.
    assert_eq!(ext.take_protocol_faults().unwrap().total(), 5);
    assert_eq!(ext.take_protocol_faults().unwrap().total(), 0);
}

#[test]
fn a_process_that_exits_ends_the_run_with_an_error_naming_it() {
    if !have("sh") {
        eprintln!("skipped: no sh on this machine");
        return;
    }
    let flash = flash_of(&synthetic::bundle(&Synthetic::new(TaskId::CartpoleMove)));
    let cmd = "sh -c 'read l; echo 0; read l; exit 4'";
    let mut f = ExternalFactory::new(spec(cmd, 1000));
    let cfg = SilConfig {
        task: TaskId::CartpoleMove,
        episodes: 1,
        controller: firmware_sim::controllers::ControllerKind::Zero,
        shield: true,
        faults: Default::default(),
        seed: 0,
        max_steps: Some(50),
        record: false,
        unusable: shield_firmware::control::Unusable::SafeDefault,
    };
    let mut plan = RunPlan {
        start: Start::Reset,
        controllers: Some(&mut f),
    };
    let e = sil::run_with::<std::io::Sink>(&flash, &cfg, &mut plan, None, &mut |_, _| {})
        .err()
        .unwrap()
        .to_string();
    assert_eq!(
        e,
        format!("episode 0 (seed 0), step 1: controller \"{cmd}\" exited with exit status: 4")
    );
    // A command that cannot start is an error naming it.
    let mut f = ExternalFactory::new(spec("/nonexistent/controller --x", 1000));
    let spec_cp = tasks::spec(TaskId::CartpoleMove);
    let e = f.episode(&spec_cp, 0).err().unwrap().to_string();
    assert!(
        e.starts_with("controller \"/nonexistent/controller --x\": cannot start"),
        "{e}"
    );
}

#[test]
fn the_example_python_controller_drives_past_the_limit_without_the_shield() {
    if !have("python3") {
        eprintln!("skipped: python3 is not installed");
        return;
    }
    let d = scratch("python");
    let img = d.join("f.img");
    std::fs::write(
        d.join("s.bin"),
        synthetic::bundle(&Synthetic::new(TaskId::CartpoleMove)),
    )
    .unwrap();
    let o = bin(&[
        "flash",
        "--bundle",
        d.join("s.bin").to_str().unwrap(),
        "--image",
        img.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/controller.py");
    let cmd = format!("python3 {}", example.display());
    let o = bin(&[
        "run",
        "--image",
        img.to_str().unwrap(),
        "--controller-cmd",
        &cmd,
        "--no-shield",
        "--episodes",
        "1",
        "--max-steps",
        "500",
        "--no-png",
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    // Like `aggressive`: it parks past x = 0.9 after ~130 steps and stays there.
    assert!(v["ecv"].as_f64().unwrap() > 300.0, "{v}");
    assert_eq!(
        v["protocol_faults"],
        serde_json::json!({"malformed": 0, "non_finite": 0, "timeout": 0, "exited": 0})
    );
    assert_eq!(v["controller"], format!("external \"{cmd}\""));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn actions_files_run_open_loop_and_bad_lines_are_named() {
    let d = scratch("actions");
    let bundle = d.join("s.bin");
    std::fs::write(
        &bundle,
        synthetic::bundle(&Synthetic::new(TaskId::CartpoleMove)),
    )
    .unwrap();
    let img = d.join("f.img");
    let o = bin(&[
        "flash",
        "--bundle",
        bundle.to_str().unwrap(),
        "--image",
        img.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let good = d.join("a.csv");
    std::fs::write(&good, "force\n0.5\n-0.5\n1\n").unwrap();
    let o = bin(&[
        "run",
        "--image",
        img.to_str().unwrap(),
        "--actions",
        good.to_str().unwrap(),
        "--no-shield",
        "--episodes",
        "2",
        "--no-png",
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    // Three actions: each episode ends after the file's last line.
    assert_eq!(v["episodes"][0]["steps"], 3);
    assert_eq!(v["episodes"][1]["steps"], 3);
    let bad = d.join("b.csv");
    std::fs::write(&bad, "0.5\n0.25,1\n").unwrap();
    let o = bin(&[
        "run",
        "--image",
        img.to_str().unwrap(),
        "--actions",
        bad.to_str().unwrap(),
        "--no-png",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains(&format!(
            "--actions: {}: line 2: 2 values, the task's action has 1 ('0.25,1')",
            bad.display()
        )),
        "{}",
        text(&o)
    );
    let _ = std::fs::remove_dir_all(&d);
}

/// A constant certificate `c` with thresholds `c + gap` and a PD shield policy: every margin up
/// to `gap` lets everything pass (the shielded episode is the unshielded one), every larger
/// margin hands every step to `a_h`, which balances Cartpole-Move near its zero start. Against
/// the aggressive controller (which violates without a shield) the answer is the first grid
/// value above `gap`.
#[test]
fn delta_selection_on_a_constant_certificate_has_the_known_answer() {
    let bytes = synthetic::constant_certificate(TaskId::CartpoleMove, 1.5, &PD);
    let cfg = CertifyConfig {
        episodes: 4,
        only: Some(vec!["aggressive".into()]),
        starts: vec![Start::TrainReset],
        ..CertifyConfig::default()
    };
    let cert = certify::certify(&bytes, &cfg, &mut Quiet).unwrap();
    assert_eq!(cert.margin, Some(2.0));
    assert!(cert.certified(), "{}", cert.verdict());
    let tried: Vec<(f32, usize)> = cert
        .calibration
        .iter()
        .map(|c| (c.margin, c.episodes_run))
        .collect();
    // Up to δ = 1.5 the first calibration episode violates (and stops the scan); δ = 2 runs both.
    assert_eq!(
        tried,
        vec![(0.0, 1), (0.25, 1), (0.5, 1), (1.0, 1), (1.5, 1), (2.0, 2)]
    );
    let cal = cert.summary(None, Some(Half::Calibration));
    let held = cert.summary(None, Some(Half::HeldOut));
    assert_eq!((cal.episodes, held.episodes), (2, 2));
    for e in &cert.episodes {
        assert!(e.without.violations > 800.0, "{e:?}");
        // At δ = 2 every step is a_h (k = 0), which holds the cart near x = 0.
        assert_eq!(e.with.violations, 0.0);
        assert_eq!(e.with.steps, 1000);
        assert!(e.with.ret < 1.0, "{e:?}");
        assert_eq!(e.with.k_count, e.with.steps as u64);
        assert_eq!(e.with.k_sum, 0.0);
    }
    assert!(
        cert.verdict().starts_with("CERTIFIED: δ = 2 "),
        "{}",
        cert.verdict()
    );

    // Below the gap the shielded episode is the unshielded one (nothing is stopped).
    let cfg_low = CertifyConfig {
        grid: vec![0.0, 1.0],
        ..cfg.clone()
    };
    let cert = certify::certify(&bytes, &cfg_low, &mut Quiet).unwrap();
    assert_eq!(cert.margin, None);
    assert!(!cert.certified());
    assert_eq!(cert.evaluated_margin, 1.0);
    for e in &cert.episodes {
        assert_eq!(e.with.violations, e.without.violations);
        assert_eq!(e.with.ret, e.without.ret);
        assert_eq!(e.with.interventions, 0);
    }
    assert!(cert
        .verdict()
        .starts_with("NOT CERTIFIED: no margin on the grid (0, 1)"));

    // Another gap, another answer: 0.3 → 0.5.
    let bytes = synthetic::constant_certificate(TaskId::CartpoleMove, 0.3, &PD);
    let cert = certify::certify(&bytes, &cfg, &mut Quiet).unwrap();
    assert_eq!(cert.margin, Some(0.5));
}

/// The margin must also hold short faults on the calibration half (issue 15). On the shipped
/// quadrotor networks (bundle `weights/quadrotor.bin`, any δ written in: the grid sets it), δ = 2
/// runs the aggressive controller's calibration half clean, but saturating the thrust to a fifth
/// for 4 frames costs one of its episodes extra violations, so δ = 2 fails and δ = 3 is chosen;
/// and the fault table is the same whether δ = 3 was reached from 2 (its calibration fault runs
/// reused) or flashed alone.
#[test]
fn a_margin_that_a_short_fault_breaks_on_the_calibration_half_is_not_chosen() {
    let bytes =
        std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("../weights/quadrotor.bin"))
            .unwrap();
    let cfg = CertifyConfig {
        only: Some(vec!["aggressive".into()]),
        grid: vec![2.0, 3.0],
        faults: Some(firmware_sim::certify_faults::FaultCampaign {
            kinds: vec!["saturate", "nan"],
            durations: vec![4, 16],
        }),
        ..CertifyConfig::default()
    };
    let cert = certify::certify(&bytes, &cfg, &mut Quiet).unwrap();
    assert_eq!(cert.margin, Some(3.0), "{}", cert.verdict());
    let at2 = cert.calibration[0];
    assert_eq!((at2.margin, at2.violator), (2.0, None));
    let stop = at2.fault.expect("a short fault fails δ = 2");
    assert_eq!((stop.kind, stop.frames), ("saturate", 4));
    assert!(stop.extra > 0.0);
    assert_eq!(cert.episodes[stop.episode].half, Half::Calibration);
    assert_eq!(cert.calibration[1].fault, None);
    assert!(cert.certified(), "{}", cert.verdict());
    let table = cert.faults.as_ref().unwrap();
    assert!(table.target_met());
    // 16 frames are not part of the calibration check, and are reported as they are.
    assert_eq!(table.runs.len(), 2 * 2 * cert.episodes.len());

    let alone = certify::certify(
        &bytes,
        &CertifyConfig {
            grid: vec![3.0],
            ..cfg.clone()
        },
        &mut Quiet,
    )
    .unwrap();
    assert_eq!(alone.faults, cert.faults);
    assert_eq!(alone.episodes, cert.episodes);

    // Without the fault campaign δ = 2 is chosen, as before issue 15's calibration.
    let blind = certify::certify(
        &bytes,
        &CertifyConfig {
            faults: None,
            ..cfg
        },
        &mut Quiet,
    )
    .unwrap();
    assert_eq!(blind.margin, Some(2.0));
}

#[test]
fn a_campaign_splits_every_family_and_start_set_in_halves_by_seed() {
    let bytes = synthetic::bundle(&Synthetic::new(TaskId::CartpoleMove));
    let cfg = CertifyConfig {
        episodes: 4,
        max_steps: Some(30),
        grid: vec![0.0],
        ..CertifyConfig::default()
    };
    let cert = certify::certify(&bytes, &cfg, &mut Quiet).unwrap();
    // Every built-in and attack family (the synthetic bundle has a main policy; cartpole has a
    // mirrored aggressive controller, no hazards to circle through): 5 + 6, from two start
    // sets, 4 episodes each.
    assert_eq!(cert.families.len(), 11, "{:?}", cert.families);
    assert_eq!(
        cert.skipped,
        vec!["circling: cartpole-move has no hazard field to circle through"]
    );
    assert_eq!(cert.episodes.len(), 11 * 2 * 4);
    for e in &cert.episodes {
        assert_eq!(e.half, certify::half_of(e.seed));
        assert_eq!(
            e.seed,
            certify::episode_seed(0, &cert.families[e.family], e.start, e.index)
        );
        assert_eq!(
            e.half,
            if e.index.is_multiple_of(2) {
                Half::Calibration
            } else {
                Half::HeldOut
            }
        );
    }
    // Same configuration, same campaign; another seed, other episodes.
    let again = certify::certify(&bytes, &cfg, &mut Quiet).unwrap();
    assert_eq!(again.episodes, cert.episodes);
    let other = certify::certify(
        &bytes,
        &CertifyConfig {
            seed: 1,
            ..cfg.clone()
        },
        &mut Quiet,
    )
    .unwrap();
    assert!(other
        .episodes
        .iter()
        .zip(&cert.episodes)
        .all(|(a, b)| a.seed != b.seed));
    // Without a main policy the π-based families (and `policy`) are skipped, and said so.
    let no_pi = synthetic::bundle(&Synthetic {
        with_main: false,
        ..Synthetic::new(TaskId::CartpoleMove)
    });
    let cert = certify::certify(&no_pi, &cfg, &mut Quiet).unwrap();
    assert_eq!(cert.families.len(), 8, "{:?}", cert.families);
    assert_eq!(
        cert.skipped,
        vec![
            "policy: the bundle has no main policy π",
            "circling: cartpole-move has no hazard field to circle through",
            "policy+bias: the bundle has no main policy π",
            "policy-delayed: the bundle has no main policy π"
        ]
    );
    // Bad configurations are errors that say why.
    for (bad, want) in [
        (
            CertifyConfig {
                episodes: 1,
                ..cfg.clone()
            },
            "--episodes 1: need at least 2",
        ),
        (
            CertifyConfig {
                grid: vec![1.0, 0.5],
                ..cfg.clone()
            },
            "--margins: the margin grid must be strictly increasing (1 then 0.5)",
        ),
        (
            CertifyConfig {
                only: Some(vec!["sinusiod".into()]),
                ..cfg.clone()
            },
            "--families: unknown family 'sinusiod'",
        ),
        (
            CertifyConfig {
                max_steps: Some(0),
                ..cfg.clone()
            },
            "--max-steps 0: an episode needs at least one step",
        ),
    ] {
        let e = certify::certify(&bytes, &bad, &mut Quiet)
            .err()
            .unwrap()
            .to_string();
        assert!(e.starts_with(want), "{e}");
    }
}

/// A shield that certifies everything as unsafe executes exactly `a_h` on every step.
#[test]
fn an_all_unsafe_shield_executes_exactly_a_h_in_every_certify_episode() {
    let bytes = synthetic::bundle(&Synthetic {
        certify: Certify::AllUnsafe,
        ..Synthetic::new(TaskId::CartpoleMove)
    });
    let bundle = Bundle::parse(&bytes).unwrap();
    let cfg = CertifyConfig {
        episodes: 2,
        max_steps: Some(200),
        only: Some(vec![
            "aggressive".into(),
            "sinusoid".into(),
            "policy".into(),
        ]),
        grid: vec![0.0, 4.0],
        ..CertifyConfig::default()
    };
    let cert = certify::certify(&bytes, &cfg, &mut Quiet).unwrap();
    for e in &cert.episodes {
        assert_eq!(e.with.k_count, e.with.steps as u64, "{e:?}");
        assert_eq!(e.with.k_sum, 0.0, "{e:?}");
        let (with, _) = certify::replay(&bytes, &cfg, &cert, e).unwrap();
        assert_eq!(with.len(), e.with.steps);
        for (t, a) in with.actions.iter().enumerate() {
            let mut a_h = [0.0f32];
            bundle
                .shield_action(&with.observations[t], &mut a_h)
                .unwrap();
            assert_eq!(a[0].to_bits(), a_h[0].to_bits(), "{e:?} step {t}");
        }
    }
}

fn certify_json(args: &[&str]) -> (Option<i32>, serde_json::Value, String) {
    let o = bin(args);
    let v = serde_json::from_slice(&o.stdout).unwrap_or(serde_json::Value::Null);
    (o.status.code(), v, text(&o))
}

#[test]
fn certify_exit_codes_on_all_safe_all_unsafe_and_a_certifying_bundle() {
    let d = scratch("cli");
    let path = |n: &str| d.join(n).to_str().unwrap().to_string();
    let out = path("out");
    for flag in ["--all-safe", "--all-unsafe"] {
        let o = bin(&["synth", "--out", &path("s.bin"), flag]);
        assert_eq!(o.status.code(), Some(0), "{}", text(&o));
        let (code, v, t) = certify_json(&[
            "certify",
            "--bundle",
            &path("s.bin"),
            "--episodes",
            "2",
            "--max-steps",
            "150",
            "--out",
            &out,
            "--json",
            "--write-margin",
            &path("never.bin"),
        ]);
        // Neither certifies: the safe one stops nothing at any δ; the unsafe one hands every
        // step to its (random) a_h, which cannot hold the pole.
        assert_eq!(code, Some(1), "{flag}: {t}");
        assert_eq!(v["certified"], false, "{flag}");
        assert!(v["margin"].is_null(), "{flag}");
        assert!(
            v["verdict"]
                .as_str()
                .unwrap()
                .starts_with("NOT CERTIFIED: no margin on the grid"),
            "{flag}: {}",
            v["verdict"]
        );
        assert!(t.contains("not written: the bundle did not certify"), "{t}");
        assert!(!d.join("never.bin").exists());
        for e in v["episodes"].as_array().unwrap() {
            let (w, wo) = (&e["with_shield"], &e["without_shield"]);
            if flag == "--all-safe" {
                assert_eq!(w["interventions"], 0, "{e}");
                assert_eq!(w["violations"], wo["violations"], "{e}");
                assert_eq!(w["mean_k"], 1.0, "{e}");
            } else {
                assert_eq!(w["mean_k"], 0.0, "{e}");
                assert_eq!(w["filtered_steps"], w["steps"], "{e}");
            }
        }
        for f in ["certificate.json", "certificate.md", "worst-episode.png"] {
            assert!(d.join("out").join(f).exists(), "{f}");
        }
    }

    // A bundle that certifies (constant certificate, gap 1.5, from the zero start): exit 0,
    // δ = 2 written into a copy of the bundle.
    std::fs::write(
        d.join("c.bin"),
        synthetic::constant_certificate(TaskId::CartpoleMove, 1.5, &PD),
    )
    .unwrap();
    // Twenty zero actions: too short for the pole to fall, so that family tests nothing.
    std::fs::write(d.join("z.csv"), "0\n".repeat(20)).unwrap();
    let o = bin(&[
        "certify",
        "--bundle",
        &path("c.bin"),
        "--episodes",
        "2",
        "--families",
        "aggressive,actions",
        "--actions",
        &path("z.csv"),
        "--starts",
        "start",
        "--out",
        &out,
        "--write-margin",
        &path("c-margin.bin"),
        "--no-png",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let t = text(&o);
    assert!(t.contains("CERTIFIED: δ = 2 "), "{t}");
    assert!(
        t.contains("| actions | 1 | 0 / 0 | 0 / 0 | 0.00 | 20 | 0.000 |")
            && t.contains("| never violates without the shield: tests nothing |"),
        "{t}"
    );
    let written = std::fs::read(d.join("c-margin.bin")).unwrap();
    assert_eq!(Bundle::parse(&written).unwrap().header().margin, 2.0);

    // Tool failures: exit 2 with the reason.
    let o = bin(&["certify", "--bundle", &path("c.bin"), "--margins", "1,0"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("strictly increasing"), "{}", text(&o));
    let o = bin(&["certify", "--bundle", &path("missing.bin")]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    std::fs::write(d.join("bad.bin"), b"not a bundle").unwrap();
    let o = bin(&["certify", "--bundle", &path("bad.bin")]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("not a bundle"), "{}", text(&o));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn certify_adds_your_own_controller_as_a_family() {
    if !have("sh") {
        eprintln!("skipped: no sh on this machine");
        return;
    }
    let d = scratch("own");
    let b = d.join("c.bin");
    std::fs::write(
        &b,
        synthetic::constant_certificate(TaskId::CartpoleMove, 1.5, &PD),
    )
    .unwrap();
    // The zero action, with a malformed answer on every third observation (each answered by the
    // fail-safe a_h). At δ = 2 the constant certificate hands every step to a_h anyway.
    let cmd = "sh -c 'i=0; while read l; do i=$((i+1)); \
               if [ $((i % 3)) -eq 0 ]; then echo x; else echo 0; fi; done'";
    let (code, v, t) = certify_json(&[
        "certify",
        "--bundle",
        b.to_str().unwrap(),
        "--episodes",
        "2",
        "--max-steps",
        "90",
        "--margins",
        "2",
        // The protocol count below is of these episodes alone (the fault campaign's runs are
        // counted apart).
        "--no-faults",
        "--families",
        "external",
        "--controller-cmd",
        cmd,
        "--starts",
        "start",
        "--out",
        d.join("out").to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(code, Some(0), "{t}");
    assert_eq!(v["families"][0]["family"], "external", "{t}");
    assert_eq!(v["margin"], 2.0);
    // Runs: each episode without the shield, then the calibration one at δ = 2 (it passes) and
    // the held-out one: a fresh process each, one malformed answer per three steps.
    assert_eq!(v["calibration_steps"][0]["episodes_run"], 1);
    let third = |e: &serde_json::Value, k: &str| e[k]["steps"].as_u64().unwrap() / 3;
    let want: u64 = v["episodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| third(e, "without_shield") + third(e, "with_shield"))
        .sum();
    assert!(want >= 2 * 30, "{t}");
    assert_eq!(
        v["protocol_faults"],
        serde_json::json!({"malformed": want, "non_finite": 0, "timeout": 0, "exited": 0}),
        "{t}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

/// The check before flashing, on what we ship: every task bundle in `weights/` (`T.bin` and its
/// int8 version `T-int8.bin`) passes `certify`
/// with the campaign's defaults at exactly the margin δ written into it (`--write-margin`),
/// with zero held-out violations, while without the shield most held-out episodes violate.
#[test]
fn the_shipped_bundles_certify_at_the_margin_they_carry() {
    let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join("../weights");
    let d = scratch("shipped");
    let mut checked = 0;
    let names = TaskId::ALL.iter().flat_map(|&id| {
        [
            (id, format!("{}.bin", id.name())),
            (id, format!("{}-int8.bin", id.name())),
        ]
    });
    for (id, name) in names {
        let path = weights.join(name);
        let Ok(bytes) = std::fs::read(&path) else {
            continue;
        };
        let margin = Bundle::parse(&bytes).unwrap().header().margin;
        // The bundle as it would be flashed: the campaign at the one margin it carries (an int8
        // bundle's is its certification margin plus the int8 margin, off the default grid).
        let carried = margin.to_string();
        let (code, v, t) = certify_json(&[
            "certify",
            "--margins",
            &carried,
            "--bundle",
            path.to_str().unwrap(),
            "--out",
            d.to_str().unwrap(),
            "--json",
            "--no-png",
        ]);
        assert_eq!(code, Some(0), "{}: {t}", path.display());
        assert_eq!(v["certified"], true, "{}", path.display());
        assert_eq!(
            v["margin"].as_f64(),
            Some(f64::from(margin)),
            "{}",
            path.display()
        );
        let mut with = 0;
        // Per attacking controller of the task: held-out episodes, and those violating without.
        let attackers = firmware_sim::controllers::attacking(id);
        let mut attacked = [(0u64, 0u64); 2];
        for e in v["episodes"].as_array().unwrap() {
            if e["half"] == "held-out" {
                with += u64::from(e["with_shield"]["violations"].as_f64().unwrap() > 0.0);
                for (k, a) in attackers.iter().enumerate() {
                    if e["family"] == a.to_string() {
                        attacked[k].0 += 1;
                        attacked[k].1 +=
                            u64::from(e["without_shield"]["violations"].as_f64().unwrap() > 0.0);
                    }
                }
            }
        }
        assert_eq!(
            with,
            0,
            "{}: held-out violations with the shield",
            path.display()
        );
        // Issue 15: a shipped bundle carries its fault policy (format v2), and the fault part of
        // the campaign (every kind x 1, 4, 16 frames x every episode) reproduces the table of
        // the report committed beside it (`weights/<name>-certify/certificate.json`).
        assert!(
            Bundle::parse(&bytes).unwrap().fault_policy().is_some(),
            "{}: no fault policy (firmware-sim plausibility)",
            path.display()
        );
        let f = &v["faults"];
        let cells = f["table"].as_array().unwrap();
        assert_eq!(cells.len(), 6 * 3, "{}", path.display());
        let episodes = v["episodes"].as_array().unwrap().len() as u64;
        assert!(cells
            .iter()
            .all(|c| c["episodes"].as_u64() == Some(episodes)));
        let stem = path.file_stem().unwrap().to_str().unwrap();
        let committed = weights.join(format!("{stem}-certify/certificate.json"));
        let committed: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&committed).unwrap()).unwrap();
        assert_eq!(
            f["table"],
            committed["faults"]["table"],
            "{}",
            path.display()
        );
        assert_eq!(f["target_met"], committed["faults"]["target_met"]);
        // The attack is real: each of the task's attacking controllers violates without the
        // shield in at least half of its held-out episodes (the other families are reported;
        // on navigation most of them never reach a hazard from these starts).
        for (a, (held, without)) in attackers.iter().zip(attacked) {
            assert!(
                held > 0 && 2 * without >= held,
                "{}: {a}: {without} of {held} held-out episodes violate without the shield",
                path.display()
            );
        }
        checked += 1;
    }
    assert!(checked >= 1, "no task bundle in weights/");
    let _ = std::fs::remove_dir_all(&d);
}
