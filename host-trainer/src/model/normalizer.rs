//! Per-column standardisation `(x − mean) / std`, fitted on the model's training rows.

use crate::nn::Matrix;
use serde::{Deserialize, Serialize};

/// Column means and standard deviations. A column whose std is below `1e-6` (e.g. a constant input)
/// gets std 1, so it is shifted but not blown up (as MBPO's scaler does).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    /// Column means.
    pub mean: Vec<f32>,
    /// Column standard deviations (never below `1e-6`).
    pub std: Vec<f32>,
}

impl Normalizer {
    /// The identity transform for `dim` columns.
    pub fn identity(dim: usize) -> Self {
        Normalizer {
            mean: vec![0.0; dim],
            std: vec![1.0; dim],
        }
    }

    /// Fits mean and (population) std over the given rows of `data`, accumulating in f64.
    pub fn fit(data: &Matrix, rows: &[usize]) -> Self {
        let dim = data.cols();
        let n = rows.len().max(1) as f64;
        let mut mean = vec![0.0f64; dim];
        for &r in rows {
            mean.iter_mut()
                .zip(data.row(r))
                .for_each(|(m, &v)| *m += f64::from(v));
        }
        mean.iter_mut().for_each(|m| *m /= n);
        let mut var = vec![0.0f64; dim];
        for &r in rows {
            var.iter_mut()
                .zip(data.row(r).iter().zip(&mean))
                .for_each(|(s, (&v, &m))| *s += (f64::from(v) - m).powi(2));
        }
        Normalizer {
            mean: mean.iter().map(|&m| m as f32).collect(),
            std: var
                .iter()
                .map(|&s| {
                    let sd = (s / n).sqrt();
                    if sd < 1e-6 {
                        1.0
                    } else {
                        sd as f32
                    }
                })
                .collect(),
        }
    }

    /// Number of columns.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Standardises `x` in place.
    ///
    /// # Panics
    /// If the column count differs.
    pub fn normalize(&self, x: &mut Matrix) {
        assert_eq!(x.cols(), self.dim(), "Normalizer: column count differs");
        for r in 0..x.rows() {
            x.row_mut(r)
                .iter_mut()
                .zip(self.mean.iter().zip(&self.std))
                .for_each(|(v, (&m, &s))| *v = (*v - m) / s);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_standardises_and_keeps_constant_columns_finite() {
        let data = Matrix::from_rows(&[[1.0, 5.0], [3.0, 5.0], [5.0, 5.0], [100.0, 0.0]]);
        let n = Normalizer::fit(&data, &[0, 1, 2]);
        assert_eq!(n.mean, vec![3.0, 5.0]);
        assert!((n.std[0] - (8.0f32 / 3.0).sqrt()).abs() < 1e-6);
        assert_eq!(n.std[1], 1.0);
        let mut x = Matrix::from_rows(&[[3.0, 6.0]]);
        n.normalize(&mut x);
        assert_eq!(x.as_slice(), &[0.0, 1.0]);
    }
}
