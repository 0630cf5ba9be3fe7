//! DRPO-uncertainty-only, the paper's ablation with the distributional certificate and no
//! shield: DRPO's DRC, π_h and λ(s), but no training switch and no line search at evaluation
//! (the authors' `run-ablation-1_quadrotor.sh`: `safe_shield False`, distributional,
//! `eval_shield_type no`). With `--set phi_inv_beta=…` and `--set terminate_on_violation=false`
//! it is the paper's Φ⁻¹(β) sweep (shield off, no termination at a violation).

use crate::config::TrainConfig;

/// `host-trainer algos`' line.
pub const SUMMARY: &str =
    "DRPO-uncertainty-only (ablation): the distributional certificate, no shield (with --set phi_inv_beta=B --set terminate_on_violation=false: the phi_inv_beta sweep)";

/// The ablation's settings on DRPO.
pub fn configure(cfg: &mut TrainConfig) {
    cfg.shield = false;
}
