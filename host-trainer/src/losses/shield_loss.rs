//! The shield policy's loss (the paper's eq. 17): `J(π_h) = E_s[Z_β(s, a_h; π_h)]`,
//! `a_h ~ π_h(s)` reparameterised, with no entropy term: π_h minimises the certificate of its
//! own actions (the authors' `actor_safe` loss).

/// Eq. 17 over a batch of certificates `z_h = Z_β(s, a_h)`: the mean and `∂J/∂Z_h` per sample
/// (`1/n`; the chain into π_h goes through `crate::drc::z_beta_backward`).
pub fn shield_loss(z_h: &[f32]) -> (f64, Vec<f32>) {
    let n = z_h.len();
    let mean = z_h.iter().map(|&z| f64::from(z)).sum::<f64>() / n as f64;
    let inv_n = 1.0 / n as f32;
    (mean, vec![inv_n; n])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::losses::central_difference;

    #[test]
    fn shield_loss_is_the_mean_certificate_and_its_gradient_matches_finite_differences() {
        let z = [2.0f32, -4.0, 0.5, -0.5];
        let (l, d) = shield_loss(&z);
        assert_eq!(l, -0.5);
        assert_eq!(d, vec![0.25; 4]);
        let x: Vec<f64> = z.iter().map(|&v| f64::from(v)).collect();
        let f = |x: &[f64]| {
            let z: Vec<f32> = x.iter().map(|&v| v as f32).collect();
            shield_loss(&z).0
        };
        for (i, &di) in d.iter().enumerate() {
            let fd = central_difference(f, &x, i, 1e-2);
            assert!((fd - f64::from(di)).abs() < 1e-4, "sample {i}: {fd}");
        }
    }
}
