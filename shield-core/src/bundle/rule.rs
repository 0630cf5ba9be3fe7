//! Format v3's line-search rule: how the Eval filter walks the segment from the proposed action
//! `a` to the shield action `a_h` (`docs/bundle-v3.md`).
//!
//! v1 and v2 bundles have no rule byte and always scan; a v3 bundle carries one byte after its
//! optional fault policy. Only values that change the filter's behaviour are written there, so
//! each bundle has one version: the scan is written as v1 or v2, never as v3.

/// The rule the Eval filter applies to the candidates `k = 1, (N−1)/N, …, 0`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum LineSearchRule {
    /// The paper's scan: candidates in `k` order, the first that passes wins (`N + 1` worst).
    #[default]
    Scan,
    /// Bisection over the same grid: after `k = 1` fails it assumes the passing candidates form
    /// an interval containing `k = 0` and bisects for its largest `k`; it evaluates at most
    /// `2 + ⌈log₂ N⌉` certificates (6 for `N = 10`) and returns the scan's answer whenever the
    /// assumption holds, otherwise a candidate that passes or `a_h` (`crate::bisection`).
    Bisection,
}

/// The byte that stands for [`LineSearchRule::Bisection`] in a v3 bundle.
pub const RULE_BISECTION: u8 = 1;

impl LineSearchRule {
    /// Short name for reports and the command line (`scan`, `bisection`).
    pub const fn name(self) -> &'static str {
        match self {
            LineSearchRule::Scan => "scan",
            LineSearchRule::Bisection => "bisection",
        }
    }

    /// The rule a v3 rule byte stands for; `None` for a byte this build does not know, and for
    /// `0` (the scan, which is written as v1 or v2).
    pub const fn from_byte(b: u8) -> Option<LineSearchRule> {
        match b {
            RULE_BISECTION => Some(LineSearchRule::Bisection),
            _ => None,
        }
    }
}
