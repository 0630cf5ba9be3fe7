//! The scalar rules the trainer and the device share: the soft clamp of log σ, one row's
//! β-quantile, the max over constraint rows, and the threshold test of the filter (the training
//! switch is its negation).
//!
//! They are defined once, here, so that what the trainer optimises and what the device certifies
//! are the same function bit for bit: host-trainer calls these per element on its batches, and
//! [`crate::certificate::combine`] and [`crate::filter`] call them on the device. All
//! transcendental functions are `libm` (a musl port), which gives the same bits on every target.

/// `softplus(x) = ln(1 + eˣ)`, in the overflow-free form `max(x, 0) + ln(1 + e^{−|x|})`
/// (`max` as [`crate::fmlp::relu`]). The textbook `log1p(exp(x))` differs from it in the last
/// bits, which the soft clamp carries into the certificate.
#[inline]
pub fn softplus(x: f32) -> f32 {
    crate::fmlp::relu(x) + libm::log1pf(libm::expf(-x.abs()))
}

/// The first half of [`soft_clamp`]: the raw log σ pressed under `max`, `max − softplus(max − l)`.
/// Exposed for the trainer, whose derivative of the clamp needs this intermediate.
#[inline]
pub fn soft_clamp_upper(l: f32, max: f32) -> f32 {
    max - softplus(max - l)
}

/// The two-softplus soft clamp of log σ into `[min, max]` (smooth, 1-Lipschitz, order as in the
/// authors' code: upper bound first): `u = max − softplus(max − l)`, then `min + softplus(u − min)`.
#[inline]
pub fn soft_clamp(l: f32, min: f32, max: f32) -> f32 {
    min + softplus(soft_clamp_upper(l, max) - min)
}

/// `σ = exp(l)` of a soft-clamped log σ.
#[inline]
pub fn sigma(log_sigma: f32) -> f32 {
    libm::expf(log_sigma)
}

/// One constraint row's β-quantile `μ + Φ⁻¹(β)·σ`, from the soft-clamped log σ.
#[inline]
pub fn row_quantile(mu: f32, log_sigma: f32, phi_inv_beta: f32) -> f32 {
    mu + phi_inv_beta * sigma(log_sigma)
}

/// The max over rows of per-row values, and the row that attains it (the first such row; the
/// row a gradient of the max flows into). A NaN row makes the result NaN (the first NaN row is
/// returned), so a NaN certificate never passes a threshold. No rows: `(−∞, 0)`.
#[inline]
pub fn max_rows(rows: impl IntoIterator<Item = f32>) -> (f32, usize) {
    let mut best = (f32::NEG_INFINITY, 0);
    for (r, z) in rows.into_iter().enumerate() {
        if !best.0.is_nan() && (z.is_nan() || z > best.0) {
            best = (z, r);
        }
    }
    best
}

/// `Z_β = max_rows μ + Φ⁻¹(β)·σ` (paper eq. 13) from the means and the soft-clamped log σ of the
/// rows (the shorter slice sets the row count), with the attaining row ([`max_rows`]).
#[inline]
pub fn z_beta_rows(mu: &[f32], log_sigma: &[f32], phi_inv_beta: f32) -> (f32, usize) {
    max_rows(
        mu.iter()
            .zip(log_sigma)
            .map(|(m, l)| row_quantile(*m, *l, phi_inv_beta)),
    )
}

/// Whether a certificate passes: `z + margin <= threshold` (false for NaN). The Eval line search
/// accepts the first candidate that passes.
#[inline]
pub fn passes(z_beta: f32, margin: f32, threshold: f32) -> bool {
    z_beta + margin <= threshold
}

/// The training switch: whether the shield action replaces the proposed one, i.e. the
/// certificate does not [`pass`](passes) the train threshold (true for a NaN certificate).
#[inline]
pub fn train_switch(z_beta: f32, margin: f32, train_threshold: f32) -> bool {
    !passes(z_beta, margin, train_threshold)
}
