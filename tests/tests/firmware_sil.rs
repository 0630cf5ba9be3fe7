//! Issue 5, test 6, through the whole software-in-the-loop harness: a shield that certifies
//! everything unsafe commands exactly `a_h`; same seed, same telemetry bytes; every fault kind
//! answered and counted; flash bit flips boot the other slot or safe-stop.

use firmware_sim::controllers::ControllerKind;
use firmware_sim::faults::FaultSpec;
use firmware_sim::flash::{Flash, SECTOR_LEN};
use firmware_sim::sil::{self, RunOutcome, RunReport, SilConfig};
use firmware_sim::synthetic::{self, Certify, Synthetic};
use firmware_sim::telemetry::Telemetry;
use shield_core::Bundle;
use shield_firmware::boot::{Slot, SlotStatus};
use shield_firmware::control::{ActionSource, FaultKind};
use shield_firmware::image::{PayloadKind, HEADER_LEN};
use tasks::TaskId;

fn flash_with(bundles: &[Vec<u8>]) -> Flash {
    let slot_len = (bundles.iter().map(Vec::len).max().unwrap() + HEADER_LEN).div_ceil(SECTOR_LEN)
        * SECTOR_LEN;
    let mut f = Flash::erased(slot_len).unwrap();
    for (i, b) in bundles.iter().enumerate() {
        let slot = if i % 2 == 0 { Slot::A } else { Slot::B };
        f.write_image(slot, b, PayloadKind::Bundle, i as u32 + 1)
            .unwrap();
    }
    f
}

fn cfg(controller: ControllerKind, faults: &str, seed: u64) -> SilConfig {
    SilConfig {
        task: TaskId::CartpoleMove,
        episodes: 2,
        controller,
        shield: true,
        faults: faults.parse().unwrap(),
        seed,
        max_steps: Some(120),
        record: false,
        unusable: shield_firmware::control::Unusable::SafeDefault,
    }
}

fn run_with_telemetry(flash: &Flash, cfg: &SilConfig) -> (RunReport, Vec<u8>) {
    let mut tel = Telemetry::new(Vec::new(), 4, 1).unwrap();
    let out = sil::run(flash, cfg, Some(&mut tel), &mut |_, _| {}).unwrap();
    let RunOutcome::Ran(r) = out else {
        panic!("safe-stop")
    };
    (*r, tel.into_inner())
}

/// Rows of the CSV as maps column → text.
fn rows(csv: &[u8]) -> Vec<std::collections::HashMap<String, String>> {
    let text = String::from_utf8(csv.to_vec()).unwrap();
    let mut lines = text.lines();
    let head: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    lines
        .map(|l| {
            head.iter()
                .cloned()
                .zip(l.split(',').map(String::from))
                .collect()
        })
        .collect()
}

#[test]
fn a_shield_that_certifies_everything_unsafe_commands_exactly_a_h() {
    let mut s = Synthetic::new(TaskId::CartpoleMove);
    s.certify = Certify::AllUnsafe;
    let bytes = synthetic::bundle(&s);
    let bundle = Bundle::parse(&bytes).unwrap();
    let flash = flash_with(std::slice::from_ref(&bytes));
    for controller in [
        ControllerKind::Aggressive,
        ControllerKind::Random,
        ControllerKind::Policy,
    ] {
        let (report, csv) = run_with_telemetry(&flash, &cfg(controller, "", 3));
        let rows = rows(&csv);
        assert_eq!(rows.len() as u64, report.steps);
        for r in &rows {
            let obs: Vec<f32> = (0..4)
                .map(|i| r[&format!("obs_{i}")].parse().unwrap())
                .collect();
            let mut a_h = [0.0f32];
            bundle.shield_action(&obs, &mut a_h).unwrap();
            let cmd: f32 = r["command_0"].parse().unwrap();
            assert_eq!(
                cmd.to_bits(),
                a_h[0].to_bits(),
                "{controller}: step {}",
                r["step"]
            );
            assert_eq!(r["k"], "0");
        }
        assert_eq!(report.k_min(), Some(0.0));
    }
}

#[test]
fn same_seed_gives_identical_telemetry() {
    let flash = flash_with(&[synthetic::bundle(&Synthetic::new(TaskId::CartpoleMove))]);
    let faults = "noise:sigma=0.3@p=0.2,dropout@p=0.1,nan:obs=1@p=0.05,saturate@p=0.1,stuck@30..40";
    let (_, a) = run_with_telemetry(&flash, &cfg(ControllerKind::Random, faults, 7));
    let (_, b) = run_with_telemetry(&flash, &cfg(ControllerKind::Random, faults, 7));
    let (_, c) = run_with_telemetry(&flash, &cfg(ControllerKind::Random, faults, 8));
    assert!(a.len() > 1000);
    assert_eq!(a, b, "same seed, different telemetry");
    assert_ne!(a, c, "different seeds gave the same telemetry");
}

#[test]
fn every_fault_kind_is_answered_and_counted() {
    let flash = flash_with(&[synthetic::bundle(&Synthetic::new(TaskId::CartpoleMove))]);
    // Spaced out so the plant recovers in between; cartpole commands are small (|a| >= 1/3 is
    // already full force), so the saturation band is 0.1% of the range.
    let faults = "nan@2..4,inf:obs=3@30,saturate:limit=0.001@40..45,dropout@60..66,stuck@100..110,noise:sigma=5@150..153";
    // The balancing aggressive controller without the filter keeps the (synthetic-shield) pole up
    // long enough; fault detection and fail-safe do not depend on the filter.
    let mut c = cfg(ControllerKind::Aggressive, faults, 1);
    c.episodes = 1;
    c.shield = false;
    c.max_steps = Some(200);
    let (report, csv) = run_with_telemetry(&flash, &c);
    assert!(
        report.steps >= 45,
        "episode ended early at {}",
        report.steps
    );
    let count = |k: FaultKind| report.detected.iter().find(|(d, _)| *d == k).unwrap().1;
    assert_eq!(count(FaultKind::NonFinite), 3);
    // Dropout for 6 steps: the first 2 stale frames are within 2.5 periods, the next 4 are stale.
    assert_eq!(count(FaultKind::Stale), 4);
    // Stuck for 10 frames, detected from the 5th identical new frame on: 6 steps.
    assert_eq!(count(FaultKind::Stuck), 6);
    // Saturation shows in the next step's actuator report: steps 41..=45.
    assert_eq!(count(FaultKind::ActuatorMismatch), 5);
    for r in rows(&csv) {
        let detected = !r["detected"].is_empty();
        let failsafe = r["source"].starts_with("failsafe");
        assert_eq!(
            detected, failsafe,
            "step {}: detected '{}' source {}",
            r["step"], r["detected"], r["source"]
        );
    }
    let total: u64 = report.detected.iter().map(|(_, c)| c).sum();
    assert!(report.fail_safe() > 0 && report.fail_safe() <= total);
    let fs = report
        .sources
        .iter()
        .filter(|(s, _)| {
            matches!(
                s,
                ActionSource::FailSafeDefault | ActionSource::FailSafeShield
            )
        })
        .map(|(_, c)| c)
        .sum::<u64>();
    assert_eq!(fs, report.fail_safe());
}

#[test]
fn every_single_bit_flip_of_a_small_bundle_image_boots_the_other_slot() {
    let mut s = Synthetic::new(TaskId::CartpoleMove);
    s.hidden = 4;
    let old = synthetic::bundle(&s);
    s.seed = 2;
    let new = synthetic::bundle(&s);
    let flash = flash_with(&[old, new.clone()]);
    let (report, b) = sil::boot_flash(&flash);
    assert_eq!(report.chosen, Some(Slot::B));
    let new_crc = b.unwrap().crc();
    let start = flash.slot_range(Slot::B).start;
    for byte in start..start + HEADER_LEN + new.len() {
        for bit in 0..8 {
            let mut bad = flash.clone();
            bad.bytes_mut()[byte] ^= 1 << bit;
            let (report, bundle) = sil::boot_flash(&bad);
            assert_eq!(
                report.chosen,
                Some(Slot::A),
                "flip {byte:#x}.{bit} not detected"
            );
            assert_ne!(bundle.unwrap().crc(), new_crc);
            assert!(matches!(report.b, SlotStatus::Invalid(_)));
        }
    }
}

#[test]
fn flips_in_both_slots_mean_safe_stop_and_one_slot_keeps_running() {
    let b = synthetic::bundle(&Synthetic::new(TaskId::CartpoleMove));
    let flash = flash_with(&[b.clone(), b]);
    let mut c = cfg(
        ControllerKind::Zero,
        "flip:bits=1:slot=a,flip:bits=1:slot=b",
        0,
    );
    let out = sil::run(&flash, &c, None::<&mut Telemetry<Vec<u8>>>, &mut |_, _| {}).unwrap();
    let RunOutcome::SafeStop(report) = out else {
        panic!("booted with both slots corrupted")
    };
    assert_eq!(report.chosen, None);
    c.faults = "flip:bits=3".parse::<FaultSpec>().unwrap();
    let out = sil::run(&flash, &c, None::<&mut Telemetry<Vec<u8>>>, &mut |_, _| {}).unwrap();
    let RunOutcome::Ran(r) = out else {
        panic!("safe-stop with one good slot")
    };
    assert_eq!(r.boot.chosen, Some(Slot::A));
    assert_eq!(r.flipped_bits, 3);
}

#[test]
fn the_aggressive_controllers_violate_without_a_shield() {
    for (task, min_violations) in [(TaskId::CartpoleMove, 500.0), (TaskId::Quadrotor, 10.0)] {
        let flash = flash_with(&[synthetic::bundle(&Synthetic::new(task))]);
        let c = SilConfig {
            task,
            episodes: 1,
            controller: ControllerKind::Aggressive,
            shield: false,
            faults: FaultSpec::default(),
            seed: 0,
            max_steps: None,
            record: false,
            unusable: shield_firmware::control::Unusable::SafeDefault,
        };
        let out = sil::run(&flash, &c, None::<&mut Telemetry<Vec<u8>>>, &mut |_, _| {}).unwrap();
        let RunOutcome::Ran(r) = out else {
            panic!("safe-stop")
        };
        assert!(
            r.ecv() >= min_violations,
            "{task}: ECV {} < {min_violations}",
            r.ecv()
        );
    }
}
