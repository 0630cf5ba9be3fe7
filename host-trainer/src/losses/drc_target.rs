//! The reachability Bellman target of the DRC (the paper's eq. 5, sampled as in eq. 7): the
//! constraint of the next state, scaled as the authors scale it, and the target DRC's sample
//! `ζ' = μ' + clamp(ε)·σ'` at `(s', a'_h ~ π_h(s'))` (DRPO; `a' ~ π(s')` for the
//! `drpo-pi-constraint` ablation and RAC), or its mean `ζ' = μ'` for the non-distributional
//! critic of the ablations and RAC (the authors' `distributional_qc = False`).

use crate::nn::Matrix;

/// Scale a raw constraint value as the authors do: `h·constraint_scale`, plus
/// `constraint_offset` where `h > 0` (so a violation is clearly positive).
pub fn scale_constraint(h: f32, scale: f32, offset: f32) -> f32 {
    let s = h * scale;
    if h > 0.0 {
        s + offset
    } else {
        s
    }
}

/// The reachability Bellman target (eq. 5/7) for one row: `y = (1−γ)·h + γ·max(h, ζ')`, and
/// `y = h` when `s'` is terminal. `h` is the (scaled) constraint of the NEXT state `s'`, `ζ'` the
/// target DRC's sample at `(s', a')`.
pub fn reachability_target(h: f32, zeta_next: f32, gamma: f32, terminal: bool) -> f32 {
    if terminal {
        h
    } else {
        (1.0 - gamma) * h + gamma * h.max(zeta_next)
    }
}

/// The target sample `ζ' = μ' + clamp(ε, −c, c)·σ'`.
pub fn target_sample(mu: f32, sigma: f32, eps: f32, clip: f32) -> f32 {
    mu + eps.clamp(-clip, clip) * sigma
}

/// How the constraint values of a batch are scaled and the target's next value is drawn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DrcTargetConfig {
    /// Discount γ.
    pub gamma: f32,
    /// `constraint_scale`.
    pub scale: f32,
    /// `constraint_offset`.
    pub offset: f32,
    /// Clamp of ε in the target sample.
    pub noise_clip: f32,
}

/// The targets of a batch (`batch × rows`): raw next-state constraints `h` (row-major),
/// `terminal` per sample (> 0.5: terminal), the target DRC's `μ'` and clamped `log σ'` at
/// `(s', a')`, and the sample noise `eps` (`batch × rows`), or `None` for the mean `ζ' = μ'`.
pub fn drc_targets(
    h: &[f32],
    terminal: &[f32],
    mu_next: &Matrix,
    log_std_next: &Matrix,
    eps: Option<&[f32]>,
    cfg: &DrcTargetConfig,
) -> Matrix {
    let (n, rows) = mu_next.shape();
    let mut y = Matrix::zeros(n, rows);
    for b in 0..n {
        let terminal = terminal[b] > 0.5;
        for r in 0..rows {
            let h = scale_constraint(h[b * rows + r], cfg.scale, cfg.offset);
            let zeta = match eps {
                Some(eps) => target_sample(
                    mu_next.get(b, r),
                    log_std_next.get(b, r).exp(),
                    eps[b * rows + r],
                    cfg.noise_clip,
                ),
                None => mu_next.get(b, r),
            };
            y.set(b, r, reachability_target(h, zeta, cfg.gamma, terminal));
        }
    }
    y
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bellman_target_on_hand_examples() {
        let g = 0.99;
        // safe next state, certificate below h: y = (1−γ)h + γh = h
        assert!((reachability_target(-1.0, -3.0, g, false) - (-1.0)).abs() < 1e-6);
        // certificate above h: y = 0.01·(−1) + 0.99·0.5 = 0.485
        assert!((reachability_target(-1.0, 0.5, g, false) - 0.485).abs() < 1e-6);
        // violation h = 2 dominates a lower ζ': y = 2
        assert!((reachability_target(2.0, 1.0, g, false) - 2.0).abs() < 1e-6);
        // terminal: y = h whatever ζ' says
        assert_eq!(reachability_target(-1.0, 10.0, g, true), -1.0);
        assert_eq!(reachability_target(3.0, -10.0, g, true), 3.0);
        // scaling and offset only where h > 0
        assert_eq!(scale_constraint(-0.1, 10.0, 0.5), -1.0);
        assert_eq!(scale_constraint(0.2, 10.0, 0.5), 2.5);
        assert_eq!(scale_constraint(0.0, 10.0, 0.5), 0.0);
        assert_eq!(target_sample(1.0, 2.0, 5.0, 2.0), 5.0);
        assert_eq!(target_sample(1.0, 2.0, -0.5, 2.0), 0.0);
    }

    #[test]
    fn batch_targets_sample_or_take_the_mean() {
        let cfg = DrcTargetConfig {
            gamma: 0.5,
            scale: 10.0,
            offset: 0.0,
            noise_clip: 2.0,
        };
        // two samples, one row; log σ' = 0 (σ' = 1)
        let mu = Matrix::from_vec(2, 1, vec![1.0, 1.0]);
        let ls = Matrix::from_vec(2, 1, vec![0.0, 0.0]);
        // sample 0: h = −0.1 → −1, ζ' = 1 + 1·1 = 2: y = 0.5·(−1) + 0.5·2 = 0.5
        // sample 1: terminal, y = h = −1
        let y = drc_targets(
            &[-0.1, -0.1],
            &[0.0, 1.0],
            &mu,
            &ls,
            Some(&[1.0, 9.0]),
            &cfg,
        );
        assert_eq!(y.as_slice(), &[0.5, -1.0]);
        // the mean instead: ζ' = 1, y = −0.5 + 0.5 = 0
        let y = drc_targets(&[-0.1, -0.1], &[0.0, 0.0], &mu, &ls, None, &cfg);
        assert_eq!(y.as_slice(), &[0.0, 0.0]);
    }
}
