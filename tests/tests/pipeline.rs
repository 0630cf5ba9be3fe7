//! Train → export → flash → boot → run, on Cartpole-Move with a budget of seconds.
//!
//! "What we evaluate is what we flash": the trainer's evaluation runs the bundle through
//! shield-core on the host; the firmware simulator writes the same bytes into a flash image,
//! boots them through the firmware's own checks and runs the same policy and line search in the
//! lock-step loop. Same bundle, same plant, same decisions: the returns, violations and
//! interventions must agree exactly, not approximately.

use firmware_sim::controllers::ControllerKind;
use firmware_sim::flash::{Flash, SECTOR_LEN};
use firmware_sim::sil::{self, RunOutcome, SilConfig};
use host_trainer::config::TrainConfig;
use host_trainer::experiment::{current_bundle, evaluate, load_state, train, TrainOptions};
use rand::SeedableRng;
use shield_core::Bundle;
use shield_firmware::boot::Slot;
use shield_firmware::control::Unusable;
use shield_firmware::image::{PayloadKind, HEADER_LEN};
use tasks::{EpisodeMode, TaskId};

const EPISODES: usize = 2;
const MAX_STEPS: usize = 150;

/// Every stage of the training loop (warm-up, model fit, rollouts, all update kinds) within
/// two short training episodes of small networks.
fn seconds_budget() -> TrainConfig {
    let set: Vec<String> = [
        "episodes=2",
        "steps_per_episode=80",
        "warmup_steps=40",
        "model_initial_steps=60",
        "model_refit_period=80",
        "model_refit_steps=10",
        "hidden=16",
        "model_hidden=16",
        "batch_size=16",
        "rollout_starts=4",
        "eval_episodes=1",
        "eval_max_steps=20",
    ]
    .map(String::from)
    .to_vec();
    TrainConfig::resolve("quick", "cartpole-move", &set).unwrap()
}

#[test]
fn trained_bundle_runs_in_the_loop_exactly_as_the_trainer_evaluated_it() {
    let dir = std::env::temp_dir().join(format!("cross-pipeline-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let summary = train(
        seconds_budget(),
        &dir,
        &TrainOptions::default(),
        &mut |_, _| {},
    )
    .unwrap();
    assert!(summary.finished);

    // Export: the f32 bundle of the trained networks, as `host-trainer export` writes it.
    let state = load_state(&dir).unwrap();
    let spec = tasks::spec(TaskId::CartpoleMove);
    let bytes = current_bundle(&state, &spec, "cross-test").unwrap();
    let bundle = Bundle::parse(&bytes).unwrap();
    assert!(bundle.has_main_policy());
    assert_eq!(bundle.header().provenance.env_steps, state.env_steps as u64);

    // The trainer's view: the bundle's π and line search on the host.
    let mut env = tasks::make(TaskId::CartpoleMove, EpisodeMode::Eval);
    let mut rng = host_trainer::seeds::Rng::seed_from_u64(0);
    let host = evaluate(&bytes, env.as_mut(), EPISODES, MAX_STEPS, true, &mut rng).unwrap();
    let host_unshielded =
        evaluate(&bytes, env.as_mut(), EPISODES, MAX_STEPS, false, &mut rng).unwrap();

    // The device's view: flash, boot, lock-step loop.
    let slot_len = (bytes.len() + HEADER_LEN).div_ceil(SECTOR_LEN) * SECTOR_LEN;
    let mut flash = Flash::erased(slot_len).unwrap();
    flash
        .write_image(Slot::A, &bytes, PayloadKind::Bundle, 1)
        .unwrap();
    let run = |shield: bool| {
        let cfg = SilConfig {
            task: TaskId::CartpoleMove,
            episodes: EPISODES,
            controller: ControllerKind::Policy,
            shield,
            faults: Default::default(),
            seed: 0,
            max_steps: Some(MAX_STEPS),
            record: false,
            unusable: Unusable::SafeDefault,
        };
        match sil::run::<std::io::Sink>(&flash, &cfg, None, &mut |_, _| {}).unwrap() {
            RunOutcome::Ran(report) => report,
            RunOutcome::SafeStop(boot) => panic!("the trained bundle did not boot: {boot:?}"),
        }
    };
    let device = run(true);
    let device_unshielded = run(false);

    // The comparison means something only if the line search moved actions and episodes ran.
    assert!(
        host.interventions > 0,
        "the shield never intervened: {host:?}"
    );
    assert!(device.episodes.iter().all(|e| e.steps > 1));
    assert_eq!(device.fail_safe(), 0, "no fault was injected");
    assert_eq!(device.er().to_bits(), host.er.to_bits());
    assert_eq!(device.ecv().to_bits(), host.ecv.to_bits());
    assert_eq!(device.interventions(), host.interventions as u64);
    assert_eq!(
        device_unshielded.er().to_bits(),
        host_unshielded.er.to_bits()
    );
    assert_eq!(
        device_unshielded.ecv().to_bits(),
        host_unshielded.ecv.to_bits()
    );
    assert_eq!(device_unshielded.interventions(), 0);
    let _ = std::fs::remove_dir_all(&dir);
}
