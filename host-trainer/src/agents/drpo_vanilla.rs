//! DRPO-vanilla, the paper's ablation without uncertainty and without the shield: the
//! certificate is a deterministic reachability critic (the DRC's mean, mean squared error,
//! `ζ' = μ'`; `Φ⁻¹(β)` set to 0 so `Z_β = μ`), no training switch and no line search at
//! evaluation. The authors' `run-ablation-1_quadrotor.sh`: `safe_shield False`,
//! `qc_under_uncertainty False`, `distributional_qc False`, `eval_shield_type no`. The shield
//! policy still learns (eq. 17): the multiplier's input is its certificate.

use crate::config::{ConstraintCritic, TrainConfig};

/// `host-trainer algos`' line.
pub const SUMMARY: &str =
    "DRPO-vanilla (ablation): no uncertainty (deterministic reachability critic, phi_inv_beta 0), no shield";

/// The ablation's settings on DRPO.
pub fn configure(cfg: &mut TrainConfig) {
    cfg.shield = false;
    no_uncertainty(cfg);
}

/// The certificate without uncertainty: a deterministic reachability critic, `Z_β = μ`.
pub fn no_uncertainty(cfg: &mut TrainConfig) {
    cfg.constraint_critic = ConstraintCritic::Reachability;
    cfg.phi_inv_beta = 0.0;
}
