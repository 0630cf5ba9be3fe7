//! Fused loss helpers: the loss value and its gradient with respect to the prediction in one pass.

use super::matrix::Matrix;

/// Mean squared error `mean((pred − target)²)` over all elements (PyTorch `mse_loss`, mean reduction);
/// writes `d loss / d pred = 2·(pred − target)/N` into `d_pred`. The sum is taken in f64.
///
/// # Panics
/// If the shapes differ.
pub fn mse_loss(pred: &Matrix, target: &Matrix, d_pred: &mut Matrix) -> f32 {
    assert_eq!(pred.shape(), target.shape(), "mse_loss: shapes differ");
    d_pred.resize(pred.rows(), pred.cols());
    let n = pred.as_slice().len().max(1) as f32;
    let mut sum = 0.0f64;
    for ((d, &p), &t) in d_pred
        .as_mut_slice()
        .iter_mut()
        .zip(pred.as_slice())
        .zip(target.as_slice())
    {
        let e = p - t;
        sum += f64::from(e) * f64::from(e);
        *d = 2.0 * e / n;
    }
    (sum / f64::from(n)) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mse_value_and_gradient_match_central_difference() {
        let pred = Matrix::from_rows(&[[0.5, -1.0], [2.0, 0.25]]);
        let target = Matrix::from_rows(&[[0.0, 1.0], [1.5, 0.0]]);
        let mut d = Matrix::default();
        let l = mse_loss(&pred, &target, &mut d);
        assert!((l - (0.25 + 4.0 + 0.25 + 0.0625) / 4.0).abs() < 1e-7);
        let h = 1e-3f64;
        for i in 0..4 {
            let f = |delta: f64| -> f64 {
                pred.as_slice()
                    .iter()
                    .zip(target.as_slice())
                    .enumerate()
                    .map(|(j, (&p, &t))| {
                        let p = f64::from(p) + if j == i { delta } else { 0.0 };
                        (p - f64::from(t)).powi(2)
                    })
                    .sum::<f64>()
                    / 4.0
            };
            let fd = (f(h) - f(-h)) / (2.0 * h);
            assert!((fd - f64::from(d.as_slice()[i])).abs() < 1e-6);
        }
    }
}
