//! The line-search rule of a bundle (format v3): a bundle's copy with the Eval filter's rule set,
//! networks, header, margin and fault policy unchanged.

use std::fmt;

use shield_core::{Bundle, BundleError, LineSearchRule, WriteError};

use crate::owned::write_parts;

/// Why a rule could not be read or written.
#[derive(Clone, Debug, PartialEq)]
pub enum RuleError {
    /// A rule name other than `scan` and `bisection`.
    UnknownName(String),
    /// The input is not a bundle.
    Parse(BundleError),
    /// The writer refused the parts.
    Write(WriteError),
}

impl fmt::Display for RuleError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RuleError::UnknownName(n) => {
                write!(f, "line-search rule `{n}`: expected `scan` or `bisection`")
            }
            RuleError::Parse(e) => write!(f, "not a bundle: {e}"),
            RuleError::Write(e) => write!(f, "writing the line-search rule: {e}"),
        }
    }
}

impl std::error::Error for RuleError {}

/// The rule a name stands for ([`LineSearchRule::name`]'s inverse).
///
/// # Errors
/// [`RuleError::UnknownName`].
pub fn parse_rule(name: &str) -> Result<LineSearchRule, RuleError> {
    [LineSearchRule::Scan, LineSearchRule::Bisection]
        .into_iter()
        .find(|r| r.name() == name)
        .ok_or_else(|| RuleError::UnknownName(name.to_string()))
}

/// `bundle` with its Eval line-search rule set to `rule`. Bisection makes it a format v3 bundle;
/// the scan gives back v1 (or v2 with a fault policy), so setting the scan on a copy made with
/// bisection returns the original bytes exactly. Everything else is kept byte for byte in the
/// body; the CRC is fresh from shield-core's writer.
///
/// # Errors
/// [`RuleError`]: not a bundle, or the writer's refusal.
pub fn with_line_search(bundle: &[u8], rule: LineSearchRule) -> Result<Vec<u8>, RuleError> {
    let parsed = Bundle::parse(bundle).map_err(RuleError::Parse)?;
    let mut parts = parsed.parts().clone();
    parts.line_search = rule;
    write_parts(&parts).map_err(RuleError::Write)
}
