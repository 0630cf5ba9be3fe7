//! `Bundle::parse` on arbitrary bytes must return `Ok` or a typed error, never panic; whatever
//! parses is evaluated through every entry point, which must not panic either.
//!
//! Input byte 0 picks the mode: even = the bytes as they are (framing, CRC); odd = the rest is a
//! postcard body, framed with a correct preamble and CRC here, so mutations reach the decoder and
//! every semantic check instead of dying at the CRC.
//! Run: `RUSTC_BOOTSTRAP=1 cargo fuzz run parse -- -max_total_time=300` (see shield-core/README.md).
#![no_main]

use libfuzzer_sys::fuzz_target;
use shield_core::{crc32, Bundle, Mode, FORMAT_VERSION, MAGIC};

fn exercise(bytes: &[u8]) {
    if let Ok(b) = Bundle::parse(bytes) {
        let h = b.header();
        let obs = [0.25f32; shield_core::MAX_OBS];
        let act = [0.1f32; shield_core::MAX_ACT];
        let obs = &obs[..usize::from(h.obs_dim)];
        let act = &act[..usize::from(h.act_dim)];
        let mut out = [0.0f32; shield_core::MAX_ACT];
        let out = &mut out[..usize::from(h.act_dim)];
        let _ = b.z_beta(obs, act);
        let _ = b.filter(obs, act, Mode::Train);
        let _ = b.filter(obs, act, Mode::Eval);
        let _ = b.shield_action(obs, out);
        let _ = b.main_action(obs, out);
    }
}

fuzz_target!(|data: &[u8]| {
    match data.split_first() {
        Some((mode, body)) if mode & 1 == 1 => {
            let mut framed = Vec::with_capacity(body.len() + 14);
            framed.extend_from_slice(&MAGIC);
            framed.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
            framed.extend_from_slice(&(body.len() as u32).to_le_bytes());
            framed.extend_from_slice(body);
            let crc = crc32(&framed);
            framed.extend_from_slice(&crc.to_le_bytes());
            exercise(&framed);
        }
        _ => exercise(data),
    }
});
