//! The main policy's loss (the paper's eq. 19), with the state-wise multiplier held fixed:
//! `J(π) = E_s[α·log π(a|s) − Q(s, a) + λ(s)·Z_β(s, a; π_h)]`, `a ~ π(s)` reparameterised.
//!
//! Without the penalty it is SAC's actor loss (Haarnoja et al. 2018, eq. 7; MBPO, SMBPO). The
//! same form, with other constraint values in place of `Z_β`, is the actor loss of the
//! Lagrangian baselines: SAC-Lagrangian (Ha et al. 2020, eq. 8: a scalar λ times the expected
//! cost critic `Q_c(s, a)`), CSC (its conservative `Q_c`) and RAC (Yu et al. 2022, eq. 13: λ(s)
//! times the reachability critic).

/// Value and gradients of eq. 19 with respect to its inputs, per sample.
#[derive(Clone, Debug, PartialEq)]
pub struct ActorLoss {
    /// The batch mean.
    pub value: f64,
    /// `∂J/∂Q(s, a)` per sample (`−1/n`).
    pub d_q: Vec<f32>,
    /// `∂J/∂log π(a|s)` per sample (`α/n`).
    pub d_log_prob: Vec<f32>,
    /// `∂J/∂Z(s, a)` per sample (`λ/n`; empty without a penalty).
    pub d_constraint: Vec<f32>,
}

/// Eq. 19 for `alpha`, `log_prob = log π(a|s)`, `q = Q(s, a)` and, when given, the penalty's
/// multipliers `λ` and constraint values `Z(s, a)`.
pub fn actor_loss(
    alpha: f32,
    log_prob: &[f32],
    q: &[f32],
    penalty: Option<(&[f32], &[f32])>,
) -> ActorLoss {
    let n = q.len();
    let inv_n = 1.0 / n as f32;
    let mut value = 0.0f64;
    for b in 0..n {
        value += f64::from(alpha * log_prob[b] - q[b]);
    }
    value /= n as f64;
    let mut d_constraint = Vec::new();
    if let Some((lambda, z)) = penalty {
        let sum: f64 = (0..n).map(|b| f64::from(lambda[b] * z[b])).sum::<f64>() / n as f64;
        value += sum; // + mean λ(s)·Z(s, a)
        d_constraint = lambda.iter().map(|&l| l * inv_n).collect();
    }
    ActorLoss {
        value,
        d_q: vec![-inv_n; n],
        d_log_prob: vec![alpha * inv_n; n],
        d_constraint,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::losses::central_difference;

    #[test]
    fn value_on_a_hand_example_and_gradients_match_finite_differences() {
        let (alpha, lp, q, lam, z) = (
            0.5f32,
            [-1.0f32, 2.0],
            [3.0f32, -1.0],
            [2.0f32, 0.0],
            [0.5f32, 7.0],
        );
        let l = actor_loss(alpha, &lp, &q, Some((&lam, &z)));
        // mean(0.5·(−1) − 3, 0.5·2 + 1) + mean(2·0.5, 0·7) = (−3.5 + 2)/2 + 0.5 = −0.25
        assert_eq!(l.value, -0.25);
        assert_eq!(actor_loss(alpha, &lp, &q, None).value, -0.75);
        // x = [log π_0, log π_1, Q_0, Q_1, Z_0, Z_1]
        let f = |x: &[f64]| {
            let f32s =
                |r: std::ops::Range<usize>| x[r].iter().map(|&v| v as f32).collect::<Vec<_>>();
            actor_loss(alpha, &f32s(0..2), &f32s(2..4), Some((&lam, &f32s(4..6)))).value
        };
        let x = [-1.0, 2.0, 3.0, -1.0, 0.5, 7.0];
        let analytic: Vec<f32> = [l.d_log_prob, l.d_q, l.d_constraint].concat();
        for (i, &a) in analytic.iter().enumerate() {
            let fd = central_difference(f, &x, i, 1e-2);
            assert!((fd - f64::from(a)).abs() < 1e-4, "input {i}: {fd} vs {a}");
        }
    }
}
