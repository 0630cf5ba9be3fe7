//! The KL divergence between two diagonal Gaussians over the policy's pre-squash action
//! (the tanh squash is the same bijection for both, so it leaves the KL unchanged):
//! `KL(old ‖ new) = Σ_j log(σ_j/σ0_j) + (σ0_j² + (m0_j − m_j)²)/(2σ_j²) − ½`, averaged over
//! states: CPO's trust region (Achiam et al. 2017, eq. 10: `D̄_KL ≤ δ`). At `new = old` its
//! Hessian in `(m, log σ)` is `diag(1/σ², 2)`, the Fisher matrix CPO's conjugate gradient uses.

/// Mean over `n` states of the KL between rows of `(m0, log σ0)` and `(m, log σ)`
/// (`n × act_dim` each, row-major).
pub fn gaussian_kl(m0: &[f32], ls0: &[f32], m: &[f32], ls: &[f32], n: usize) -> f64 {
    let mut total = 0.0f64;
    for i in 0..m0.len() {
        let (s0, s) = (f64::from(ls0[i]).exp(), f64::from(ls[i]).exp());
        let dm = f64::from(m0[i]) - f64::from(m[i]);
        total += (s / s0).ln() + (s0 * s0 + dm * dm) / (2.0 * s * s) - 0.5;
    }
    total / n as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::losses::central_difference;

    #[test]
    fn kl_on_hand_examples_and_its_hessian_at_equality() {
        assert_eq!(gaussian_kl(&[0.3], &[0.1], &[0.3], &[0.1], 1), 0.0);
        // σ = σ0 = 1, m − m0 = 2: ½·4 = 2; two states average
        assert!(
            (gaussian_kl(&[0.0, 0.0], &[0.0, 0.0], &[2.0, 0.0], &[0.0, 0.0], 2) - 1.0).abs()
                < 1e-12
        );
        // second differences at equality: 1/σ² in m, 2 in log σ
        let (m0, ls0) = (0.5f64, -0.7f64);
        let f = |x: &[f64]| {
            gaussian_kl(
                &[m0 as f32],
                &[ls0 as f32],
                &[x[0] as f32],
                &[x[1] as f32],
                1,
            )
        };
        let x = [m0, ls0];
        let h = 1e-2;
        let dm = |x: &[f64]| central_difference(f, x, 0, h);
        let ds = |x: &[f64]| central_difference(f, x, 1, h);
        let hmm = central_difference(dm, &x, 0, h);
        let hss = central_difference(ds, &x, 1, h);
        assert!(
            (hmm - (-2.0 * ls0).exp()).abs() < 1e-2 * (-2.0 * ls0).exp(),
            "{hmm}"
        );
        assert!((hss - 2.0).abs() < 1e-2, "{hss}");
    }
}
