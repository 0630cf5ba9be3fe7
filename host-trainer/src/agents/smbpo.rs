//! SMBPO, safe MBPO (Thomas et al. 2021, "Safe Reinforcement Learning by Imagining the Near
//! Future"): MBPO whose unsafe transitions are absorbing with a large penalty: the twin Q
//! target is `−C/(1 − γ)` wherever the next state violates
//! (`crate::losses::smbpo_target`), with `C = (r_max − r_min)/γ^H − r_max` from the real
//! buffer's reward range at each model fit and `H` the model rollout horizon; model branches
//! already end at a violation (`rollout`), training episodes too (the task's Train mode).

use crate::config::TrainConfig;

/// `host-trainer algos`' line.
pub const SUMMARY: &str =
    "SMBPO (Thomas et al. 2021): MBPO with unsafe transitions absorbing at the penalty -C/(1-gamma), C from the reward range and the model horizon";

/// SMBPO's settings on the shared pipeline.
pub fn configure(cfg: &mut TrainConfig) {
    super::mbpo::configure(cfg);
    cfg.violation_penalty = true;
}
