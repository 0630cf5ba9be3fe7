//! The DRC loss (the paper's eq. 12): the KL divergence between the Bellman-updated and the
//! current Gaussian over `Q_h`, in the DSAC form the authors' code minimises (`sg` the
//! stop-gradient, `y_b = sg(μ) + clamp(y − sg(μ), −c, c)`):
//! `L = mean over batch × rows of (μ − y)² / (2·sg(σ)²) + (sg(μ) − y_b)² / (2·σ²) + log σ`.
//!
//! The non-distributional critic of RAC and the ablations without uncertainty (the authors'
//! `distributional_qc = False`) learns `μ` alone by mean squared error
//! ([`crate::nn::mse_loss`]) with no gradient into `log σ`.

use crate::nn::Matrix;

/// One element of eq. 12: returns `(L, ∂L/∂μ, ∂L/∂log σ)`, with `log σ` the (clamped) log-std.
pub fn drc_loss_element(mu: f32, log_sigma: f32, y: f32, target_clip: f32) -> (f32, f32, f32) {
    let var = (2.0 * log_sigma).exp();
    let y_b = mu + (y - mu).clamp(-target_clip, target_clip);
    let mean_term = (mu - y) * (mu - y) / (2.0 * var); // σ under sg: only μ learns here
    let spread = (mu - y_b) * (mu - y_b); // μ under sg: only σ learns here
    let std_term = spread / (2.0 * var);
    let loss = mean_term + std_term + log_sigma;
    let d_mu = (mu - y) / var;
    let d_log_sigma = 1.0 - spread / var;
    (loss, d_mu, d_log_sigma)
}

/// Eq. 12 over a batch (mean over batch × rows) of the DRC's `mu` and clamped `log_std` against
/// the targets `y`; writes the gradients with respect to `mu` and `log_std` into `d_mu`,
/// `d_log_std`.
pub fn drc_loss(
    mu: &Matrix,
    log_std: &Matrix,
    y: &Matrix,
    target_clip: f32,
    d_mu: &mut Matrix,
    d_log_std: &mut Matrix,
) -> f32 {
    let (n, rows) = mu.shape();
    d_mu.resize(n, rows);
    d_log_std.resize(n, rows);
    let scale = 1.0 / (n * rows) as f32;
    let mut total = 0.0f64;
    for i in 0..n * rows {
        let (l, dm, ds) = drc_loss_element(
            mu.as_slice()[i],
            log_std.as_slice()[i],
            y.as_slice()[i],
            target_clip,
        );
        total += f64::from(l);
        d_mu.as_mut_slice()[i] = dm * scale;
        d_log_std.as_mut_slice()[i] = ds * scale;
    }
    (total * f64::from(scale)) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::losses::central_difference;

    #[test]
    fn element_gradients_match_finite_differences_of_the_stop_gradient_parts() {
        // ∂L/∂μ: only the mean term has μ outside sg; ∂L/∂log σ: only the spread term and log σ.
        let h = 1e-3f64;
        for &(mu, ls, y) in &[
            (0.3f32, -0.2f32, 1.1f32),
            (2.0, 0.5, -7.0),
            (-1.0, -1.5, -1.2),
        ] {
            let (_, dm, ds) = drc_loss_element(mu, ls, y, 5.0);
            let (mu, ls, y) = (f64::from(mu), f64::from(ls), f64::from(y));
            let mean_term = |m: f64| (m - y).powi(2) / (2.0 * (2.0 * ls).exp());
            let yb = mu + (y - mu).clamp(-5.0, 5.0);
            let std_term = |l: f64| (mu - yb).powi(2) / (2.0 * (2.0 * l).exp()) + l;
            let fd_m = (mean_term(mu + h) - mean_term(mu - h)) / (2.0 * h);
            let fd_s = (std_term(ls + h) - std_term(ls - h)) / (2.0 * h);
            assert!(
                (fd_m - f64::from(dm)).abs() < 1e-3 * (1.0 + fd_m.abs()),
                "{fd_m} vs {dm}"
            );
            assert!(
                (fd_s - f64::from(ds)).abs() < 1e-3 * (1.0 + fd_s.abs()),
                "{fd_s} vs {ds}"
            );
        }
        // the clamp of y − μ at ±5 caps the σ pull: y far away behaves like y = μ ± 5
        let (_, _, ds_far) = drc_loss_element(0.0, 0.0, 100.0, 5.0);
        let (_, _, ds_5) = drc_loss_element(0.0, 0.0, 5.0, 5.0);
        assert_eq!(ds_far, ds_5);
    }

    /// The batch loss is the mean of the elements, and its gradients are the central
    /// differences of its two stop-gradient parts: the mean term in μ (σ held), the spread term
    /// plus log σ in log σ (μ held).
    #[test]
    fn batch_loss_is_the_mean_of_elements_and_matches_finite_differences() {
        let mu = Matrix::from_vec(2, 2, vec![0.3, -1.0, 2.0, 0.5]);
        let ls = Matrix::from_vec(2, 2, vec![-0.2, 0.4, 0.1, -1.0]);
        let y = Matrix::from_vec(2, 2, vec![1.1, -1.3, 1.0, 0.0]);
        let (mut dm, mut ds) = (Matrix::default(), Matrix::default());
        let l = drc_loss(&mu, &ls, &y, 5.0, &mut dm, &mut ds);
        let mean: f64 = (0..4)
            .map(|i| {
                let e = drc_loss_element(mu.as_slice()[i], ls.as_slice()[i], y.as_slice()[i], 5.0);
                f64::from(e.0)
            })
            .sum::<f64>()
            / 4.0;
        assert!((f64::from(l) - mean).abs() < 1e-6);
        let (mu64, ls64, y64): (Vec<f64>, Vec<f64>, Vec<f64>) = (
            mu.as_slice().iter().map(|&v| f64::from(v)).collect(),
            ls.as_slice().iter().map(|&v| f64::from(v)).collect(),
            y.as_slice().iter().map(|&v| f64::from(v)).collect(),
        );
        let mean_part = |x: &[f64]| {
            (0..4)
                .map(|i| (x[i] - y64[i]).powi(2) / (2.0 * (2.0 * ls64[i]).exp()))
                .sum::<f64>()
                / 4.0
        };
        let std_part = |x: &[f64]| {
            (0..4)
                .map(|i| {
                    let yb = mu64[i] + (y64[i] - mu64[i]).clamp(-5.0, 5.0);
                    (mu64[i] - yb).powi(2) / (2.0 * (2.0 * x[i]).exp()) + x[i]
                })
                .sum::<f64>()
                / 4.0
        };
        for i in 0..4 {
            let fd_m = central_difference(mean_part, &mu64, i, 1e-4);
            assert!(
                (fd_m - f64::from(dm.as_slice()[i])).abs() < 1e-4,
                "μ {i}: {fd_m}"
            );
            let fd_s = central_difference(std_part, &ls64, i, 1e-4);
            assert!(
                (fd_s - f64::from(ds.as_slice()[i])).abs() < 1e-4,
                "log σ {i}: {fd_s}"
            );
        }
    }
}
