//! The action filter: the training-time switch and the evaluation-time line search.
//!
//! - **Train** (paper §4, authors' code): certify the proposed `a`; unless `z_beta + δ <=
//!   train_threshold` execute `a_h = π_h(s)` instead ([`crate::rules::train_switch`], the trainer's
//!   switch too).
//! - **Eval**: candidates `a_k = k·a + (1 − k)·a_h` for `k = 1, (N−1)/N, …, 0`; the first (largest
//!   `k`) with `z_beta + δ <= eval_threshold` wins; if none passes, `a_h`.
//!
//! The proposed action is clipped to the action bounds first (the certificate was trained on
//! in-bounds actions). NaN certificates never pass. A non-finite proposed action with a valid
//! observation gets the **fail-safe decision**: `a_h`, `k = 0`, `intervened = true`,
//! `candidates = 0`, `z_beta = Z_β(s, a_h)`.
//!
//! A v3 bundle may name the **bisection** rule instead of the scan ([`crate::LineSearchRule`],
//! [`crate::bisection`]): the same candidates, at most `2 + ⌈log₂ N⌉` of them evaluated; the
//! scan's answer whenever the passing candidates form an interval containing `k = 0`, otherwise
//! a candidate that passes or `a_h`.
//!
//! The fast line search evaluates `k = 1` alone (usually it passes), then the remaining
//! candidates in blocks of [`BLOCK`] with the blocked kernels, and stops at the first passing
//! candidate in `k` order, so it returns exactly what the one-by-one scan returns.

use crate::bisection::bisect;
use crate::bundle::{Bundle, LineSearchRule, MAX_ACT};
use crate::certificate::combine;
use crate::error::FilterError;
use crate::fmlp::F32Panels;
pub use crate::forward::{LineSearch, BLOCK};
use crate::qmlp::MAX_OUT;
use crate::rules;

/// Which rule the filter applies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// The switch: `a` or `a_h`.
    Train,
    /// The line search between `a` and `a_h`.
    Eval,
}

/// What the filter decided. `Copy`, fixed size.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decision {
    /// The action to execute; components `act_dim..` are zero.
    pub action: [f32; MAX_ACT],
    /// Action dimension.
    pub act_dim: u8,
    /// Weight on the proposed action: 1 = `a` unchanged, 0 = `a_h`.
    pub k: f32,
    /// Certificate of the executed action (Train: of the proposed action, which the switch tested).
    pub z_beta: f32,
    /// Whether the executed action differs from the proposed one.
    pub intervened: bool,
    /// Candidates scanned in `k` order up to and including the decision (Train: 1; Eval: the
    /// winner's position, `N + 1` when none passes; fail-safe: 0). The blocked evaluator may
    /// compute up to `BLOCK − 1` certificates past the winner and discards them; they are not counted.
    /// Under the bisection rule (format v3): the certificates evaluated, the proposal's included
    /// (`1..=2 + ⌈log₂ N⌉`).
    pub candidates: u8,
}

impl Decision {
    /// Bitwise equality (distinguishes `-0.0` from `0.0`, equates identical NaNs).
    pub fn same_bits(&self, o: &Decision) -> bool {
        self.action
            .iter()
            .zip(&o.action)
            .all(|(a, b)| a.to_bits() == b.to_bits())
            && self.act_dim == o.act_dim
            && self.k.to_bits() == o.k.to_bits()
            && self.z_beta.to_bits() == o.z_beta.to_bits()
            && self.intervened == o.intervened
            && self.candidates == o.candidates
    }

    /// The executed action as a slice of length `act_dim`.
    pub fn action(&self) -> &[f32] {
        self.action
            .get(..usize::from(self.act_dim))
            .unwrap_or(&self.action)
    }
}

/// Candidate `i` of `0..=n`: `k = (n − i)/n` and `k·a + (1 − k)·a_h` (shared by every strategy).
#[inline]
pub fn candidate(i: u8, n: u8, a: &[f32; MAX_ACT], a_h: &[f32; MAX_ACT]) -> (f32, [f32; MAX_ACT]) {
    let k = f32::from(n.saturating_sub(i)) / f32::from(n.max(1));
    let mut c = [0.0f32; MAX_ACT];
    for ((ci, ai), hi) in c.iter_mut().zip(a).zip(a_h) {
        *ci = k * ai + (1.0 - k) * hi;
    }
    (k, c)
}

impl Bundle<'_> {
    /// Filter a proposed action (fast line search). See the module docs for the rules.
    ///
    /// # Errors
    /// Wrong observation or action length, non-finite observation, NaN policy output.
    pub fn filter(
        &self,
        obs: &[f32],
        proposed: &[f32],
        mode: Mode,
    ) -> Result<Decision, FilterError> {
        self.filter_with(obs, proposed, mode, LineSearch::Blocked)
    }

    /// [`Bundle::filter`] with a chosen strategy; all strategies return bit-identical decisions.
    ///
    /// # Errors
    /// As [`Bundle::filter`].
    pub fn filter_with(
        &self,
        obs: &[f32],
        proposed: &[f32],
        mode: Mode,
        how: LineSearch,
    ) -> Result<Decision, FilterError> {
        self.filter_impl(obs, proposed, mode, how, None)
    }

    /// Floats [`Bundle::f32_panels`] needs for this bundle (0 for int8 bundles).
    pub fn f32_panels_len(&self) -> usize {
        self.f32_layers().map(|l| crate::fmlp::panel_len(&l)).sum()
    }

    /// Transposed copies of this bundle's f32 weights in `buf` (at least
    /// [`Bundle::f32_panels_len`] floats, owned by the caller), for
    /// [`Bundle::filter_with_panels`]; `None` for int8 bundles or a short buffer. Build once,
    /// use for every call.
    pub fn f32_panels<'p>(&self, buf: &'p mut [f32]) -> Option<F32Panels<'p>> {
        if self.parts.header.precision != crate::bundle::Precision::F32 {
            return None;
        }
        F32Panels::build(self.f32_layers(), buf)
    }

    /// [`Bundle::filter`] (blocked line search) with the f32 weights read from `panels`
    /// (built by [`Bundle::f32_panels`] from this bundle): bit-identical decisions; the
    /// accelerated f32 kernels skip their weight transposes. Layers without a panel (int8
    /// bundles, panels of another bundle) run as in [`Bundle::filter`].
    ///
    /// # Errors
    /// As [`Bundle::filter`].
    pub fn filter_with_panels(
        &self,
        obs: &[f32],
        proposed: &[f32],
        mode: Mode,
        panels: &F32Panels<'_>,
    ) -> Result<Decision, FilterError> {
        self.filter_impl(obs, proposed, mode, LineSearch::Blocked, Some(panels))
    }

    /// Every f32 layer of the bundle's networks.
    fn f32_layers(&self) -> impl Iterator<Item = crate::fmlp::F32Layer<'_>> + '_ {
        let p = &self.parts;
        [
            Some(&p.drc.trunk),
            Some(&p.drc.mu),
            Some(&p.drc.log_sigma),
            Some(&p.shield),
            p.main.as_ref(),
        ]
        .into_iter()
        .flatten()
        .flat_map(|n| n.layers.iter())
        .filter_map(crate::fmlp::F32Layer::of)
    }

    fn filter_impl(
        &self,
        obs: &[f32],
        proposed: &[f32],
        mode: Mode,
        how: LineSearch,
        pan: Option<&F32Panels<'_>>,
    ) -> Result<Decision, FilterError> {
        self.check_obs(obs)?;
        self.check_act_len(proposed.len())?;
        let h = &self.parts.header;
        let act_dim = h.act_dim;
        let prep = self.prepare(obs, how == LineSearch::Blocked);
        let mut a_h = [0.0f32; MAX_ACT];
        let shield = |a_h: &mut [f32; MAX_ACT]| {
            self.shield_from_norm(
                &prep.norm,
                a_h.get_mut(..usize::from(act_dim)).unwrap_or(&mut []),
                how != LineSearch::Scratch,
                pan,
            )
        };
        let decision = |action, k, z_beta, intervened, candidates| Decision {
            action,
            act_dim,
            k,
            z_beta,
            intervened,
            candidates,
        };
        // Certificate of one action with the chosen strategy.
        let z1 = |act: &[f32; MAX_ACT]| -> f32 {
            match how {
                LineSearch::Scratch => {
                    let (mu, ls) = self.drc_scratch(&prep.norm, act);
                    combine(h, &mu, &ls)
                }
                LineSearch::Reuse => {
                    let (mu, ls) = self.drc_reuse(&prep, act);
                    combine(h, &mu, &ls)
                }
                LineSearch::Blocked => {
                    let mut mu = [[0.0f32; MAX_OUT]; 1];
                    let mut ls = mu;
                    self.drc_block::<1>(&prep, core::slice::from_ref(act), &mut mu, &mut ls, pan);
                    combine(h, &mu[0], &ls[0])
                }
            }
        };

        if proposed.iter().any(|x| !x.is_finite()) {
            // Fail-safe: never certify garbage, execute the shield action.
            shield(&mut a_h)?;
            return Ok(decision(a_h, 0.0, z1(&a_h), true, 0));
        }
        let mut a = [0.0f32; MAX_ACT];
        for (((d, p), lo), hi) in a
            .iter_mut()
            .zip(proposed)
            .zip(h.act_low.iter())
            .zip(h.act_high.iter())
        {
            *d = crate::certificate::clamp_to(*p, *lo, *hi);
        }
        let passes = |z: f32, thr: f32| rules::passes(z, h.margin, thr); // false for NaN

        match mode {
            Mode::Train => {
                let z = z1(&a);
                if rules::train_switch(z, h.margin, h.train_threshold) {
                    shield(&mut a_h)?;
                    Ok(decision(a_h, 0.0, z, true, 1))
                } else {
                    Ok(decision(a, 1.0, z, false, 1))
                }
            }
            Mode::Eval => {
                let n = h.line_search_n;
                let thr = h.eval_threshold;
                // k = 1 first: it needs no a_h.
                let z = z1(&a);
                if passes(z, thr) {
                    return Ok(decision(a, 1.0, z, false, 1));
                }
                shield(&mut a_h)?;
                if self.parts.line_search == LineSearchRule::Bisection {
                    let cand = |i: u8| candidate(i, n, &a, &a_h);
                    let b = bisect(n, |i| z1(&cand(i).1), |z| passes(z, thr));
                    let counted = b.evaluated.saturating_add(1); // and the proposal
                    return Ok(match b.winner {
                        Some((i, z)) => {
                            let (k, c) = cand(i);
                            decision(c, k, z, true, counted)
                        }
                        None => decision(a_h, 0.0, b.last_z, true, counted),
                    });
                }
                let mut last_z = z;
                let mut i: u8 = 1;
                while i <= n {
                    let nb = match how {
                        LineSearch::Blocked => usize::from(n - i + 1).min(BLOCK),
                        _ => 1,
                    };
                    let mut cands = [[0.0f32; MAX_ACT]; BLOCK];
                    let mut ks = [0.0f32; BLOCK];
                    for (j, (c, k)) in cands.iter_mut().zip(ks.iter_mut()).take(nb).enumerate() {
                        (*k, *c) = candidate(i + j as u8, n, &a, &a_h);
                    }
                    let mut zs = [f32::NAN; BLOCK];
                    if nb == 1 {
                        zs[0] = z1(&cands[0]);
                    } else {
                        let mut mu = [[0.0f32; MAX_OUT]; BLOCK];
                        let mut ls = mu;
                        self.drc_block::<BLOCK>(
                            &prep,
                            cands.get(..nb).unwrap_or(&[]),
                            &mut mu,
                            &mut ls,
                            pan,
                        );
                        for ((z, m), l) in zs.iter_mut().zip(&mu).zip(&ls).take(nb) {
                            *z = combine(h, m, l);
                        }
                    }
                    for (j, ((z, c), k)) in zs.iter().zip(&cands).zip(&ks).take(nb).enumerate() {
                        let scanned = i + j as u8;
                        if passes(*z, thr) {
                            return Ok(decision(*c, *k, *z, true, scanned + 1));
                        }
                        last_z = *z;
                    }
                    i = i.saturating_add(nb as u8);
                    if nb == 0 {
                        break;
                    }
                }
                Ok(decision(a_h, 0.0, last_z, true, n.saturating_add(1)))
            }
        }
    }
}
