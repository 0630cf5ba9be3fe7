//! Shared by the whole-run tests.

use host_trainer::config::TrainConfig;

/// A few-second config: the quick preset shrunk further, with every stage of the loop
/// (warm-up, model fit, rollouts, all update kinds, evaluation) inside three episodes, plus
/// `extra` settings.
pub fn tiny(extra: &[&str]) -> TrainConfig {
    let mut set: Vec<String> = [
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
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    set.extend(extra.iter().map(|s| s.to_string()));
    TrainConfig::resolve("quick", "cartpole-move", &set).unwrap()
}
