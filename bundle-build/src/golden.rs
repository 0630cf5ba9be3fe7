//! Golden-vector files (`DRPG`, docs/bundle-v1.md section 7) from a bundle and inputs: the
//! records computed by shield-core, framed with its header and CRC. Used by shield-core's
//! golden generator and by the cross tests that check other readers against shield-core.

use shield_core::golden::{encode_header, record_len_v, GoldenRecord, GOLDEN_HEADER_LEN};
use shield_core::{Bundle, FilterError, Mode};

/// A golden file of `version` (1: decisions; 2: also the main policy's action) with one record
/// per `(observation, proposed action, mode)` of `inputs`, computed with `b`.
///
/// # Errors
/// The filter's error on an input it refuses (golden inputs are valid observations).
pub fn golden_file(
    version: u16,
    b: &Bundle<'_>,
    inputs: &[(Vec<f32>, Vec<f32>, Mode)],
) -> Result<Vec<u8>, FilterError> {
    let h = b.header();
    let (od, ad) = (usize::from(h.obs_dim), usize::from(h.act_dim));
    let rl = record_len_v(version, od, ad);
    let mut out = vec![0u8; GOLDEN_HEADER_LEN + inputs.len() * rl + 4];
    let count = u32::try_from(inputs.len()).unwrap_or(u32::MAX);
    encode_header(version, h.obs_dim, h.act_dim, b.crc(), count, &mut out);
    for (i, (obs, act, mode)) in inputs.iter().enumerate() {
        let rec = if version == shield_core::golden::GOLDEN_VERSION {
            GoldenRecord::compute(b, obs, act, *mode)
        } else {
            GoldenRecord::compute_with_main(b, obs, act, *mode)
        }?;
        let at = GOLDEN_HEADER_LEN + i * rl;
        rec.encode(version, od, ad, &mut out[at..at + rl]);
    }
    let n = out.len() - 4;
    let crc = shield_core::crc32(&out[..n]);
    out[n..].copy_from_slice(&crc.to_le_bytes());
    Ok(out)
}
