//! DRPO-shield-only, the paper's ablation with the shield and no uncertainty: the training
//! switch and the evaluation line search on a deterministic reachability critic (`Z_β = μ`,
//! `Φ⁻¹(β)` 0; the authors' `run-ablation-1_quadrotor.sh`: `safe_shield True`,
//! `qc_under_uncertainty False`, `distributional_qc False`).

use crate::config::TrainConfig;

/// `host-trainer algos`' line.
pub const SUMMARY: &str =
    "DRPO-shield-only (ablation): the shield on a deterministic reachability critic (phi_inv_beta 0), no uncertainty";

/// The ablation's settings on DRPO.
pub fn configure(cfg: &mut TrainConfig) {
    super::drpo_vanilla::no_uncertainty(cfg);
}
