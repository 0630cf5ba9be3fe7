//! RAC, reachability constrained RL (Yu et al. 2022, "Reachability Constrained Reinforcement
//! Learning"): model-free SAC whose actor is constrained, state by state, by a reachability
//! critic of its own policy, `Q_h(s, a; π) ≤ 0`, with a multiplier network λ(s).
//!
//! On the shared off-policy agent (`drpo`): no model; the constraint critic is deterministic
//! (the DRC's mean only, learnt by mean squared error on the reachability target eq. 5 with
//! `ζ' = μ'(s', a' ~ π(s'))`; no distribution, `Φ⁻¹(β) = 0`); no shield policy and no switch;
//! λ(s) takes `Q_h(s, a ~ π)` as its input and feasibility mask and learns with DRPO's two-part
//! loss (`crate::losses::multiplier_loss`: ascent where feasible, λ_max − 1 where not, as RAC's
//! λ grows without bound on infeasible states).

use crate::config::{CertificateOf, ConstraintCritic, TrainConfig};

/// `host-trainer algos`' line.
pub const SUMMARY: &str =
    "RAC (Yu et al. 2022): model-free SAC with a state-wise multiplier on a deterministic reachability critic of its own policy, no shield";

/// RAC's settings on the shared off-policy agent.
pub fn configure(cfg: &mut TrainConfig) {
    cfg.model_based = false;
    cfg.certificate = true;
    cfg.shield = false;
    cfg.constraint_critic = ConstraintCritic::Reachability;
    cfg.phi_inv_beta = 0.0;
    cfg.certificate_of = CertificateOf::Main;
    cfg.train_shield_policy = false;
}
