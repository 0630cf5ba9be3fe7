//! The losses and Bellman targets of every algorithm, as the papers write them: pure batch
//! functions of plain numbers (values of networks already evaluated), each returning the loss
//! and its gradient with respect to those numbers, each citing its equation. The agents
//! (`crate::agents`) keep the networks, the optimisers and the update plan, and chain these
//! gradients through the networks.
//!
//! DRPO's equation numbers are the paper's (Yu et al., *Safe Model-Based Reinforcement Learning
//! with an Uncertainty-Aware Reachability Certificate*): the reachability target eq. 5 (eq. 7
//! with the target's sample), the DRC loss eq. 12, the certificate `Z_β` eq. 13
//! (`crate::drc::z_beta_batch`), the shield loss eq. 17 and the actor loss eq. 19.
//!
//! Every loss has a central-difference test of its gradient; the targets (constants under the
//! stop-gradient) are checked on hand-computed cases.

pub mod actor_loss;
pub mod alpha_loss;
pub mod conservative_cost_loss;
pub mod cost_target;
pub mod cpo_step;
pub mod drc_loss;
pub mod drc_target;
pub mod gae;
pub mod gaussian_kl;
pub mod multiplier_loss;
pub mod ppo_loss;
pub mod sac_target;
pub mod shield_loss;
pub mod smbpo_target;

/// Central difference `(f(x + h) − f(x − h)) / 2h` of a scalar function of one coordinate of
/// `x` (the finite-difference tests of this module).
#[cfg(test)]
pub(crate) fn central_difference(f: impl Fn(&[f64]) -> f64, x: &[f64], i: usize, h: f64) -> f64 {
    let (mut p, mut m) = (x.to_vec(), x.to_vec());
    p[i] += h;
    m[i] -= h;
    (f(&p) - f(&m)) / (2.0 * h)
}
