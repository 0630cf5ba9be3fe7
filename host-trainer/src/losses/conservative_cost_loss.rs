//! CSC's conservative term on the cost critic (Bharadhwaj et al. 2021, "Conservative Safety
//! Critics for Exploration", eq. 2): beside the Bellman error,
//! `α_c·(E_{s,a~D}[Q_c(s, a)] − E_{s~D, a~π}[Q_c(s, a)])`, which pushes the cost estimate up on
//! the policy's actions and down on the data's, so `Q_c` over-estimates the policy's cost
//! (the CQL regulariser of Kumar et al. 2020 with the sign turned for a cost).

use crate::nn::Matrix;

/// The term over a batch (means over batch × rows of the critic's values at the data actions
/// `q_data` and at the policy's actions `q_pi`) and its gradients with respect to both.
pub fn conservative_cost_loss(
    q_data: &Matrix,
    q_pi: &Matrix,
    weight: f32,
    d_data: &mut Matrix,
    d_pi: &mut Matrix,
) -> f32 {
    let (n, rows) = q_data.shape();
    let len = (n * rows) as f32;
    d_data.resize(n, rows);
    d_pi.resize(n, rows);
    d_data.fill(weight / len);
    d_pi.fill(-weight / len);
    let sum = |m: &Matrix| m.as_slice().iter().map(|&v| f64::from(v)).sum::<f64>();
    (f64::from(weight) * (sum(q_data) - sum(q_pi)) / f64::from(len)) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::losses::central_difference;

    #[test]
    fn value_on_a_hand_example_and_gradients_match_finite_differences() {
        let qd = Matrix::from_vec(2, 1, vec![1.0, 3.0]);
        let qp = Matrix::from_vec(2, 1, vec![0.0, 2.0]);
        let (mut dd, mut dp) = (Matrix::default(), Matrix::default());
        // 0.5·(mean(1, 3) − mean(0, 2)) = 0.5
        assert_eq!(conservative_cost_loss(&qd, &qp, 0.5, &mut dd, &mut dp), 0.5);
        let f = |x: &[f64]| {
            let m = |a: f64, b: f64| Matrix::from_vec(2, 1, vec![a as f32, b as f32]);
            let (mut a, mut b) = (Matrix::default(), Matrix::default());
            f64::from(conservative_cost_loss(
                &m(x[0], x[1]),
                &m(x[2], x[3]),
                0.5,
                &mut a,
                &mut b,
            ))
        };
        let x = [1.0, 3.0, 0.0, 2.0];
        let analytic: Vec<f32> = [dd.as_slice(), dp.as_slice()].concat();
        for (i, &a) in analytic.iter().enumerate() {
            let fd = central_difference(f, &x, i, 1e-2);
            assert!((fd - f64::from(a)).abs() < 1e-4, "input {i}: {fd} vs {a}");
        }
    }
}
