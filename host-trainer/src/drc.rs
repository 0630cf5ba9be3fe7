//! The distributional reachability certificate (DRC): a Gaussian `N(μ(s,a), σ(s,a)²)` over the
//! reachability value `Q_h` per constraint row (paper eq. 7, 12, 13; the authors' code (host-trainer/README-trainer.md),
//! "DRC critic"); its Bellman target (eq. 5) and its DSAC-style loss (eq. 12) are in
//! `crate::losses::{drc_target, drc_loss}` (re-exported here).
//!
//! Network (the bundle layout of the bundle format (shield-core/README.md)): trunk on `[s, a]` with 2 × hidden ReLU, then a
//! mean head and a log-σ head, each one hidden ReLU layer + a linear layer to `rows` outputs;
//! log σ soft-clamped into `[log_std_min, log_std_max]` with two softplus calls.
//!
//! The maths lives in small pure functions (tested on hand examples and against finite
//! differences); the network wrapper only wires them to [`Mlp`]s.

pub use crate::losses::drc_loss::drc_loss_element;
pub use crate::losses::drc_target::{reachability_target, scale_constraint, target_sample};
use crate::nn::{sigmoid, Activation, Matrix, Mlp, MlpCache, MlpGrads};
use rand::Rng;
use serde::{Deserialize, Serialize};
use shield_core::rules;

// ---------------------------------------------------------------- pure maths

/// `Φ(x)`, the standard normal CDF.
pub fn normal_cdf(x: f64) -> f64 {
    0.5 * libm::erfc(-x / std::f64::consts::SQRT_2)
}

/// `Φ⁻¹(p)`, the standard normal quantile, for `p ∈ (0, 1)` (β → `phi_inv_beta`, eq. 13).
///
/// Acklam's rational approximation (relative error < 1.2e-9) refined by one Halley step on
/// `Φ(x) − p`, which brings it to double precision. Returns ±∞ at 0 and 1, NaN outside.
pub fn normal_quantile(p: f64) -> f64 {
    if !(0.0..=1.0).contains(&p) || p.is_nan() {
        return f64::NAN;
    }
    if p == 0.0 {
        return f64::NEG_INFINITY;
    }
    if p == 1.0 {
        return f64::INFINITY;
    }
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.38357751867269e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    let p_low = 0.02425;
    let x = if p < p_low {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - p_low {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        let q = (-2.0 * (1.0 - p).ln()).sqrt();
        -(((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    // One Halley step: e = Φ(x) − p, u = e·√(2π)·exp(x²/2).
    let e = normal_cdf(x) - p;
    let u = e * (2.0 * std::f64::consts::PI).sqrt() * (x * x / 2.0).exp();
    x - u / (1.0 + x * u / 2.0)
}

/// Soft clamp of a raw log σ into `[min, max]`: the device's rule
/// ([`shield_core::rules::soft_clamp`], so training and certificate see the same bits), with its
/// derivative with respect to the raw input, `σ(u − min)·σ(max − raw)` (`σ` the logistic
/// function, `u` the upper half of the clamp).
pub fn soft_clamp(raw: f32, min: f32, max: f32) -> (f32, f32) {
    let upper = rules::soft_clamp_upper(raw, max);
    let value = rules::soft_clamp(raw, min, max);
    (value, sigmoid(upper - min) * sigmoid(max - raw))
}

// ---------------------------------------------------------------- network

/// The DRC network: trunk + mean head + log-σ head (see the module doc).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Drc {
    /// `[s, a]` → 2 × hidden ReLU.
    pub trunk: Mlp,
    /// hidden → hidden ReLU → rows (μ).
    pub mu_head: Mlp,
    /// hidden → hidden ReLU → rows (raw log σ, soft-clamped after).
    pub log_std_head: Mlp,
    /// Soft-clamp lower bound.
    pub log_std_min: f32,
    /// Soft-clamp upper bound.
    pub log_std_max: f32,
}

/// Forward results and backward scratch of one DRC use.
#[derive(Clone, Debug, Default)]
pub struct DrcCache {
    trunk: MlpCache,
    mu_c: MlpCache,
    ls_c: MlpCache,
    /// `batch × rows` means.
    pub mu: Matrix,
    /// `batch × rows` clamped log σ.
    pub log_std: Matrix,
    d_clamp: Matrix,
    d_raw: Matrix,
    d_features: Matrix,
}

/// Gradients of the three parts, in [`Drc::params`] order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DrcGrads {
    /// Trunk gradients.
    pub trunk: MlpGrads,
    /// Mean head gradients.
    pub mu_head: MlpGrads,
    /// Log-σ head gradients.
    pub log_std_head: MlpGrads,
}

impl DrcGrads {
    /// Zero all.
    pub fn zero(&mut self) {
        self.trunk.zero();
        self.mu_head.zero();
        self.log_std_head.zero();
    }
    /// All gradient tensors (same order as [`Drc::params`]).
    pub fn tensors(&self) -> Vec<&[f32]> {
        let mut v = self.trunk.tensors();
        v.extend(self.mu_head.tensors());
        v.extend(self.log_std_head.tensors());
        v
    }
    /// All gradient tensors, mutable.
    pub fn tensors_mut(&mut self) -> Vec<&mut [f32]> {
        let mut v = self.trunk.tensors_mut();
        v.extend(self.mu_head.tensors_mut());
        v.extend(self.log_std_head.tensors_mut());
        v
    }
}

impl Drc {
    /// A freshly initialised DRC on inputs of width `input` (obs + act).
    pub fn new<R: Rng + ?Sized>(
        input: usize,
        hidden: usize,
        rows: usize,
        log_std_min: f32,
        log_std_max: f32,
        rng: &mut R,
    ) -> Drc {
        Drc {
            trunk: Mlp::new(
                &[input, hidden, hidden],
                Activation::Relu,
                Activation::Relu,
                rng,
            ),
            mu_head: Mlp::new(
                &[hidden, hidden, rows],
                Activation::Relu,
                Activation::Identity,
                rng,
            ),
            log_std_head: Mlp::new(
                &[hidden, hidden, rows],
                Activation::Relu,
                Activation::Identity,
                rng,
            ),
            log_std_min,
            log_std_max,
        }
    }

    /// Constraint rows.
    pub fn rows(&self) -> usize {
        self.mu_head.outputs()
    }

    /// Forward on `x = [s, a]`; fills `cache.mu` and `cache.log_std`.
    pub fn forward(&self, x: &Matrix, cache: &mut DrcCache) {
        let features = self.trunk.forward(x, &mut cache.trunk);
        let mu = self.mu_head.forward(features, &mut cache.mu_c);
        cache.mu.copy_from(mu);
        let raw = self.log_std_head.forward(features, &mut cache.ls_c);
        cache.log_std.resize(raw.rows(), raw.cols());
        cache.d_clamp.resize(raw.rows(), raw.cols());
        for ((o, d), &r) in cache
            .log_std
            .as_mut_slice()
            .iter_mut()
            .zip(cache.d_clamp.as_mut_slice())
            .zip(raw.as_slice())
        {
            (*o, *d) = soft_clamp(r, self.log_std_min, self.log_std_max);
        }
    }

    /// Backward from `∂L/∂μ` and `∂L/∂log σ` (clamped) of the last forward with `cache`; adds
    /// parameter gradients into `grads` when given, and returns `∂L/∂[s, a]`.
    pub fn backward<'c>(
        &self,
        cache: &'c mut DrcCache,
        d_mu: &Matrix,
        d_log_std: &Matrix,
        grads: Option<&mut DrcGrads>,
    ) -> &'c Matrix {
        cache.d_raw.resize(d_log_std.rows(), d_log_std.cols());
        for ((o, &d), &c) in cache
            .d_raw
            .as_mut_slice()
            .iter_mut()
            .zip(d_log_std.as_slice())
            .zip(cache.d_clamp.as_slice())
        {
            *o = d * c;
        }
        match grads {
            Some(g) => {
                let d1 = self.mu_head.backward(&mut cache.mu_c, d_mu, &mut g.mu_head);
                cache.d_features.copy_from(d1);
                let d2 =
                    self.log_std_head
                        .backward(&mut cache.ls_c, &cache.d_raw, &mut g.log_std_head);
                add_into(&mut cache.d_features, d2);
                self.trunk
                    .backward(&mut cache.trunk, &cache.d_features, &mut g.trunk)
            }
            None => {
                let d1 = self.mu_head.backward_input(&mut cache.mu_c, d_mu);
                cache.d_features.copy_from(d1);
                let d2 = self
                    .log_std_head
                    .backward_input(&mut cache.ls_c, &cache.d_raw);
                add_into(&mut cache.d_features, d2);
                self.trunk
                    .backward_input(&mut cache.trunk, &cache.d_features)
            }
        }
    }

    /// Zeroed gradients.
    pub fn zero_grads(&self) -> DrcGrads {
        DrcGrads {
            trunk: self.trunk.zero_grads(),
            mu_head: self.mu_head.zero_grads(),
            log_std_head: self.log_std_head.zero_grads(),
        }
    }

    /// All parameter tensors: trunk, mean head, log-σ head.
    pub fn params(&self) -> Vec<&[f32]> {
        let mut v = self.trunk.params();
        v.extend(self.mu_head.params());
        v.extend(self.log_std_head.params());
        v
    }

    /// All parameter tensors, mutable.
    pub fn params_mut(&mut self) -> Vec<&mut [f32]> {
        let mut v = self.trunk.params_mut();
        v.extend(self.mu_head.params_mut());
        v.extend(self.log_std_head.params_mut());
        v
    }

    /// Polyak-average `self ← τ·source + (1−τ)·self` (target network).
    pub fn polyak_from(&mut self, source: &Drc, tau: f32) {
        self.trunk.polyak_from(&source.trunk, tau);
        self.mu_head.polyak_from(&source.mu_head, tau);
        self.log_std_head.polyak_from(&source.log_std_head, tau);
    }
}

fn add_into(acc: &mut Matrix, x: &Matrix) {
    for (a, &b) in acc.as_mut_slice().iter_mut().zip(x.as_slice()) {
        *a += b;
    }
}

/// Eq. 12 on the cache's μ and clamped log σ ([`crate::losses::drc_loss::drc_loss`]).
pub fn drc_loss(
    cache: &DrcCache,
    y: &Matrix,
    target_clip: f32,
    d_mu: &mut Matrix,
    d_log_std: &mut Matrix,
) -> f32 {
    crate::losses::drc_loss::drc_loss(&cache.mu, &cache.log_std, y, target_clip, d_mu, d_log_std)
}

/// `Z_β` per sample of the cache (max over rows of `μ + Φ⁻¹(β)·σ`, eq. 13:
/// [`shield_core::rules::z_beta_rows`], the device's rule, NaN rows included), and the gradient of `mean_b Z_β` written into
/// `d_mu`, `d_log_std` (one-hot on the arg-max row: `1/n` into μ, `Φ⁻¹(β)·σ/n` into log σ),
/// each scaled by `weights[b]` when given. Returns the per-sample `Z_β`.
pub fn z_beta_batch(
    cache: &DrcCache,
    phi_inv_beta: f32,
    weights: Option<&[f32]>,
    d_mu: &mut Matrix,
    d_log_std: &mut Matrix,
) -> Vec<f32> {
    let (z, rows) = z_beta_values(cache, phi_inv_beta);
    let inv_n = 1.0 / z.len() as f32;
    let d_z: Vec<f32> = (0..z.len())
        .map(|b| weights.map_or(1.0, |w| w[b]) * inv_n)
        .collect();
    z_beta_backward(cache, phi_inv_beta, &rows, &d_z, d_mu, d_log_std);
    z
}

/// `Z_β` per sample of the cache (eq. 13) and the arg-max row of each.
pub fn z_beta_values(cache: &DrcCache, phi_inv_beta: f32) -> (Vec<f32>, Vec<usize>) {
    let n = cache.mu.rows();
    (0..n)
        .map(|b| rules::z_beta_rows(cache.mu.row(b), cache.log_std.row(b), phi_inv_beta))
        .unzip()
}

/// The chain rule of eq. 13: from `∂L/∂Z_β` per sample (`d_z`) and each sample's arg-max row
/// (`rows`, from [`z_beta_values`]) to `∂L/∂μ` (`d_z` on that row) and `∂L/∂log σ`
/// (`d_z·Φ⁻¹(β)·σ` there), zero elsewhere.
pub fn z_beta_backward(
    cache: &DrcCache,
    phi_inv_beta: f32,
    rows: &[usize],
    d_z: &[f32],
    d_mu: &mut Matrix,
    d_log_std: &mut Matrix,
) {
    let (n, cols) = cache.mu.shape();
    d_mu.resize(n, cols);
    d_log_std.resize(n, cols);
    d_mu.fill(0.0);
    d_log_std.fill(0.0);
    for (b, (&r, &w)) in rows.iter().zip(d_z).enumerate() {
        d_mu.set(b, r, w);
        d_log_std.set(
            b,
            r,
            w * phi_inv_beta * rules::sigma(cache.log_std.get(b, r)),
        );
    }
}

/// Test helper shared by the finite-difference tests: add `delta` to parameter `idx` of `net`
/// (flat index over its tensors in `params()` order).
#[cfg(test)]
pub(crate) fn bump_param(net: &mut Mlp, idx: usize, delta: f32) {
    let mut off = idx;
    for t in net.params_mut() {
        if off < t.len() {
            t[off] += delta;
            return;
        }
        off -= t.len();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantile_matches_known_values_and_inverts_cdf() {
        assert!((normal_quantile(0.5)).abs() < 1e-12);
        assert!((normal_quantile(0.975) - 1.959963984540054).abs() < 1e-9);
        assert!((normal_quantile(0.8413447460685429) - 1.0).abs() < 1e-9);
        assert!((normal_quantile(0.9772498680518208) - 2.0).abs() < 1e-9);
        assert!((normal_quantile(1e-6) + 4.753424308822899).abs() < 1e-7);
        for i in 1..100 {
            let p = i as f64 / 100.0;
            assert!(
                (normal_cdf(normal_quantile(p)) - p).abs() < 1e-12,
                "p = {p}"
            );
        }
        assert!(normal_quantile(1.5).is_nan());
        assert_eq!(normal_quantile(0.0), f64::NEG_INFINITY);
    }

    #[test]
    fn soft_clamp_stays_inside_and_is_near_identity_in_the_middle() {
        for raw in [-100.0f32, -5.0, -4.0, 0.0, 3.9, 4.0, 50.0] {
            let (v, d) = soft_clamp(raw, -4.0, 4.0);
            // the formula's exact range: [min, max + softplus(min − max)] (≈ max + 3.4e-4)
            assert!(
                (-4.0..=4.0 + rules::softplus(-8.0) + 1e-6).contains(&v),
                "{raw} -> {v}"
            );
            assert!((0.0..=1.0).contains(&d));
        }
        let (v, d) = soft_clamp(0.0, -4.0, 4.0);
        assert!((v - 0.0).abs() < 0.04 && d > 0.96);
        // derivative against central differences
        for raw in [-4.5f32, -1.0, 2.0, 4.2] {
            let h = 1e-2;
            let fd =
                (soft_clamp(raw + h, -4.0, 4.0).0 - soft_clamp(raw - h, -4.0, 4.0).0) / (2.0 * h);
            assert!((fd - soft_clamp(raw, -4.0, 4.0).1).abs() < 1e-3);
        }
    }

    #[test]
    fn z_beta_is_the_max_over_rows() {
        let (z, r) = rules::z_beta_rows(&[0.0, 1.0, -1.0], &[0.0, -10.0, 1.0], 2.0);
        // rows: 0 + 2·1 = 2, 1 + 2·e^-10 ≈ 1, −1 + 2e ≈ 4.44
        assert_eq!(r, 2);
        assert!((z - (-1.0 + 2.0 * 1f32.exp())).abs() < 1e-6);
    }

    fn network_loss(drc: &Drc, x: &Matrix, y: &Matrix) -> f64 {
        let mut c = DrcCache::default();
        drc.forward(x, &mut c);
        let (mut dm, mut ds) = (Matrix::default(), Matrix::default());
        f64::from(drc_loss(&c, y, 5.0, &mut dm, &mut ds))
    }

    #[test]
    fn network_input_gradient_of_z_beta_matches_finite_differences() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let drc = Drc::new(3, 16, 2, -4.0, 4.0, &mut rng);
        let x = Matrix::from_vec(2, 3, vec![0.1, -0.4, 0.7, 0.5, 0.2, -0.3]);
        let z_of = |x: &Matrix| {
            let mut c = DrcCache::default();
            drc.forward(x, &mut c);
            let (mut a, mut b) = (Matrix::default(), Matrix::default());
            z_beta_batch(&c, 2.0, None, &mut a, &mut b)
                .iter()
                .map(|&z| f64::from(z))
                .sum::<f64>()
                / 2.0
        };
        let mut c = DrcCache::default();
        drc.forward(&x, &mut c);
        let (mut dm, mut ds) = (Matrix::default(), Matrix::default());
        z_beta_batch(&c, 2.0, None, &mut dm, &mut ds);
        let dx = drc.backward(&mut c, &dm, &ds, None).clone();
        for i in 0..6 {
            let mut xp = x.clone();
            let mut xm = x.clone();
            xp.as_mut_slice()[i] += 1e-3;
            xm.as_mut_slice()[i] -= 1e-3;
            let fd = (z_of(&xp) - z_of(&xm)) / 2e-3;
            assert!(
                (fd - f64::from(dx.as_slice()[i])).abs() < 2e-3,
                "input {i}: {fd} vs {}",
                dx.as_slice()[i]
            );
        }
        // the loss is finite on the same network
        let y = Matrix::from_vec(2, 2, vec![1.0, -1.0, 0.0, 2.0]);
        assert!(network_loss(&drc, &x, &y).is_finite());
    }

    #[test]
    fn network_parameter_gradient_of_mean_term_matches_finite_differences() {
        // Freeze σ (the gradient into log σ is zeroed), so the loss's μ-part is an ordinary
        // function of the mean-head parameters: L(θ) = mean (μ_θ − y)²/(2σ²) + const.
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let drc = Drc::new(3, 8, 2, -4.0, 4.0, &mut rng);
        let x = Matrix::from_vec(2, 3, vec![0.3, -0.1, 0.9, -0.6, 0.4, 0.2]);
        let y = Matrix::from_vec(2, 2, vec![0.5, -0.5, 1.0, 0.0]);
        let mean_loss = |d: &Drc| {
            let mut c = DrcCache::default();
            d.forward(&x, &mut c);
            let mut total = 0.0;
            for i in 0..4 {
                let var = (2.0 * f64::from(c.log_std.as_slice()[i])).exp();
                total += (f64::from(c.mu.as_slice()[i]) - f64::from(y.as_slice()[i])).powi(2)
                    / (2.0 * var);
            }
            total / 4.0
        };
        let mut c = DrcCache::default();
        drc.forward(&x, &mut c);
        let (mut dm, mut ds) = (Matrix::default(), Matrix::default());
        drc_loss(&c, &y, 5.0, &mut dm, &mut ds);
        ds.fill(0.0);
        let mut g = drc.zero_grads();
        drc.backward(&mut c, &dm, &ds, Some(&mut g));
        let grads: Vec<f32> = g.mu_head.tensors().concat();
        let mut probe = drc.clone();
        let n = probe
            .mu_head
            .params()
            .iter()
            .map(|p| p.len())
            .sum::<usize>();
        for k in (0..n).step_by(7) {
            let get = |d: &mut Drc, delta: f32| bump_param(&mut d.mu_head, k, delta);
            get(&mut probe, 1e-3);
            let lp = mean_loss(&probe);
            get(&mut probe, -2e-3);
            let lm = mean_loss(&probe);
            get(&mut probe, 1e-3);
            let fd = (lp - lm) / 2e-3;
            assert!(
                (fd - f64::from(grads[k])).abs() < 2e-3 * (1.0 + fd.abs()),
                "param {k}: {fd} vs {}",
                grads[k]
            );
        }
    }
}
