//! The writer: serialise [`BundleParts`] into a caller buffer (host exporter, tests, fuzz seeds).

use super::{
    parse::validate, BundleParts, CRC_LEN, FORMAT_V1, FORMAT_VERSION, MAGIC, PREAMBLE_LEN,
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
    let body_len = {
        let body = rest.get_mut(..body_room).ok_or(small)?;
        let v1 = postcard::to_slice(parts, body).map_err(|_| small)?.len();
        match &parts.faults {
            // v2: the fault policy right after the v1 body.
            Some(f) => {
                let tail = body.get_mut(v1..).ok_or(small)?;
                let policy = v1 + postcard::to_slice(f, tail).map_err(|_| small)?.len();
                // The predictor after the policy, when there is one (answer `Predict`).
                match &f.predictor {
                    Some(p) => {
                        let tail = body.get_mut(policy..).ok_or(small)?;
                        policy + postcard::to_slice(p, tail).map_err(|_| small)?.len()
                    }
                    None => policy,
                }
            }
            None => v1,
        }
    };
    let version = if parts.faults.is_some() {
        FORMAT_VERSION
    } else {
        FORMAT_V1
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

/// Exact number of bytes [`write_bundle`] will write for `parts` (size the buffer with it).
pub fn encoded_len(parts: &BundleParts<'_>) -> usize {
    let tail = parts.faults.as_ref().map_or(Ok(0), |f| {
        let predictor = f
            .predictor
            .as_ref()
            .map_or(Ok(0), postcard::experimental::serialized_size);
        postcard::experimental::serialized_size(f).and_then(|p| predictor.map(|q| p + q))
    });
    let body = postcard::experimental::serialized_size(parts)
        .and_then(|v1| tail.map(|t| v1 + t))
        .unwrap_or(usize::MAX - PREAMBLE_LEN - CRC_LEN);
    PREAMBLE_LEN + body + CRC_LEN
}
