//! Any byte string, and truncated or bit-flipped valid bundles, parse to `Ok` or a typed error and
//! never panic; whatever parses can be evaluated without panicking.

mod support;

use proptest::prelude::*;
use shield_core::{Bundle, Mode};
use std::sync::OnceLock;
use support::{recrc, Spec, Synth};

fn good() -> &'static (Vec<u8>, Vec<u8>) {
    static G: OnceLock<(Vec<u8>, Vec<u8>)> = OnceLock::new();
    G.get_or_init(|| {
        let s = Synth::new(&Spec::small(11));
        (s.f32_owned().to_bytes(), s.int8_owned(32).to_bytes())
    })
}

/// Parse, and if it parses, exercise every entry point with a fixed input.
fn exercise(bytes: &[u8]) {
    if let Ok(b) = Bundle::parse(bytes) {
        let h = b.header();
        let obs = vec![0.5f32; usize::from(h.obs_dim)];
        let act = vec![0.1f32; usize::from(h.act_dim)];
        let mut out = vec![0.0f32; usize::from(h.act_dim)];
        let _ = b.z_beta(&obs, &act);
        let _ = b.filter(&obs, &act, Mode::Train);
        let _ = b.filter(&obs, &act, Mode::Eval);
        let _ = b.shield_action(&obs, &mut out);
        let _ = b.main_action(&obs, &mut out);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        exercise(&bytes);
        // The same bytes behind a valid preamble reach the decoder.
        let mut framed = b"DRPB\x01\x00".to_vec();
        framed.extend_from_slice(&(bytes.len() as u32).to_le_bytes());
        framed.extend_from_slice(&bytes);
        framed.extend_from_slice(&[0; 4]);
        recrc(&mut framed);
        exercise(&framed);
    }

    #[test]
    fn truncated(which in 0..2usize, cut in any::<prop::sample::Index>()) {
        let g = if which == 0 { &good().0 } else { &good().1 };
        let n = cut.index(g.len());
        prop_assert!(Bundle::parse(&g[..n]).is_err());
        // Truncated but with a consistent length and CRC: the decoder or a check must catch it.
        let mut t = g[..n.max(14)].to_vec();
        let body = (t.len() - 14) as u32;
        t[6..10].copy_from_slice(&body.to_le_bytes());
        recrc(&mut t);
        exercise(&t);
    }

    #[test]
    fn bit_flipped(which in 0..2usize, pos in any::<prop::sample::Index>(), bit in 0..8u8, fix_crc: bool) {
        let g = if which == 0 { &good().0 } else { &good().1 };
        let mut f = g.clone();
        let i = pos.index(f.len());
        f[i] ^= 1 << bit;
        if fix_crc {
            recrc(&mut f);
        } else {
            prop_assert!(Bundle::parse(&f).is_err());
        }
        exercise(&f);
    }
}
