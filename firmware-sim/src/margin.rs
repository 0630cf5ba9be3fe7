//! A deployment safety margin: the same bundle with its margin δ set, so the line search accepts a
//! candidate only when `z_beta + δ ≤ eval_threshold` (and the training switch likewise).
//!
//! Why here: the margin is a choice made when flashing (how much certificate error to allow on
//! this controller), and the software-in-the-loop run is where its cost in return is measured.
//! The weights and every other header field are kept; the bundle is rewritten by shield-core's
//! own writer, so it gets a fresh CRC and passes the parser's rules.

use anyhow::{bail, Context, Result};
use shield_core::{encoded_len, write_bundle, Bundle};

/// `bundle` with its margin set to `margin` (in the certificate's units, those of `z_beta`).
///
/// # Errors
/// A bundle that does not parse, or a margin that is not finite or is negative (a negative
/// margin would loosen the certificate, which is never what a safety margin is for).
pub fn with_margin(bundle: &[u8], margin: f32) -> Result<Vec<u8>> {
    if !margin.is_finite() || margin < 0.0 {
        bail!(
            "margin {margin}: must be finite and >= 0 (it is added to the certificate; a negative \
             margin would let more actions pass than the trained threshold)"
        );
    }
    let parsed = Bundle::parse(bundle).map_err(|e| anyhow::anyhow!("not a bundle: {e}"))?;
    let mut parts = parsed.parts().clone();
    parts.header.margin = margin;
    let mut out = vec![0u8; encoded_len(&parts)];
    let n = write_bundle(&parts, &mut out)
        .map_err(|e| anyhow::anyhow!("{e}"))
        .context("rewriting the bundle with the new margin")?;
    out.truncate(n);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{bundle, Synthetic};
    use shield_core::Mode;
    use tasks::TaskId;

    #[test]
    fn only_the_margin_changes_and_a_large_one_rejects_every_candidate() {
        let b = bundle(&Synthetic::new(TaskId::CartpoleMove));
        let m = with_margin(&b, 1e6).unwrap();
        let (orig, new) = (Bundle::parse(&b).unwrap(), Bundle::parse(&m).unwrap());
        let mut want = orig.header().clone();
        want.margin = 1e6;
        assert_eq!(new.header(), &want);
        assert_eq!(new.parts().drc, orig.parts().drc);
        assert_eq!(new.parts().shield, orig.parts().shield);
        assert_eq!(new.parts().main, orig.parts().main);
        assert_ne!(new.crc(), orig.crc());
        // δ = 10⁶: nothing passes, the line search ends at a_h (k = 0) on every candidate.
        let (obs, act) = ([0.1f32, 0.0, 0.0, 0.0], [0.5f32]);
        let d = new.filter(&obs, &act, Mode::Eval).unwrap();
        assert_eq!(d.k, 0.0);
        let mut a_h = [0.0f32];
        new.shield_action(&obs, &mut a_h).unwrap();
        assert_eq!(d.action[0].to_bits(), a_h[0].to_bits());
        // Setting it back gives the original bytes.
        assert_eq!(with_margin(&m, orig.header().margin).unwrap(), b);
    }

    #[test]
    fn bad_margins_and_bad_bundles_are_refused_with_the_reason() {
        let b = bundle(&Synthetic::new(TaskId::CartpoleMove));
        for bad in [-0.5, f32::NAN, f32::INFINITY] {
            let e = with_margin(&b, bad).unwrap_err().to_string();
            assert!(e.contains("must be finite and >= 0"), "{e}");
        }
        let e = with_margin(&b[..b.len() - 1], 1.0).unwrap_err().to_string();
        assert!(e.contains("not a bundle"), "{e}");
    }
}
