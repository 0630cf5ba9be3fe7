//! Issue 15: a bundle's fault policy (format v2) in the firmware. Each plausibility check raises
//! its fault on a hand-built frame sequence, and each answer commands exactly what it says on
//! each fault kind.

use bundle_build::{with_fault_policy, OwnedFaultPolicy};
use firmware_sim::synthetic::{self, Synthetic};
use shield_core::{Answer, Bundle, MAX_ACT};
use shield_firmware::control::{
    ActionSource, Command, Controller, FaultKind, Firmware, FirmwareConfig, MainSource,
};
use tasks::TaskId;

const PERIOD: u64 = 40_000;

/// The synthetic Cartpole-Move bundle with a table of ±1 per component, steps of 0.1.
fn bundle(answer: Answer) -> Vec<u8> {
    bundle_repair(answer, 0)
}

/// [`bundle`] repairing up to `repair` non-finite components.
fn bundle_repair(answer: Answer, repair: u8) -> Vec<u8> {
    let base = synthetic::bundle(&Synthetic::new(TaskId::CartpoleMove));
    let p = OwnedFaultPolicy {
        low: vec![-1.0; 4],
        high: vec![1.0; 4],
        max_step: vec![0.1; 4],
        stuck_frames: 1,
        repair,
        repair_frames: 4,
        answer,
        safe_action: vec![-0.5],
        predictor: None,
    };
    with_fault_policy(&base, Some(&p)).unwrap()
}

struct Fixed(f32);

impl Controller for Fixed {
    fn act(&mut self, _obs: &[f32], out: &mut [f32]) {
        out.fill(self.0);
    }
}

fn config() -> FirmwareConfig {
    let mut c = FirmwareConfig::for_period(PERIOD);
    // The bundle's safe action (-0.5) replaces this one.
    c.safe_default = [0.25; MAX_ACT];
    c
}

/// One step at time `t` with a frame stamped `frame_t`.
fn step(fw: &mut Firmware<'_, '_>, t: u64, frame_t: u64, obs: &[f32]) -> Command {
    let main = MainSource::External(&mut Fixed(0.0));
    cross_tests::fw_step(fw, t * PERIOD, frame_t * PERIOD, obs, None, main)
}

fn a_h(b: &Bundle<'_>, obs: &[f32]) -> u32 {
    let mut a = [0.0f32; 1];
    b.shield_action(obs, &mut a).unwrap();
    a[0].to_bits()
}

#[track_caller]
fn trusted(cmd: &Command) {
    assert!(
        matches!(cmd.source, ActionSource::Main | ActionSource::Filtered),
        "{:?} {:?}",
        cmd.source,
        cmd.faults
    );
    assert!(cmd.faults.is_empty(), "{:?}", cmd.faults);
}

#[track_caller]
fn shield_on(b: &Bundle<'_>, cmd: &Command, obs: &[f32], kind: FaultKind) {
    assert_eq!(cmd.source, ActionSource::FailSafeShield, "{:?}", cmd.faults);
    assert_eq!(cmd.action()[0].to_bits(), a_h(b, obs));
    assert!(cmd.faults.contains(kind), "{:?} lacks {kind}", cmd.faults);
}

#[track_caller]
fn safe_default(cmd: &Command, kind: FaultKind) {
    assert_eq!(cmd.source, ActionSource::FailSafeDefault);
    assert_eq!(cmd.action(), &[-0.5]);
    assert!(cmd.faults.contains(kind), "{:?} lacks {kind}", cmd.faults);
}

const A: [f32; 4] = [0.1, -0.02, 0.3, 0.05];
const B: [f32; 4] = [0.15, -0.01, 0.25, 0.1];

#[test]
fn each_check_raises_its_fault_on_a_hand_built_sequence() {
    let bytes = bundle(Answer::HoldShield { frames: 4 });
    let b = Bundle::parse(&bytes).unwrap();
    let mut fw = Firmware::new(&b, config());
    trusted(&step(&mut fw, 0, 0, &A));
    // Out of the table's range (component 2 above 1).
    shield_on(
        &b,
        &step(&mut fw, 1, 1, &[0.1, -0.02, 1.5, 0.05]),
        &A,
        FaultKind::OutOfRange,
    );
    // A jump: 0.5 away from A after 2 steps (bound 0.2).
    shield_on(
        &b,
        &step(&mut fw, 2, 2, &[0.6, -0.02, 0.3, 0.05]),
        &A,
        FaultKind::Jump,
    );
    // Within 3 · 0.1 of A: trusted again.
    trusted(&step(&mut fw, 3, 3, &B));
    // A stuck sensor: the same values on a fresh frame, detected on the first repeat.
    shield_on(&b, &step(&mut fw, 4, 4, &B), &B, FaultKind::Stuck);
    // A dropout: the same frame (same timestamp) again carries no news.
    let c = [0.16, -0.01, 0.25, 0.1];
    trusted(&step(&mut fw, 5, 5, &c));
    shield_on(&b, &step(&mut fw, 6, 5, &c), &c, FaultKind::Stale);
    // NaN and Inf as before.
    shield_on(
        &b,
        &step(&mut fw, 7, 7, &[f32::NAN, 0.0, 0.0, 0.0]),
        &c,
        FaultKind::NonFinite,
    );
    shield_on(
        &b,
        &step(&mut fw, 8, 8, &[0.0, f32::INFINITY, 0.0, 0.0]),
        &c,
        FaultKind::NonFinite,
    );
    trusted(&step(&mut fw, 9, 9, &c.map(|x| x + 0.01)));
    let n = fw.counters();
    assert_eq!(
        [
            FaultKind::OutOfRange,
            FaultKind::Jump,
            FaultKind::Stuck,
            FaultKind::Stale,
            FaultKind::NonFinite
        ]
        .map(|k| n.get(k)),
        [1, 1, 1, 1, 2]
    );
}

#[test]
fn a_real_jump_costs_one_frame_not_a_lock_out() {
    let bytes = bundle(Answer::HoldShield { frames: 4 });
    let b = Bundle::parse(&bytes).unwrap();
    let mut fw = Firmware::new(&b, config());
    trusted(&step(&mut fw, 0, 0, &A));
    // The plant really jumped (e.g. a new goal): in range, far from A.
    let j = [0.9, -0.02, 0.3, 0.05];
    shield_on(&b, &step(&mut fw, 1, 1, &j), &A, FaultKind::Jump);
    // The next frame is consistent with the one before it (which was in range): trusted, even
    // though it is 0.85 from A after 2 steps.
    trusted(&step(&mut fw, 2, 2, &[0.95, -0.02, 0.3, 0.05]));
    // A noise burst gets no such pass: a frame out of range does not anchor the next one.
    shield_on(
        &b,
        &step(&mut fw, 3, 3, &[2.0, -0.02, 0.3, 0.05]),
        &[0.95, -0.02, 0.3, 0.05],
        FaultKind::OutOfRange,
    );
    shield_on(
        &b,
        &step(&mut fw, 4, 4, &[0.5, -0.02, 0.3, 0.05]),
        &[0.95, -0.02, 0.3, 0.05],
        FaultKind::Jump,
    );
}

#[test]
fn hold_answers_with_pi_h_on_the_last_trusted_frame_for_its_frames_then_the_safe_default() {
    let bytes = bundle(Answer::HoldShield { frames: 2 });
    let b = Bundle::parse(&bytes).unwrap();
    let mut fw = Firmware::new(&b, config());
    // No trusted frame yet: the safe default.
    safe_default(&step(&mut fw, 0, 0, &[f32::NAN; 4]), FaultKind::NonFinite);
    trusted(&step(&mut fw, 1, 1, &A));
    shield_on(&b, &step(&mut fw, 2, 1, &A), &A, FaultKind::Stale);
    shield_on(&b, &step(&mut fw, 3, 1, &A), &A, FaultKind::Stale);
    // The third blind step is past the bound.
    safe_default(&step(&mut fw, 4, 1, &A), FaultKind::Stale);
    safe_default(&step(&mut fw, 5, 5, &[f32::NAN; 4]), FaultKind::NonFinite);
    // A trusted frame ends the blind period (4 steps after A: 0.4 allowed).
    trusted(&step(&mut fw, 6, 6, &B));
    shield_on(
        &b,
        &step(&mut fw, 7, 7, &[3.0; 4]),
        &B,
        FaultKind::OutOfRange,
    );
}

#[test]
fn extrapolate_carries_the_last_trusted_frame_forward() {
    let bytes = bundle(Answer::ExtrapolateShield { frames: 3 });
    let b = Bundle::parse(&bytes).unwrap();
    let mut fw = Firmware::new(&b, config());
    trusted(&step(&mut fw, 0, 0, &A));
    // One trusted frame only: nothing to extrapolate from, π_h on it.
    shield_on(&b, &step(&mut fw, 1, 0, &A), &A, FaultKind::Stale);
    trusted(&step(&mut fw, 2, 2, &B)); // 2 steps after A
                                       // Blind step k: B + k · (B − A) / 2, clamped into ±1.
    let ahead = |k: f32| {
        B.iter()
            .zip(A)
            .map(|(b, a)| (b + k / 2.0 * (b - a)).clamp(-1.0, 1.0))
            .collect::<Vec<f32>>()
    };
    shield_on(
        &b,
        &step(&mut fw, 3, 3, &[f32::NAN; 4]),
        &ahead(1.0),
        FaultKind::NonFinite,
    );
    shield_on(
        &b,
        &step(&mut fw, 4, 3, &[f32::NAN; 4]),
        &ahead(2.0),
        FaultKind::NonFinite,
    );
    shield_on(&b, &step(&mut fw, 5, 5, &B), &ahead(3.0), FaultKind::Stuck);
    safe_default(&step(&mut fw, 6, 6, &B), FaultKind::Stuck);
}

#[test]
fn safe_default_answers_every_untrusted_frame_with_the_bundles_action() {
    let bytes = bundle(Answer::SafeDefault);
    let b = Bundle::parse(&bytes).unwrap();
    let mut fw = Firmware::new(&b, config());
    trusted(&step(&mut fw, 0, 0, &A));
    safe_default(&step(&mut fw, 1, 1, &[5.0; 4]), FaultKind::OutOfRange);
    safe_default(
        &step(&mut fw, 2, 2, &[0.9, -0.02, 0.3, 0.05]),
        FaultKind::Jump,
    );
    safe_default(
        &step(&mut fw, 3, 2, &[0.9, -0.02, 0.3, 0.05]),
        FaultKind::Stale,
    );
    // A saturated actuator on a trusted frame is still answered by π_h on that frame.
    trusted(&step(&mut fw, 4, 4, &A));
    let main = MainSource::External(&mut Fixed(0.0));
    let cmd = cross_tests::fw_step(&mut fw, 5 * PERIOD, 5 * PERIOD, &B, Some(&[0.9]), main);
    shield_on(&b, &cmd, &B, FaultKind::ActuatorMismatch);
}

/// A controller that records the observations it is asked about.
struct Recorder(Vec<Vec<f32>>);

impl Controller for Recorder {
    fn act(&mut self, obs: &[f32], out: &mut [f32]) {
        self.0.push(obs.to_vec());
        out.fill(0.0);
    }
}

#[test]
fn mean_command_holds_the_mean_of_the_last_two_trusted_commands() {
    let bytes = bundle(Answer::HoldMeanCommand { frames: 2 });
    let b = Bundle::parse(&bytes).unwrap();
    let mut fw = Firmware::new(&b, config());
    // One trusted command only: it is held.
    let c0 = step(&mut fw, 0, 0, &A);
    trusted(&c0);
    let h = step(&mut fw, 1, 0, &A);
    assert_eq!(
        (h.source, h.action()),
        (ActionSource::FailSafeShield, c0.action())
    );
    let c1 = step(&mut fw, 2, 2, &B);
    trusted(&c1);
    let mean = 0.5 * (c0.action()[0] + c1.action()[0]);
    for t in 3..5 {
        let h = step(&mut fw, t, t, &[f32::NAN; 4]);
        assert_eq!(h.action()[0].to_bits(), mean.to_bits());
        assert!(h.faults.contains(FaultKind::NonFinite));
    }
    safe_default(&step(&mut fw, 5, 5, &[f32::NAN; 4]), FaultKind::NonFinite);
}

#[test]
fn filter_default_runs_the_filter_on_the_last_trusted_frame_with_the_safe_action() {
    let bytes = bundle(Answer::FilterSafeDefault { frames: 1 });
    let b = Bundle::parse(&bytes).unwrap();
    let mut fw = Firmware::new(&b, config());
    trusted(&step(&mut fw, 0, 0, &A));
    let want = b.filter(&A, &[-0.5], shield_core::Mode::Eval).unwrap();
    let cmd = step(&mut fw, 1, 0, &A);
    assert_eq!(cmd.action()[0].to_bits(), want.action[0].to_bits());
    assert_eq!(cmd.decision, Some(want));
    assert!(cmd.faults.contains(FaultKind::Stale));
    safe_default(&step(&mut fw, 2, 0, &A), FaultKind::Stale);
}

#[test]
fn a_frame_with_few_non_finite_components_is_repaired_from_the_last_trusted_one() {
    let bytes = bundle_repair(Answer::SafeDefault, 1);
    let b = Bundle::parse(&bytes).unwrap();
    let mut fw = Firmware::new(&b, config());
    let mut rec = Recorder(Vec::new());
    let at = |fw: &mut Firmware<'_, '_>, rec: &mut Recorder, t: u64, obs: &[f32]| {
        cross_tests::fw_step(
            fw,
            t * PERIOD,
            t * PERIOD,
            obs,
            None,
            MainSource::External(rec),
        )
    };
    // No trusted frame yet: nothing to repair from.
    safe_default(
        &at(&mut fw, &mut rec, 0, &[0.1, f32::NAN, 0.3, 0.05]),
        FaultKind::NonFinite,
    );
    trusted(&at(&mut fw, &mut rec, 1, &A));
    // One NaN: the main controller and the filter see the frame with A's value in its place.
    let cmd = at(&mut fw, &mut rec, 2, &[0.12, f32::NAN, 0.28, 0.06]);
    assert!(matches!(
        cmd.source,
        ActionSource::Main | ActionSource::Filtered
    ));
    assert!(cmd.faults.contains(FaultKind::NonFinite) && cmd.decision.is_some());
    assert_eq!(rec.0.last().unwrap(), &vec![0.12, A[1], 0.28, 0.06]);
    // Two non-finite components: more than the policy repairs, the answer.
    safe_default(
        &at(&mut fw, &mut rec, 3, &[f32::NAN, f32::INFINITY, 0.3, 0.05]),
        FaultKind::NonFinite,
    );
    // One NaN but the rest jumped: not repaired either.
    safe_default(
        &at(&mut fw, &mut rec, 4, &[0.95, f32::NAN, 0.3, 0.05]),
        FaultKind::NonFinite,
    );
    assert_eq!(
        rec.0.len(),
        2,
        "the controller was asked only on A and the repaired frame"
    );
    assert_eq!(fw.counters().get(FaultKind::NonFinite), 4);
}

#[test]
fn a_configuration_without_the_fault_policy_treats_a_v2_bundle_as_v1() {
    let bytes = bundle(Answer::HoldShield { frames: 4 });
    let b = Bundle::parse(&bytes).unwrap();
    let mut cfg = config();
    cfg.fault_policy = false;
    let mut fw = Firmware::new(&b, cfg);
    trusted(&step(&mut fw, 0, 0, &A));
    // Out of the table's range and a jump: trusted (v1 has neither check).
    trusted(&step(&mut fw, 1, 1, &[0.9, -0.02, 3.0, 0.05]));
    // The configuration's stuck count (5) and safe default (0.25) instead of the bundle's.
    for t in 2..6 {
        trusted(&step(&mut fw, t, t, &[0.9, -0.02, 3.0, 0.05]));
    }
    let cmd = step(&mut fw, 6, 6, &[0.9, -0.02, 3.0, 0.05]);
    assert_eq!(cmd.source, ActionSource::FailSafeDefault);
    assert_eq!(cmd.action(), &[0.25]);
    assert!(cmd.faults.contains(FaultKind::Stuck));
}

/// [`bundle`] with the answer `predict:frames` and the linear predictor `ŝ' = ŝ + B·a + c`,
/// `B = (0.5, 0, −0.25, 0)`, `c = (0, 0.01, 0, −0.02)`, with `tolerance` per component (0:
/// frames not checked against the prediction).
fn predict_bundle_checking(frames: u16, tolerance: [f32; 4]) -> Vec<u8> {
    let mut coefficients = vec![0.0f32; shield_core::predictor_len(4, 1, 0)];
    for i in 0..4 {
        coefficients[i * 4 + i] = 1.0;
    }
    coefficients[16..20].copy_from_slice(&[0.5, 0.0, -0.25, 0.0]);
    coefficients[20..24].copy_from_slice(&[0.0, 0.01, 0.0, -0.02]);
    coefficients[24..].copy_from_slice(&tolerance);
    cross_tests::cartpole_predict_bundle(frames, 0, coefficients)
}

/// [`predict_bundle_checking`] with no frame checked against the prediction.
fn predict_bundle(frames: u16) -> Vec<u8> {
    predict_bundle_checking(frames, [0.0; 4])
}

/// A controller that proposes 0.3 and records every observation it is asked about.
#[derive(Default)]
struct Recording(Vec<Vec<f32>>);

impl Controller for Recording {
    fn act(&mut self, obs: &[f32], out: &mut [f32]) {
        self.0.push(obs.to_vec());
        out.fill(0.3);
    }
}

/// One step with the recording controller and the actuator's report `applied`.
fn step_rec(
    fw: &mut Firmware<'_, '_>,
    rec: &mut Recording,
    t: u64,
    frame_t: u64,
    obs: &[f32],
    applied: Option<&[f32]>,
) -> Command {
    let main = MainSource::External(rec);
    cross_tests::fw_step(fw, t * PERIOD, frame_t * PERIOD, obs, applied, main)
}

/// The filter's action on `obs` for the proposal 0.3, as bits.
fn filtered_bits(b: &Bundle<'_>, obs: &[f32]) -> u32 {
    let d = b.filter(obs, &[0.3], shield_core::Mode::Eval).unwrap();
    d.action[0].to_bits()
}

#[test]
fn predict_runs_the_controller_and_the_filter_on_the_predicted_state_then_hands_over() {
    let bytes = predict_bundle(3);
    let b = Bundle::parse(&bytes).unwrap();
    let f = b.fault_policy().unwrap();
    let h = b.header();
    let act = (&h.act_low[..], &h.act_high[..]);
    let predict = |s: &[f32], a: f32| {
        let mut out = [0.0f32; 4];
        f.predict(s, &[a], act, &mut out);
        out
    };
    let mut fw = Firmware::new(&b, config());
    let mut rec = Recording::default();
    let c0 = step_rec(&mut fw, &mut rec, 0, 0, &A, None);
    trusted(&c0);
    assert_eq!(rec.0, vec![A.to_vec()]);
    // Blind step 1 (a dropout: the same frame again): the last trusted frame moved on with the
    // command executed on step 0; the controller and the filter run on that estimate.
    let s1 = predict(&A, c0.action()[0]);
    assert_ne!(s1, A);
    let c1 = step_rec(&mut fw, &mut rec, 1, 0, &A, None);
    assert_eq!(rec.0.last().unwrap(), &s1.to_vec());
    assert_eq!(c1.source, ActionSource::FailSafeShield);
    assert!(c1.faults.contains(FaultKind::Stale), "{:?}", c1.faults);
    assert_eq!(c1.action()[0].to_bits(), filtered_bits(&b, &s1));
    assert!(c1.decision.is_some());
    // Blind step 2: the actuator reports what it applied (a saturated actuator); the estimate
    // moves on with that, not with the command, and the mismatch gets `π_h` on the estimate.
    let s2 = predict(&s1, 0.05);
    let c2 = step_rec(&mut fw, &mut rec, 2, 0, &A, Some(&[0.05]));
    assert_eq!(rec.0.last().unwrap(), &s2.to_vec());
    shield_on(&b, &c2, &s2, FaultKind::ActuatorMismatch);
    // Blind step 3, a frame out of range: not re-anchored, the estimate moves on.
    let s3 = predict(&s2, c2.action()[0]);
    let c3 = step_rec(&mut fw, &mut rec, 3, 3, &[0.0, 0.0, 5.0, 0.0], None);
    assert!(c3.faults.contains(FaultKind::OutOfRange));
    assert_eq!(rec.0.last().unwrap(), &s3.to_vec());
    // Blind step 4 > 3 frames: the safe default, the controller not asked.
    let asked = rec.0.len();
    safe_default(
        &step_rec(&mut fw, &mut rec, 4, 3, &A, None),
        FaultKind::Stale,
    );
    assert_eq!(rec.0.len(), asked);
    // A trusted frame again (within 5 · max_step of A), and the next blind period starts from it.
    let fresh = [0.12, -0.02, 0.3, 0.05];
    let c5 = step_rec(&mut fw, &mut rec, 5, 5, &fresh, None);
    trusted(&c5);
    let c6 = step_rec(&mut fw, &mut rec, 6, 5, &fresh, None);
    assert_eq!(
        rec.0.last().unwrap(),
        &predict(&fresh, c5.action()[0]).to_vec()
    );
    assert_eq!(c6.source, ActionSource::FailSafeShield);
}

#[test]
fn predict_re_anchors_the_finite_plausible_components_of_a_fresh_non_finite_frame() {
    let bytes = predict_bundle(4);
    let b = Bundle::parse(&bytes).unwrap();
    let f = b.fault_policy().unwrap();
    let h = b.header();
    let act = (&h.act_low[..], &h.act_high[..]);
    let mut fw = Firmware::new(&b, config());
    let mut rec = Recording::default();
    let c0 = step_rec(&mut fw, &mut rec, 0, 0, &A, None);
    // A fresh frame with NaN in component 1; component 0 is plausible (within 0.1 of A),
    // component 3 is out of range and component 2 jumped (0.5 from A in one step): those two
    // come from the prediction, component 0 from the frame.
    let frame = [0.15, f32::NAN, 0.8, 1.5];
    let mut want = [0.0f32; 4];
    f.predict(&A, &[c0.action()[0]], act, &mut want);
    want[0] = 0.15;
    let c1 = step_rec(&mut fw, &mut rec, 1, 1, &frame, None);
    assert!(c1.faults.contains(FaultKind::NonFinite));
    assert_eq!(rec.0.last().unwrap(), &want.to_vec());
    // The same NaN frame again (its timestamp seen): nothing re-anchored, the estimate moves on.
    let mut next = [0.0f32; 4];
    f.predict(&want, &[c1.action()[0]], act, &mut next);
    step_rec(&mut fw, &mut rec, 2, 1, &frame, None);
    assert_eq!(rec.0.last().unwrap(), &next.to_vec());
}

#[test]
fn predict_does_not_trust_a_frame_off_the_prediction_unless_the_frame_before_vouches() {
    // Component 3 (predicted to fall by 0.02 per step, whatever the action) is checked within
    // 0.02 per step of the prediction; the others are not.
    let bytes = predict_bundle_checking(4, [0.0, 0.0, 0.0, 0.02]);
    let b = Bundle::parse(&bytes).unwrap();
    let mut fw = Firmware::new(&b, config());
    let mut rec = Recording::default();
    trusted(&step_rec(&mut fw, &mut rec, 0, 0, &A, None));
    // Predicted: A[3] − 0.02 = 0.03. Within max_step (0.1) of A but 0.03 off the prediction:
    // a jump, answered on the prediction.
    let off = [A[0], A[1], A[2], 0.06];
    let c1 = step_rec(&mut fw, &mut rec, 1, 1, &off, None);
    assert!(c1.faults.contains(FaultKind::Jump), "{:?}", c1.faults);
    assert_eq!(c1.source, ActionSource::FailSafeShield);
    assert_eq!(rec.0.last().unwrap()[3], A[3] - 0.02);
    // The next frame is off the prediction too (0.0601 against 0.01 ± 2 · 0.02), but the frame
    // just before (fresh, in range, within max_step) vouches for it.
    let off2 = [A[0], A[1], A[2], 0.0601];
    trusted(&step_rec(&mut fw, &mut rec, 2, 2, &off2, None));
    // From it: predicted 0.0401; a frame 0.015 above that is trusted, 0.025 above is not.
    let near = [A[0], A[1], A[2], 0.0551];
    trusted(&step_rec(&mut fw, &mut rec, 3, 3, &near, None));
    let far = [A[0], A[1], A[2], 0.0601];
    let c4 = step_rec(&mut fw, &mut rec, 4, 4, &far, None);
    assert!(c4.faults.contains(FaultKind::Jump), "{:?}", c4.faults);
}
