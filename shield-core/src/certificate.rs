//! The certificate `z_beta` and the two policies' deterministic actions.
//!
//! `Z_β(s, a) = max_rows [ μ(s, a) + Φ⁻¹(β)·σ(s, a) ]` (paper eq. 13, one Gaussian per constraint
//! row), `σ = exp(l)` with the raw log σ soft-clamped into `[log_std_min, log_std_max]` by the
//! two-softplus formula `l = max − softplus(max − l); l = min + softplus(l − min)`.
//! Actions: `a = low + (tanh(m) + 1)/2 · (high − low)` from the policy's pre-tanh mean `m`.
//! All transcendental functions are `libm` (a musl port), so host and device agree bit for bit.

use crate::bundle::{Bundle, Header, MAX_ACT};
use crate::error::{FilterError, NetId};
use crate::forward::LineSearch;
use crate::qmlp::MAX_OUT;
use crate::rules;

pub use crate::rules::{soft_clamp, softplus};

/// `x.clamp(lo, hi)` without `f32::clamp`'s `lo <= hi` assertion: the bundle check guarantees
/// `lo < hi`, but the optimiser cannot see that, and the release firmware links with a panic
/// handler that turns any reachable panic into a link error. Same bits as `clamp` for every
/// input with `lo <= hi` (NaN stays NaN).
#[inline]
pub(crate) fn clamp_to(x: f32, lo: f32, hi: f32) -> f32 {
    if x < lo {
        lo
    } else if x > hi {
        hi
    } else {
        x
    }
}

/// `max_rows μ + Φ⁻¹(β)·σ`. A NaN in any row makes the result NaN (which never passes a check).
/// The rules are [`crate::rules`]' (shared with the trainer): [`soft_clamp`] of the raw log σ,
/// [`rules::row_quantile`], [`rules::max_rows`].
pub fn combine(h: &Header, mu: &[f32], log_sigma: &[f32]) -> f32 {
    let rows = mu.iter().zip(log_sigma).take(usize::from(h.rows));
    rules::max_rows(rows.map(|(m, l)| {
        let l = soft_clamp(*l, h.log_std_min, h.log_std_max);
        rules::row_quantile(*m, l, h.phi_inv_beta)
    }))
    .0
}

/// Squash pre-tanh means into the action bounds; clamped so rounding never leaves the box.
///
/// # Errors
/// [`FilterError::NonFiniteOutput`] if a mean is NaN.
pub fn squash(h: &Header, means: &[f32], net: NetId, out: &mut [f32]) -> Result<(), FilterError> {
    for (((o, m), lo), hi) in out
        .iter_mut()
        .zip(means)
        .zip(h.act_low.iter())
        .zip(h.act_high.iter())
    {
        if m.is_nan() {
            return Err(FilterError::NonFiniteOutput { net });
        }
        let a = lo + (libm::tanhf(*m) + 1.0) * 0.5 * (hi - lo);
        *o = clamp_to(a, *lo, *hi);
    }
    Ok(())
}

impl Bundle<'_> {
    /// Check an observation's length and finiteness.
    pub(crate) fn check_obs(&self, obs: &[f32]) -> Result<(), FilterError> {
        let n = self.parts.header.obs_dim;
        if obs.len() != usize::from(n) {
            return Err(FilterError::ObsLength {
                expected: n,
                found: u32::try_from(obs.len()).unwrap_or(u32::MAX),
            });
        }
        match obs.iter().position(|x| !x.is_finite()) {
            Some(i) => Err(FilterError::NonFiniteObs { index: i as u8 }),
            None => Ok(()),
        }
    }

    /// Check an action slice's length (input or output).
    pub(crate) fn check_act_len(&self, act: usize) -> Result<(), FilterError> {
        let n = self.parts.header.act_dim;
        if act != usize::from(n) {
            return Err(FilterError::ActLength {
                expected: n,
                found: u32::try_from(act).unwrap_or(u32::MAX),
            });
        }
        Ok(())
    }

    /// The certificate `Z_β(obs, act)`: max over constraint rows of `μ + Φ⁻¹(β)·σ` (eq. 13).
    ///
    /// # Errors
    /// Wrong lengths, or a NaN / infinite component of `obs` or `act`.
    pub fn z_beta(&self, obs: &[f32], act: &[f32]) -> Result<f32, FilterError> {
        self.z_beta_with(obs, act, LineSearch::Blocked)
    }

    /// [`Bundle::z_beta`] with a chosen evaluation strategy (all return the same bits; `Scratch`
    /// is the specification, used by tests and benchmarks).
    ///
    /// # Errors
    /// As [`Bundle::z_beta`].
    pub fn z_beta_with(
        &self,
        obs: &[f32],
        act: &[f32],
        how: LineSearch,
    ) -> Result<f32, FilterError> {
        self.check_obs(obs)?;
        self.check_act_len(act.len())?;
        if let Some(i) = act.iter().position(|x| !x.is_finite()) {
            return Err(FilterError::NonFiniteAction { index: i as u8 });
        }
        Ok(match how {
            LineSearch::Scratch => {
                let norm = self.normalise(obs);
                let (mu, ls) = self.drc_scratch(&norm, act);
                combine(&self.parts.header, &mu, &ls)
            }
            LineSearch::Reuse => {
                let prep = self.prepare(obs, false);
                let (mu, ls) = self.drc_reuse(&prep, act);
                combine(&self.parts.header, &mu, &ls)
            }
            LineSearch::Blocked => {
                let prep = self.prepare(obs, true);
                let mut a = [0.0f32; MAX_ACT];
                for (d, s) in a.iter_mut().zip(act) {
                    *d = *s;
                }
                let mut mu = [[0.0f32; MAX_OUT]; 1];
                let mut ls = mu;
                self.drc_block::<1>(&prep, &[a], &mut mu, &mut ls, None);
                combine(&self.parts.header, &mu[0], &ls[0])
            }
        })
    }

    /// Deterministic shield action `a_h = π_h(obs)` (tanh-squashed mean mapped to the bounds).
    ///
    /// # Errors
    /// Wrong lengths, non-finite observation, or a NaN network output.
    pub fn shield_action(&self, obs: &[f32], out: &mut [f32]) -> Result<(), FilterError> {
        self.shield_action_with(obs, out, LineSearch::Blocked)
    }

    /// [`Bundle::shield_action`] with the reference kernels (`Scratch`) or the fast ones (others).
    ///
    /// # Errors
    /// As [`Bundle::shield_action`].
    pub fn shield_action_with(
        &self,
        obs: &[f32],
        out: &mut [f32],
        how: LineSearch,
    ) -> Result<(), FilterError> {
        self.policy_action(&self.parts.shield, NetId::Shield, obs, out, how)
    }

    /// Shield action from a normalised observation (`fast`: fast kernels, same bits).
    pub(crate) fn shield_from_norm(
        &self,
        norm: &[f32],
        out: &mut [f32],
        fast: bool,
        pan: Option<&crate::fmlp::F32Panels<'_>>,
    ) -> Result<(), FilterError> {
        let m = self.policy_means(&self.parts.shield, norm, fast, pan);
        squash(&self.parts.header, &m, NetId::Shield, out)
    }

    /// Deterministic main-policy action `π(obs)`, when the bundle carries π.
    ///
    /// # Errors
    /// [`FilterError::NoMainPolicy`], wrong lengths, non-finite observation, NaN output.
    pub fn main_action(&self, obs: &[f32], out: &mut [f32]) -> Result<(), FilterError> {
        self.main_action_with(obs, out, LineSearch::Blocked)
    }

    /// [`Bundle::main_action`] with the reference kernels (`Scratch`) or the fast ones (others).
    ///
    /// # Errors
    /// As [`Bundle::main_action`].
    pub fn main_action_with(
        &self,
        obs: &[f32],
        out: &mut [f32],
        how: LineSearch,
    ) -> Result<(), FilterError> {
        let main = self.parts.main.as_ref().ok_or(FilterError::NoMainPolicy)?;
        self.policy_action(main, NetId::Main, obs, out, how)
    }

    /// Checked inputs, then a policy's squashed action.
    fn policy_action(
        &self,
        net: &crate::bundle::Network<'_>,
        id: NetId,
        obs: &[f32],
        out: &mut [f32],
        how: LineSearch,
    ) -> Result<(), FilterError> {
        self.check_obs(obs)?;
        self.check_act_len(out.len())?;
        let norm = self.normalise(obs);
        let m = self.policy_means(net, &norm, how != LineSearch::Scratch, None);
        squash(&self.parts.header, &m, id, out)
    }

    /// Multiply-accumulates of one `z_beta` from scratch (trunk + both heads).
    pub fn macs_per_z_beta(&self) -> u32 {
        let d = &self.parts.drc;
        net_macs(&d.trunk) + net_macs(&d.mu) + net_macs(&d.log_sigma)
    }

    /// Multiply-accumulates of one `z_beta` when the first layer's observation part is reused.
    pub fn macs_per_candidate_reused(&self) -> u32 {
        let obs = u32::from(self.parts.header.obs_dim);
        let first = self
            .parts
            .drc
            .trunk
            .layers
            .first()
            .map(|l| u32::from(l.n_out))
            .unwrap_or(0);
        self.macs_per_z_beta().saturating_sub(obs * first)
    }

    /// Multiply-accumulates of one shield (or main) policy evaluation.
    pub fn macs_per_policy(&self) -> u32 {
        net_macs(&self.parts.shield)
    }

    /// Multiply-accumulates of the worst-case Eval filter (`N + 1` candidates, first layer reused).
    pub fn macs_per_eval_worst(&self) -> u32 {
        let n = match self.parts.line_search {
            crate::LineSearchRule::Scan => u32::from(self.parts.header.line_search_n) + 1,
            crate::LineSearchRule::Bisection => u32::from(crate::bisection::worst_candidates(
                self.parts.header.line_search_n,
            )),
        };
        let obs = u32::from(self.parts.header.obs_dim);
        let first = self
            .parts
            .drc
            .trunk
            .layers
            .first()
            .map(|l| u32::from(l.n_out))
            .unwrap_or(0);
        self.macs_per_policy() + obs * first + n * self.macs_per_candidate_reused()
    }
}

fn net_macs(net: &crate::bundle::Network<'_>) -> u32 {
    net.layers
        .iter()
        .map(|l| u32::from(l.n_in) * u32::from(l.n_out))
        .sum()
}
