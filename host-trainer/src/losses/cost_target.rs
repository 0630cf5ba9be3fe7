//! The Bellman target of an expected-cost critic `Q_c(s, a) = E[Σ_t γ^t c_t]` (SAC-Lagrangian:
//! Ha et al. 2020, eq. 7 with the cost in place of the reward; CSC: Bharadhwaj et al. 2021,
//! eq. 2's `B^π Q_c`; the authors' `constrained_fcn = 'cost'`):
//! `y = c(s') + γ·(1 − d)·Q_c'(s', a')`, `a' ~ π(s')`, with the cost `c = 1` where the next state
//! violates (`max_r h_r(s') > 0`) and 0 elsewhere. Every constraint row of the critic learns the
//! same cost, so `max_r` (the certificate's reduction) reads the critic back unchanged.

use crate::nn::Matrix;

/// The cost of a transition: 1 where any row of `h(s')` is positive.
pub fn violation_cost(h_next: &[f32]) -> f32 {
    if h_next.iter().any(|&h| h > 0.0) {
        1.0
    } else {
        0.0
    }
}

/// The targets of a batch (`batch × rows`): raw next-state constraints `h` (row-major),
/// `terminal` per sample and the target critic's `Q_c'(s', a')` (`batch × rows`).
pub fn cost_targets(h: &[f32], terminal: &[f32], q_next: &Matrix, gamma: f32) -> Matrix {
    let (n, rows) = q_next.shape();
    let mut y = Matrix::zeros(n, rows);
    for b in 0..n {
        let c = violation_cost(&h[b * rows..(b + 1) * rows]);
        for r in 0..rows {
            y.set(b, r, c + gamma * (1.0 - terminal[b]) * q_next.get(b, r));
        }
    }
    y
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cost_target_on_hand_examples() {
        // two samples × two rows; sample 0 violates row 1 and is terminal, sample 1 is safe
        let q = Matrix::from_vec(2, 2, vec![5.0, 5.0, 2.0, 4.0]);
        let y = cost_targets(&[-1.0, 0.5, -1.0, 0.0], &[1.0, 0.0], &q, 0.5);
        // sample 0: c = 1, terminal: y = 1; sample 1: h = 0 is not a violation: y = 0.5·Q'
        assert_eq!(y.as_slice(), &[1.0, 1.0, 1.0, 2.0]);
        assert_eq!(violation_cost(&[-0.1, 0.0]), 0.0);
        assert_eq!(violation_cost(&[-0.1, 1e-9]), 1.0);
    }
}
