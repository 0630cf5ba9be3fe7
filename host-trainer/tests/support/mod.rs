//! Shared by the whole-run tests (each test binary uses part of it).
#![allow(dead_code)]

use host_trainer::config::TrainConfig;

/// A few-second config: the quick preset shrunk further, with every stage of the loop
/// (warm-up, model fit, rollouts, all update kinds, evaluation) inside three episodes, plus
/// `extra` settings.
pub fn tiny(extra: &[&str]) -> TrainConfig {
    let set: Vec<String> = TINY.iter().chain(extra).map(|s| s.to_string()).collect();
    TrainConfig::resolve("quick", "cartpole-move", &set).unwrap()
}

/// The `--set` values of [`tiny`].
pub const TINY: [&str; 12] = [
    "episodes=3",
    "steps_per_episode=60",
    "warmup_steps=40",
    "model_initial_steps=50",
    "model_refit_period=60",
    "model_refit_steps=20",
    "hidden=16",
    "model_hidden=16",
    "batch_size=32",
    "rollout_starts=8",
    "eval_episodes=1",
    "eval_max_steps=40",
];
