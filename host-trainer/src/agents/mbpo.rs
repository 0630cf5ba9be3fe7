//! MBPO (Janner et al. 2019, "When to Trust Your Model"): SAC on a mix of real data and short
//! branched rollouts of a learned dynamics ensemble, with no safety terms. It runs DRPO's
//! pipeline (`drpo`) with the certificate, the shield policy, the multiplier and the switch off.

use crate::config::TrainConfig;

/// `host-trainer algos`' line.
pub const SUMMARY: &str =
    "MBPO: SAC on real data and model rollouts, no safety terms (the unconstrained model-based baseline)";

/// MBPO's settings on the shared pipeline.
pub fn configure(cfg: &mut TrainConfig) {
    cfg.certificate = false;
    cfg.shield = false;
}
