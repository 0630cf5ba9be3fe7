//! The two Eval line-search rules side by side (format v3, `docs/bundle-v3.md`): on recorded
//! frames, how often bisection decides differently from the scan, how often the passing
//! candidates are not an interval containing `k = 0` (the only case where they may differ), and
//! what each costs in certificates.

use anyhow::Context as _;
use shield_core::filter::candidate;
use shield_core::{Bundle, LineSearchRule, Mode, MAX_ACT};

/// Counts over a set of frames.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Agreement {
    /// Frames with a finite observation (the others never reach the filter).
    pub frames: u64,
    /// Frames whose proposal failed Eval, so a line search ran.
    pub searched: u64,
    /// Searched frames whose passing candidates are not an interval containing `k = 0`.
    pub non_interval: u64,
    /// Frames where the two rules' decisions differ (action bits or `k`).
    pub differ: u64,
    /// Most candidates the scan counted on one frame.
    pub scan_worst: u8,
    /// Most certificates bisection evaluated on one frame.
    pub bisection_worst: u8,
    /// Candidates summed over the searched frames, scan.
    pub scan_sum: u64,
    /// Certificates summed over the searched frames, bisection.
    pub bisection_sum: u64,
}

impl Agreement {
    /// Add `o`'s counts (worst cases: the larger).
    pub fn add(&mut self, o: &Agreement) {
        self.frames += o.frames;
        self.searched += o.searched;
        self.non_interval += o.non_interval;
        self.differ += o.differ;
        self.scan_worst = self.scan_worst.max(o.scan_worst);
        self.bisection_worst = self.bisection_worst.max(o.bisection_worst);
        self.scan_sum += o.scan_sum;
        self.bisection_sum += o.bisection_sum;
    }
}

/// Whether the candidates that pass (index 0 = the proposal, which failed) are `{m, …, N}` for
/// some `m`, or none.
fn is_interval(pass: &[bool]) -> bool {
    match pass.iter().position(|p| *p) {
        Some(m) => pass.get(m..).is_some_and(|t| t.iter().all(|p| *p)),
        None => true,
    }
}

/// Compare the scan of `scan_bytes` (a v1/v2 bundle) with its bisection copy on `frames`
/// (observation, proposed action), Eval mode.
///
/// # Errors
/// A bundle that does not parse, or a filter error on a finite observation.
pub fn compare(scan_bytes: &[u8], frames: &[(Vec<f32>, Vec<f32>)]) -> anyhow::Result<Agreement> {
    let bis_bytes = bundle_build::with_line_search(scan_bytes, LineSearchRule::Bisection)?;
    let scan = Bundle::parse(scan_bytes).map_err(|e| anyhow::anyhow!("{e}"))?;
    let bis = Bundle::parse(&bis_bytes).map_err(|e| anyhow::anyhow!("{e}"))?;
    let h = scan.header();
    let (n, ad) = (h.line_search_n, usize::from(h.act_dim));
    let mut out = Agreement::default();
    for (obs, proposed) in frames {
        if obs.iter().any(|x| !x.is_finite()) {
            continue;
        }
        out.frames += 1;
        let ds = scan.filter(obs, proposed, Mode::Eval).context("scan")?;
        let db = bis.filter(obs, proposed, Mode::Eval).context("bisection")?;
        out.differ += u64::from(ds.action != db.action || ds.k.to_bits() != db.k.to_bits());
        out.scan_worst = out.scan_worst.max(ds.candidates);
        out.bisection_worst = out.bisection_worst.max(db.candidates);
        if ds.candidates <= 1 {
            continue;
        }
        out.searched += 1;
        out.scan_sum += u64::from(ds.candidates);
        out.bisection_sum += u64::from(db.candidates);
        // The pass pattern along the segment, from the clamped proposal and a_h.
        let mut a = [0.0f32; MAX_ACT];
        for (i, (d, p)) in a.iter_mut().zip(proposed).enumerate() {
            let (lo, hi) = (h.act_low[i], h.act_high[i]);
            *d = if *p < lo {
                lo
            } else if *p > hi {
                hi
            } else {
                *p
            };
        }
        let mut a_h = [0.0f32; MAX_ACT];
        scan.shield_action(obs, &mut a_h[..ad]).context("a_h")?;
        let mut pass = vec![false];
        for i in 1..=n {
            let c = candidate(i, n, &a, &a_h).1;
            let z = scan.z_beta(obs, &c[..ad]).context("z_beta")?;
            pass.push(shield_core::rules::passes(z, h.margin, h.eval_threshold));
        }
        out.non_interval += u64::from(!is_interval(&pass));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::is_interval;

    #[test]
    fn intervals_end_at_k_zero() {
        assert!(is_interval(&[false, false, true, true]));
        assert!(is_interval(&[false, false, false]));
        assert!(!is_interval(&[false, true, false, true]));
        assert!(!is_interval(&[false, true, true, false]));
    }
}
