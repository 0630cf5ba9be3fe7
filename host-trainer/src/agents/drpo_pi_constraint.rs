//! DRPO with the constraint on `Z_β(·; π)` instead of `Z_β(·; π_h)` (the paper's ablation of
//! what the certificate describes): the DRC's Bellman target (eq. 5) takes its next action from
//! the main policy, `a' ~ π(s')`, so `Z_β` is the main policy's own future, and the actor's
//! penalty (eq. 19), the shield loss (eq. 17), λ(s) and the shield all read that certificate.

use crate::config::{CertificateOf, TrainConfig};

/// `host-trainer algos`' line.
pub const SUMMARY: &str =
    "DRPO-pi-constraint (ablation): the certificate and the actor's constraint on Z_beta(.; pi) instead of Z_beta(.; pi_h)";

/// The ablation's settings on DRPO.
pub fn configure(cfg: &mut TrainConfig) {
    cfg.certificate_of = CertificateOf::Main;
}
