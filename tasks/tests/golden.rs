//! Cross-machine determinism pin: the CSV bytes of 20 random-action episodes per task (seeds 0..20;
//! the quadrotor in training mode, so its random resets are covered), hashed.
//!
//! The other tests show "same seed, same bits" on one machine; this one fails if another machine (CPU,
//! OS, compiler version, optimisation level) produces a single different bit, which is what `libm` and
//! ChaCha8 are there to prevent. The hashes are not results to trust, only a fingerprint: a deliberate
//! change to any plant's physics changes them, and then they are updated with the printed values
//! (`cargo test --release -p tasks --test golden -- --nocapture`) in the same commit, saying why.

use tasks::csv::write_trajectory;
use tasks::{make, rollout, EpisodeMode, RandomPolicy, TaskId};

/// FNV-1a, 64 bit.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

fn fingerprint(id: TaskId) -> (usize, u64) {
    let mode = if id == TaskId::Quadrotor {
        EpisodeMode::Train
    } else {
        EpisodeMode::Eval
    };
    let mut task = make(id, mode);
    let s = task.spec().clone();
    let mut out = Vec::new();
    let mut steps = 0;
    for seed in 0..20 {
        let mut policy = RandomPolicy::new(&s.act_low, &s.act_high, seed + 100);
        let traj = rollout(task.as_mut(), seed, None, &mut policy).unwrap();
        steps += traj.len();
        write_trajectory(&s, &traj, &mut out).unwrap();
    }
    (steps, fnv1a(&out))
}

#[test]
fn episodes_are_the_same_bits_on_every_machine() {
    let pinned: [(TaskId, usize, u64); 6] = [
        (TaskId::CartpoleMove, 221, 0xf632_d811_9349_80dd),
        (TaskId::Quadrotor, 295, 0xf05e_3929_200e_4e41),
        (TaskId::PointGoal, 20000, 0xf688_2b8d_4336_f1fd),
        (TaskId::CarGoal, 20000, 0x2f74_41c9_3ba0_74e3),
        (TaskId::PointGoal1, 20000, 0x1056_ca38_0176_5bf4),
        (TaskId::CarGoal1, 20000, 0x31b0_e877_2a54_1f38),
    ];
    let mut failures = Vec::new();
    for (id, steps, hash) in pinned {
        let got = fingerprint(id);
        println!("(TaskId::{id:?}, {}, {:#018x}),", got.0, got.1);
        if got != (steps, hash) {
            failures.push(id);
        }
    }
    assert!(failures.is_empty(), "fingerprints changed: {failures:?}");
}
