//! Word-aligned f32 weights: a bundle's copy whose f32 weight tensors start at offsets that are
//! multiples of four, so the Cortex-M4 kernels can load them with `VLDMIA` (shield-kernels).
//!
//! Not a format change: the padding is in the encoding the format already allows
//! (docs/bundle-v1.md section 2: redundant varint groups are accepted). Before each f32 layer's
//! `weights`, the `Tensors` variant index `0` (one byte `00`) is written as `80 00`, `80 80 00`
//! or `80 80 80 00` (at most 5 bytes, a valid u32 varint), whichever puts the weights on a
//! multiple of four from the start of the bundle. Every value parses the same; only the CRC
//! and the body length change. int8 bundles come back unchanged.

use std::fmt;

use shield_core::{Bundle, BundleError, Tensors, CRC_LEN, PREAMBLE_LEN};

/// Why [`with_aligned_f32_weights`] refused.
#[derive(Clone, Debug, PartialEq)]
pub enum AlignError {
    /// The input is not a bundle.
    Parse(BundleError),
    /// A weight tensor is not preceded by the shortest encodings of its variant index and
    /// length (a bundle already padded another way): nothing to insert before.
    NotShortest {
        /// Byte offset of the tensor's data in the bundle.
        offset: usize,
    },
    /// The padded bundle does not parse to the same values (never expected: a bug).
    Changed,
}

impl fmt::Display for AlignError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            AlignError::Parse(e) => write!(f, "not a bundle: {e}"),
            AlignError::NotShortest { offset } => write!(
                f,
                "the f32 weights at byte {offset} are not preceded by the shortest encodings; write the bundle with shield-core's writer first"
            ),
            AlignError::Changed => write!(f, "the aligned bundle does not parse to the same values"),
        }
    }
}

impl std::error::Error for AlignError {}

/// Shortest unsigned LEB128 length of `v`.
fn varint_len(mut v: usize) -> usize {
    let mut n = 1;
    while v >= 0x80 {
        v >>= 7;
        n += 1;
    }
    n
}

/// `bundle` with every f32 weight tensor at an offset that is a multiple of four (see the
/// module docs); the same values, a fresh CRC.
///
/// # Errors
/// [`AlignError`].
pub fn with_aligned_f32_weights(bundle: &[u8]) -> Result<Vec<u8>, AlignError> {
    let parsed = Bundle::parse(bundle).map_err(AlignError::Parse)?;
    let p = parsed.parts();
    let nets = [
        Some(&p.drc.trunk),
        Some(&p.drc.mu),
        Some(&p.drc.log_sigma),
        Some(&p.shield),
        p.main.as_ref(),
    ];
    // Offsets (in `bundle`) of each f32 weight tensor's variant byte and data, in body order.
    let mut sites = Vec::new();
    for net in nets.into_iter().flatten() {
        for layer in net.layers.iter() {
            if let Tensors::F32 { weights, .. } = &layer.tensors {
                let data = weights.as_ptr() as usize - bundle.as_ptr() as usize;
                let variant = data - varint_len(weights.len()) - 1;
                if bundle.get(variant) != Some(&0) {
                    return Err(AlignError::NotShortest { offset: data });
                }
                sites.push((variant, data));
            }
        }
    }
    let content_end = bundle.len() - CRC_LEN;
    let mut out = Vec::with_capacity(bundle.len() + 3 * sites.len());
    let mut from = 0;
    for (variant, data) in sites {
        out.extend_from_slice(&bundle[from..variant]);
        let at = data + (out.len() - variant); // where the data lands without padding
        let pad = (4 - at % 4) % 4;
        out.extend(std::iter::repeat_n(0x80u8, pad));
        from = variant; // the `00` that ends the variant index is copied next
    }
    out.extend_from_slice(&bundle[from..content_end]);
    let body = u32::try_from(out.len() - PREAMBLE_LEN).map_err(|_| AlignError::Changed)?;
    out[6..10].copy_from_slice(&body.to_le_bytes());
    let crc = shield_core::crc32(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    let same = Bundle::parse(&out).is_ok_and(|b| b.parts() == parsed.parts());
    if same {
        Ok(out)
    } else {
        Err(AlignError::Changed)
    }
}

#[cfg(test)]
mod tests {
    use super::with_aligned_f32_weights;
    use shield_core::{Bundle, Tensors};

    /// Every bundle under `weights/`: the aligned copy parses to the same values with every f32
    /// weight tensor on a multiple of four; int8 bundles come back byte for byte; aligning
    /// twice changes nothing more.
    #[test]
    fn aligned_copies_of_every_shipped_bundle() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../weights");
        let mut f32_bundles = 0;
        for e in std::fs::read_dir(dir).unwrap() {
            let path = e.unwrap().path();
            if path.extension().and_then(|x| x.to_str()) != Some("bin") {
                continue;
            }
            let bytes = std::fs::read(&path).unwrap();
            let aligned = with_aligned_f32_weights(&bytes).unwrap();
            let (a, b) = (
                Bundle::parse(&aligned).unwrap(),
                Bundle::parse(&bytes).unwrap(),
            );
            assert_eq!(a.parts(), b.parts(), "{}", path.display());
            let p = a.parts();
            let nets = [&p.drc.trunk, &p.drc.mu, &p.drc.log_sigma, &p.shield];
            let mut any = false;
            for net in nets.into_iter().chain(p.main.as_ref()) {
                for l in net.layers.iter() {
                    if let Tensors::F32 { weights, .. } = &l.tensors {
                        let at = weights.as_ptr() as usize - aligned.as_ptr() as usize;
                        assert_eq!(at % 4, 0, "{}: weights at {at}", path.display());
                        any = true;
                    }
                }
            }
            if any {
                f32_bundles += 1;
                assert!(aligned.len() > bytes.len() || aligned == bytes);
            } else {
                assert_eq!(
                    aligned,
                    bytes,
                    "{}: int8 bundles are unchanged",
                    path.display()
                );
            }
            assert_eq!(with_aligned_f32_weights(&aligned).unwrap(), aligned);
        }
        assert!(f32_bundles >= 4, "{f32_bundles} f32 bundles");
    }
}
