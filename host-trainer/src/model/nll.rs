//! Gaussian negative log-likelihood with learned log-variance bounds (the MBPO / PETS model loss).
//!
//! The network's last layer gives, per target dimension `j`, a mean `μ_j` and a raw log-variance `l_j`.
//! The raw value is soft-clamped into the learned bounds `[min_j, max_j]` with two softplus calls,
//! `l ← max − softplus(max − l)`, `l ← min + softplus(l − min)`, and the loss of a batch of `B` rows is
//!
//! `L = mean_{b,j} [ (μ_bj − y_bj)² · e^{−l_bj} + l_bj ]  +  w · (Σ_j max_j − Σ_j min_j)`
//!
//! (no ½ and no log 2π, as in MBPO's code; `w = 0.01` in the authors' code (host-trainer/README-trainer.md)). The bound penalty
//! keeps `max` from drifting up and `min` down, so the clamp stays meaningful.

use crate::nn::{sigmoid, softplus, Matrix};

/// The two parts of the loss.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NllParts {
    /// The NLL term (mean over rows and dimensions).
    pub nll: f32,
    /// `w · (Σ max − Σ min)`.
    pub bound_penalty: f32,
}

impl NllParts {
    /// `nll + bound_penalty`, the quantity that is minimised.
    pub fn total(&self) -> f32 {
        self.nll + self.bound_penalty
    }
}

/// Soft-clamps a raw log-variance into `[min, max]`; returns the clamped value and the two sigmoids
/// `(s1, s2)` the backward pass needs: `∂l/∂raw = s2·s1`, `∂l/∂max = s2·(1 − s1)`, `∂l/∂min = 1 − s2`.
pub fn bounded_log_var(raw: f32, max: f32, min: f32) -> (f32, f32, f32) {
    let l1 = max - softplus(max - raw);
    let l = min + softplus(l1 - min);
    (l, sigmoid(max - raw), sigmoid(l1 - min))
}

/// Learned log-variance bounds of one member and the weight of their penalty.
#[derive(Clone, Copy, Debug)]
pub struct LogVarBounds<'a> {
    /// Upper bound per target dimension.
    pub max: &'a [f32],
    /// Lower bound per target dimension.
    pub min: &'a [f32],
    /// Penalty weight `w`.
    pub weight: f32,
}

/// Loss and gradients for one member. `raw` is the network output, `B x 2D` (`[μ | raw log-var]`),
/// `target` is `B x D`. Writes `∂L/∂raw` into `d_raw` and ADDS `∂L/∂max`, `∂L/∂min` into
/// `d_bounds = (d_max, d_min)` (both length `D`). Sums are taken in f64.
///
/// # Panics
/// If the shapes disagree.
pub fn gaussian_nll(
    raw: &Matrix,
    target: &Matrix,
    bounds: LogVarBounds<'_>,
    d_raw: &mut Matrix,
    d_bounds: (&mut [f32], &mut [f32]),
) -> NllParts {
    let (max_log_var, min_log_var, bound_weight) = (bounds.max, bounds.min, bounds.weight);
    let (d_max, d_min) = d_bounds;
    let (b, d) = target.shape();
    assert_eq!(raw.shape(), (b, 2 * d), "gaussian_nll: raw must be B x 2D");
    assert!(
        max_log_var.len() == d && min_log_var.len() == d && d_max.len() == d && d_min.len() == d,
        "gaussian_nll: bounds must have D values"
    );
    d_raw.resize(b, 2 * d);
    let scale = 1.0 / (b * d).max(1) as f32;
    let mut sum = 0.0f64;
    for r in 0..b {
        let (out, y) = (raw.row(r), target.row(r));
        let dr = d_raw.row_mut(r);
        for j in 0..d {
            let (l, s1, s2) = bounded_log_var(out[d + j], max_log_var[j], min_log_var[j]);
            let inv_var = (-l).exp();
            let e = out[j] - y[j];
            let e2_inv = e * e * inv_var;
            sum += f64::from(e2_inv) + f64::from(l);
            dr[j] = 2.0 * e * inv_var * scale;
            let d_l = (1.0 - e2_inv) * scale;
            dr[d + j] = d_l * s2 * s1;
            d_max[j] += d_l * s2 * (1.0 - s1);
            d_min[j] += d_l * (1.0 - s2);
        }
    }
    let mut bound_sum = 0.0f64;
    for j in 0..d {
        d_max[j] += bound_weight;
        d_min[j] -= bound_weight;
        bound_sum += f64::from(max_log_var[j]) - f64::from(min_log_var[j]);
    }
    NllParts {
        nll: (sum * f64::from(scale)) as f32,
        bound_penalty: (f64::from(bound_weight) * bound_sum) as f32,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn softplus64(x: f64) -> f64 {
        x.exp().ln_1p()
    }

    /// The same loss in f64, for finite differences.
    fn loss64(raw: &[f64], y: &[f64], max: &[f64], min: &[f64], w: f64, b: usize, d: usize) -> f64 {
        let mut s = 0.0;
        for r in 0..b {
            for j in 0..d {
                let mu = raw[r * 2 * d + j];
                let l1 = max[j] - softplus64(max[j] - raw[r * 2 * d + d + j]);
                let l = min[j] + softplus64(l1 - min[j]);
                s += (mu - y[r * d + j]).powi(2) * (-l).exp() + l;
            }
        }
        s / (b * d) as f64 + w * (max.iter().sum::<f64>() - min.iter().sum::<f64>())
    }

    #[test]
    fn gradients_match_central_differences_in_f64() {
        let (b, d) = (3, 2);
        // Raw log-variances placed below, inside and above the bounds so every clamp regime is hit.
        let raw = Matrix::from_vec(
            b,
            2 * d,
            vec![
                0.3, -0.2, -4.0, 0.5, 1.1, 0.7, 2.5, -11.0, -0.6, 0.05, 0.0, -1.5,
            ],
        );
        let y = Matrix::from_vec(b, d, vec![0.1, 0.4, 0.9, -0.3, -1.0, 0.2]);
        let (max, min) = ([1.0f32, 0.5], [-10.0f32, -3.0]);
        let w = 0.01;
        let mut d_raw = Matrix::default();
        let (mut d_max, mut d_min) = (vec![0.0; d], vec![0.0; d]);
        let parts = gaussian_nll(
            &raw,
            &y,
            LogVarBounds {
                max: &max,
                min: &min,
                weight: w,
            },
            &mut d_raw,
            (&mut d_max, &mut d_min),
        );
        let raw64: Vec<f64> = raw.as_slice().iter().map(|&v| f64::from(v)).collect();
        let y64: Vec<f64> = y.as_slice().iter().map(|&v| f64::from(v)).collect();
        let max64: Vec<f64> = max.iter().map(|&v| f64::from(v)).collect();
        let min64: Vec<f64> = min.iter().map(|&v| f64::from(v)).collect();
        let w64 = f64::from(w);
        let base = loss64(&raw64, &y64, &max64, &min64, w64, b, d);
        assert!((f64::from(parts.total()) - base).abs() < 1e-5 * base.abs().max(1.0));
        let h = 1e-6;
        let tol = |an: f32, fd: f64| (f64::from(an) - fd).abs() < 1e-5 + 1e-4 * fd.abs();
        for i in 0..raw64.len() {
            let mut p = raw64.clone();
            p[i] += h;
            let up = loss64(&p, &y64, &max64, &min64, w64, b, d);
            p[i] -= 2.0 * h;
            let down = loss64(&p, &y64, &max64, &min64, w64, b, d);
            let fd = (up - down) / (2.0 * h);
            assert!(
                tol(d_raw.as_slice()[i], fd),
                "d_raw[{i}] {} vs {fd}",
                d_raw.as_slice()[i]
            );
        }
        for j in 0..d {
            for (which, grad) in [(0, &d_max), (1, &d_min)] {
                let (mut mx, mut mn) = (max64.clone(), min64.clone());
                let v = if which == 0 { &mut mx } else { &mut mn };
                v[j] += h;
                let up = loss64(&raw64, &y64, &mx, &mn, w64, b, d);
                let v = if which == 0 { &mut mx } else { &mut mn };
                v[j] -= 2.0 * h;
                let down = loss64(&raw64, &y64, &mx, &mn, w64, b, d);
                let fd = (up - down) / (2.0 * h);
                assert!(tol(grad[j], fd), "bound {which} [{j}]: {} vs {fd}", grad[j]);
            }
        }
    }

    #[test]
    fn clamp_stays_inside_the_bounds() {
        for raw in [-100.0, -10.0, -3.0, 0.0, 0.9, 5.0, 100.0] {
            let (l, _, _) = bounded_log_var(raw, 1.0, -10.0);
            // The second softplus may overshoot max by softplus(min − max) = e^{−11} ≈ 1.7e-5.
            assert!((-10.0..=1.0 + 2e-5).contains(&l), "{raw} -> {l}");
        }
        // Far inside the bounds the clamp is (nearly) the identity.
        let (l, _, _) = bounded_log_var(-4.0, 1.0, -10.0);
        assert!((l + 4.0).abs() < 0.01);
    }
}
