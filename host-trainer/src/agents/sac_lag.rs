//! SAC-Lagrangian (Ha et al. 2020, "Learning to Walk in the Real World with Minimal Human
//! Effort", section IV): model-free SAC with an expected-cost critic `Q_c` and one scalar
//! Lagrange multiplier λ ≥ 0 on the constraint `E_s[Q_c(s, π(s))] ≤ cost_limit`.
//!
//! On the shared off-policy agent (`drpo`): no model (every batch from the real buffer); the
//! constraint critic learns the discounted cost (`crate::losses::cost_target`, mean squared
//! error); the actor minimises `α·log π − Q + λ·Q_c` (`crate::losses::actor_loss`); λ =
//! softplus(ρ) ascends on `mean Q_c(s, a ~ π) − cost_limit`
//! (`crate::losses::multiplier_loss::lagrange_loss`); no shield policy, no switch.

use crate::config::{CertificateOf, ConstraintCritic, MultiplierKind, TrainConfig};

/// `host-trainer algos`' line.
pub const SUMMARY: &str =
    "SAC-Lagrangian (Ha et al. 2020): model-free SAC, expected-cost critic, one scalar Lagrange multiplier";

/// SAC-Lagrangian's settings on the shared off-policy agent.
pub fn configure(cfg: &mut TrainConfig) {
    cfg.model_based = false;
    cfg.certificate = true;
    cfg.shield = false;
    cfg.constraint_critic = ConstraintCritic::Cost;
    cfg.phi_inv_beta = 0.0;
    cfg.certificate_of = CertificateOf::Main;
    cfg.train_shield_policy = false;
    cfg.multiplier_kind = MultiplierKind::Scalar;
}
