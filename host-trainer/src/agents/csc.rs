//! CSC, conservative safety critics (Bharadhwaj et al. 2021, "Conservative Safety Critics for
//! Exploration"): a cost critic trained to over-estimate the policy's cost (eq. 2: the
//! Bellman error plus `α_c·(E_D[Q_c] − E_π[Q_c])`, `crate::losses::conservative_cost_loss`)
//! and, while training, rejection of actions whose estimate exceeds the threshold: up to
//! `rejection_samples` draws `a ~ π(s)`, the first with `Q_c(s, a) ≤ cost_limit` is executed,
//! else the draw of least `Q_c` (their Algorithm 1, line 5). The policy update is
//! SAC-Lagrangian's (`sac_lag`; CSC's own is a TRPO step on the same Lagrangian) on the same
//! model-free pipeline.

use crate::agents::DrpoAgent;
use crate::config::TrainConfig;
use crate::nn::Matrix;
use crate::seeds::Rng;

/// `host-trainer algos`' line.
pub const SUMMARY: &str =
    "CSC (Bharadhwaj et al. 2021): SAC-Lagrangian with a conservative cost critic and rejection of actions whose cost estimate exceeds the threshold";

/// CSC's settings on the shared off-policy agent (α_c, `conservative_weight`, and the number of
/// draws, `rejection_samples`, come from the preset; other algorithms ignore both).
pub fn configure(cfg: &mut TrainConfig) {
    super::sac_lag::configure(cfg);
}

/// CSC's behaviour action for one observation: draws of `a ~ π(s)` until one has
/// `Q_c(s, a) ≤ threshold` (at most `samples`), else the draw of least `Q_c`. All draws are one
/// batch, so the result does not depend on how many were needed. Returns the action and whether
/// the first draw was rejected.
pub fn rejection_action(
    agent: &DrpoAgent,
    obs: &[f32],
    samples: usize,
    threshold: f32,
    rng: &mut Rng,
) -> (Vec<f32>, bool) {
    let o = Matrix::from_rows(&vec![obs.to_vec(); samples.max(1)]);
    let mut s = crate::agents::sac::PolicySample::default();
    agent.actor.sample(&o, rng, &mut s);
    let q_c = agent.z_beta(&o, &s.action);
    let pick = q_c
        .iter()
        .position(|&q| q <= threshold)
        .unwrap_or_else(|| least(&q_c));
    (s.action.row(pick).to_vec(), pick != 0)
}

/// Index of the least value (NaN never wins; the first of ties).
fn least(v: &[f32]) -> usize {
    let mut best = 0;
    for (i, &x) in v.iter().enumerate() {
        if x < v[best] || v[best].is_nan() {
            best = i;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::least;

    #[test]
    fn least_skips_nan_and_takes_the_first_tie() {
        assert_eq!(least(&[3.0, 1.0, 1.0, 2.0]), 1);
        assert_eq!(least(&[f32::NAN, 2.0, 5.0]), 1);
    }
}
