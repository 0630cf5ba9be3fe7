//! Issue 5, test 6: each fault kind gets the fail-safe action, never a panic (written the way
//! embassy's watchdog example fails on purpose: cause the fault, expect the specific response).

use firmware_sim::synthetic::{self, Synthetic};
use shield_core::{Bundle, MAX_ACT};
use shield_firmware::control::{
    ActionSource, Controller, FaultKind, Firmware, FirmwareConfig, MainSource, SensorFrame,
    StepInput, Unusable,
};
use tasks::TaskId;

const PERIOD: u64 = 40_000;

fn bundle_bytes() -> Vec<u8> {
    synthetic::bundle(&Synthetic::new(TaskId::CartpoleMove))
}

fn config() -> FirmwareConfig {
    let mut c = FirmwareConfig::for_period(PERIOD);
    c.safe_default = [0.25; MAX_ACT];
    c
}

/// A controller that proposes a fixed action.
struct Fixed(f32);

impl Controller for Fixed {
    fn act(&mut self, _obs: &[f32], out: &mut [f32]) {
        out.fill(self.0);
    }
}

fn step(
    fw: &mut Firmware<'_, '_>,
    t: u64,
    frame_t: u64,
    obs: &[f32],
    applied: Option<&[f32]>,
    a: f32,
) -> shield_firmware::control::Command {
    let mut c = Fixed(a);
    cross_tests::fw_step(
        fw,
        t * PERIOD,
        frame_t * PERIOD,
        obs,
        applied,
        MainSource::External(&mut c),
    )
}

const OBS: [f32; 4] = [0.1, -0.02, 0.3, 0.05];

#[track_caller]
fn assert_safe_default(cmd: &shield_firmware::control::Command, kind: FaultKind) {
    assert_eq!(cmd.source, ActionSource::FailSafeDefault);
    assert_eq!(cmd.action(), &[0.25]);
    assert!(cmd.faults.contains(kind), "{:?} lacks {kind}", cmd.faults);
}

#[track_caller]
fn assert_shield_action(
    bundle: &Bundle<'_>,
    cmd: &shield_firmware::control::Command,
    obs: &[f32],
    kind: FaultKind,
) {
    let mut a_h = [0.0f32; 1];
    bundle.shield_action(obs, &mut a_h).unwrap();
    assert_eq!(cmd.source, ActionSource::FailSafeShield);
    assert_eq!(cmd.action()[0].to_bits(), a_h[0].to_bits());
    assert!(cmd.faults.contains(kind), "{:?} lacks {kind}", cmd.faults);
}

#[test]
fn nan_and_inf_observations_get_the_safe_default() {
    let bytes = bundle_bytes();
    let bundle = Bundle::parse(&bytes).unwrap();
    let mut fw = Firmware::new(&bundle, config());
    assert!(step(&mut fw, 0, 0, &OBS, None, 0.1).faults.is_empty());
    let mut bad = OBS;
    bad[2] = f32::NAN;
    assert_safe_default(&step(&mut fw, 1, 1, &bad, None, 0.1), FaultKind::NonFinite);
    bad[2] = f32::NEG_INFINITY;
    assert_safe_default(&step(&mut fw, 2, 2, &bad, None, 0.1), FaultKind::NonFinite);
    assert_safe_default(
        &step(&mut fw, 3, 3, &OBS[..3], None, 0.1),
        FaultKind::WrongLength,
    );
    assert_eq!(fw.counters().get(FaultKind::NonFinite), 2);
    assert_eq!(fw.counters().get(FaultKind::WrongLength), 1);
    assert_eq!(fw.counters().total(), 3);
}

#[test]
fn unusable_observation_can_use_the_shield_on_the_last_good_one() {
    let bytes = bundle_bytes();
    let bundle = Bundle::parse(&bytes).unwrap();
    let mut cfg = config();
    cfg.unusable = Unusable::ShieldOnLastGood;
    let mut fw = Firmware::new(&bundle, cfg);
    // No good observation yet: the safe default.
    assert_safe_default(
        &step(&mut fw, 0, 0, &[f32::NAN; 4], None, 0.1),
        FaultKind::NonFinite,
    );
    step(&mut fw, 1, 1, &OBS, None, 0.1);
    assert_shield_action(
        &bundle,
        &step(&mut fw, 2, 2, &[f32::INFINITY; 4], None, 0.1),
        &OBS,
        FaultKind::NonFinite,
    );
}

#[test]
fn dropout_is_tolerated_up_to_the_timeout_then_stale() {
    let bytes = bundle_bytes();
    let bundle = Bundle::parse(&bytes).unwrap();
    let mut fw = Firmware::new(&bundle, config());
    step(&mut fw, 0, 0, &OBS, None, 0.1);
    // The frame from t = 0 again: 1 and 2 periods old are within 2.5 periods.
    assert!(step(&mut fw, 1, 0, &OBS, None, 0.1).faults.is_empty());
    assert!(step(&mut fw, 2, 0, &OBS, None, 0.1).faults.is_empty());
    assert_safe_default(&step(&mut fw, 3, 0, &OBS, None, 0.1), FaultKind::Stale);
    // A fresh frame recovers.
    assert!(step(&mut fw, 4, 4, &OBS, None, 0.1).faults.is_empty());
    assert_eq!(fw.counters().get(FaultKind::Stale), 1);
}

#[test]
fn a_stuck_sensor_is_detected_after_the_configured_frames() {
    let bytes = bundle_bytes();
    let bundle = Bundle::parse(&bytes).unwrap();
    let cfg = config();
    let mut fw = Firmware::new(&bundle, cfg);
    for t in 0..=u64::from(cfg.stuck_frames) {
        let cmd = step(&mut fw, t, t, &OBS, None, 0.1);
        if t < u64::from(cfg.stuck_frames) {
            assert!(cmd.faults.is_empty(), "step {t}: {:?}", cmd.faults);
        } else {
            assert_safe_default(&cmd, FaultKind::Stuck);
        }
    }
    let moved = [0.11, -0.02, 0.3, 0.05];
    assert!(step(&mut fw, 9, 9, &moved, None, 0.1).faults.is_empty());
}

#[test]
fn actuator_saturation_gets_the_shield_action() {
    let bytes = bundle_bytes();
    let bundle = Bundle::parse(&bytes).unwrap();
    let mut fw = Firmware::new(&bundle, config());
    let first = step(&mut fw, 0, 0, &OBS, None, 0.9);
    let commanded = first.action()[0];
    // The actuator applied only part of it.
    let obs2 = [0.12, -0.01, 0.3, 0.05];
    let cmd = step(&mut fw, 1, 1, &obs2, Some(&[commanded * 0.2 + 0.05]), 0.9);
    assert_shield_action(&bundle, &cmd, &obs2, FaultKind::ActuatorMismatch);
    // Applied as commanded: no fault.
    let cmd2 = step(&mut fw, 2, 2, &OBS, Some(cmd.action()), 0.9);
    assert!(cmd2.faults.is_empty());
}

#[test]
fn a_nan_main_action_gets_the_shield_action() {
    let bytes = bundle_bytes();
    let bundle = Bundle::parse(&bytes).unwrap();
    let mut fw = Firmware::new(&bundle, config());
    let cmd = step(&mut fw, 0, 0, &OBS, None, f32::NAN);
    assert_shield_action(&bundle, &cmd, &OBS, FaultKind::BadMainAction);
    assert_eq!(fw.counters().get(FaultKind::BadMainAction), 1);
}

#[test]
fn the_bundle_policy_runs_inside_the_firmware() {
    let bytes = bundle_bytes();
    let bundle = Bundle::parse(&bytes).unwrap();
    let mut fw = Firmware::new(&bundle, config());
    let cmd = fw.step(
        &StepInput {
            now_us: 0,
            frame: SensorFrame {
                timestamp_us: 0,
                obs: &OBS,
            },
            applied: None,
        },
        MainSource::Policy,
    );
    let mut pi = [0.0f32; 1];
    bundle.main_action(&OBS, &mut pi).unwrap();
    assert_eq!(cmd.proposed.unwrap()[0].to_bits(), pi[0].to_bits());
    let d = bundle.filter(&OBS, &pi, shield_core::Mode::Eval).unwrap();
    assert_eq!(cmd.action()[0].to_bits(), d.action[0].to_bits());
    assert_eq!(cmd.decision.unwrap(), d);
}
