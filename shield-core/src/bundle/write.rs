//! The writer: serialise [`BundleParts`] into a caller buffer (host exporter, tests, fuzz seeds).

use super::{
    parse::validate, rule::LineSearchRule, BundleParts, CRC_LEN, FORMAT_V2, MAGIC, PREAMBLE_LEN,
    RULE_BISECTION,
};
use crate::crc::crc32;
use crate::error::WriteError;

/// Write a validated bundle into `out`; returns the number of bytes written.
///
/// The parts are checked with exactly the rules of [`crate::Bundle::parse`] before anything is
/// written, so a bundle this function produced always parses.
///
/// # Errors
/// [`WriteError::Invalid`] with the first failed check; [`WriteError::BufferTooSmall`].
pub fn write_bundle(parts: &BundleParts<'_>, out: &mut [u8]) -> Result<usize, WriteError> {
    validate(parts).map_err(WriteError::Invalid)?;
    write_bundle_unchecked(parts, out)
}

/// Write `parts` without semantic validation (framing and CRC are still correct).
///
/// For tests of the parser's checks and for fuzz seeds; exporters use [`write_bundle`].
///
/// # Errors
/// [`WriteError::BufferTooSmall`].
pub fn write_bundle_unchecked(
    parts: &BundleParts<'_>,
    out: &mut [u8],
) -> Result<usize, WriteError> {
    let capacity = u32::try_from(out.len()).unwrap_or(u32::MAX);
    let small = WriteError::BufferTooSmall { capacity };
    let (pre, rest) = out.split_at_mut_checked(PREAMBLE_LEN).ok_or(small)?;
    let body_room = rest.len().checked_sub(CRC_LEN).ok_or(small)?;
    let version = parts.format_version();
    let body_len = {
        let body = rest.get_mut(..body_room).ok_or(small)?;
        let v1 = postcard::to_slice(parts, body).map_err(|_| small)?.len();
        let tail = body.get_mut(v1..).ok_or(small)?;
        v1 + write_tail(parts, version, tail).ok_or(small)?
    };
    let body_len32 = u32::try_from(body_len).map_err(|_| small)?;
    pre.copy_from_slice(&[
        MAGIC[0],
        MAGIC[1],
        MAGIC[2],
        MAGIC[3],
        version.to_le_bytes()[0],
        version.to_le_bytes()[1],
        body_len32.to_le_bytes()[0],
        body_len32.to_le_bytes()[1],
        body_len32.to_le_bytes()[2],
        body_len32.to_le_bytes()[3],
    ]);
    let content_len = PREAMBLE_LEN + body_len;
    let crc = crc32(out.get(..content_len).ok_or(small)?);
    out.get_mut(content_len..content_len + CRC_LEN)
        .ok_or(small)?
        .copy_from_slice(&crc.to_le_bytes());
    Ok(content_len + CRC_LEN)
}

/// What follows the v1 body, into `out`; its length, `None` when `out` is too small.
/// v1: nothing; v2: the fault policy; v3: the optional fault policy and the rule byte.
fn write_tail(parts: &BundleParts<'_>, version: u16, out: &mut [u8]) -> Option<usize> {
    // The predictor (answer `Predict` only) follows its policy in v2 and v3 alike.
    let predictor = |n: usize, out: &mut [u8]| -> Option<usize> {
        match parts.faults.as_ref().and_then(|f| f.predictor.as_ref()) {
            Some(p) => Some(n + postcard::to_slice(p, out.get_mut(n..)?).ok()?.len()),
            None => Some(n),
        }
    };
    match version {
        FORMAT_V2 => {
            let n = postcard::to_slice(&parts.faults.as_ref()?, &mut *out)
                .ok()?
                .len();
            predictor(n, out)
        }
        super::FORMAT_VERSION => {
            let n = postcard::to_slice(&parts.faults, &mut *out).ok()?.len();
            let n = predictor(n, out)?;
            *out.get_mut(n)? = rule_byte(parts.line_search);
            Some(n + 1)
        }
        _ => Some(0),
    }
}

/// The v3 byte of a rule (the scan has none: it is written as v1 or v2).
fn rule_byte(rule: LineSearchRule) -> u8 {
    match rule {
        LineSearchRule::Scan => 0,
        LineSearchRule::Bisection => RULE_BISECTION,
    }
}

/// Exact number of bytes [`write_bundle`] will write for `parts` (size the buffer with it).
pub fn encoded_len(parts: &BundleParts<'_>) -> usize {
    let policy = |f: Option<&super::FaultPolicy<'_>>| {
        f.and_then(|f| f.predictor.as_ref())
            .map_or(Ok(0), postcard::experimental::serialized_size)
    };
    let tail = match parts.format_version() {
        FORMAT_V2 => parts.faults.as_ref().map_or(Ok(0), |f| {
            postcard::experimental::serialized_size(f).and_then(|n| policy(Some(f)).map(|p| n + p))
        }),
        super::FORMAT_VERSION => postcard::experimental::serialized_size(&parts.faults)
            .and_then(|n| policy(parts.faults.as_ref()).map(|p| n + p + 1)),
        _ => Ok(0),
    };
    let body = postcard::experimental::serialized_size(parts)
        .and_then(|v1| tail.map(|t| v1 + t))
        .unwrap_or(usize::MAX - PREAMBLE_LEN - CRC_LEN);
    PREAMBLE_LEN + body + CRC_LEN
}
