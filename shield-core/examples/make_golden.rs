//! Regenerate the golden vectors under `weights/` (`golden-v1.bin` + `golden-v1.golden`, and the
//! version-2 files listed in `weights/README-golden.md`) from their fixed seeds:
//! `cargo run --release -p shield-core --example make_golden`.

#[path = "../tests/support/mod.rs"]
mod support;

use shield_core::golden::MainOutput;
use shield_core::{Bundle, GoldenFile, Mode};
use support::golden_gen::{count_ties, golden_sets, ties_synth, wide_inputs};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../weights");
    for set in golden_sets() {
        std::fs::write(dir.join(set.bundle_name), &set.bundle)?;
        std::fs::write(dir.join(set.golden_name), &set.golden)?;
        let b = Bundle::parse(&set.bundle)?;
        let g = GoldenFile::parse(&set.golden).map_err(|e| e.to_string())?;
        // What the records cover, so a reader sees every branch is exercised.
        let (mut pass1, mut mid, mut none, mut sw, mut keep, mut failsafe) = (0, 0, 0, 0, 0, 0);
        let (mut neg_zero_k1, mut pos_zero_k1, mut main, mut zero_z) = (0, 0, 0, 0);
        for r in g.records() {
            let d = r.decision;
            match (r.mode, d.candidates, d.intervened) {
                (_, 0, _) => failsafe += 1,
                (Mode::Train, _, true) => sw += 1,
                (Mode::Train, _, false) => keep += 1,
                (Mode::Eval, 1, false) => pass1 += 1,
                (Mode::Eval, c, _) if c == b.header().line_search_n + 1 && d.k == 0.0 => none += 1,
                (Mode::Eval, _, _) => mid += 1,
            }
            if d.k == 1.0 && !d.intervened {
                let act = d.action();
                neg_zero_k1 += usize::from(act.iter().any(|a| a.to_bits() == 0x8000_0000));
                pos_zero_k1 += usize::from(act.iter().any(|a| a.to_bits() == 0));
            }
            main += usize::from(matches!(r.main, MainOutput::Action(_)));
            zero_z += usize::from(r.z_beta == Some(0));
        }
        println!(
            "{} (v{}) for {} ({:?}, {:?} rounding, {} bytes, crc {:#010x}): {} records, {} bytes",
            set.golden_name,
            g.version,
            set.bundle_name,
            b.header().precision,
            b.header().rounding,
            set.bundle.len(),
            b.crc(),
            g.count,
            set.golden.len()
        );
        println!(
            "  train: kept {keep}, switched {sw}; eval: k=1 {pass1}, 0<k<1 or last {mid}, none {none}; \
             fail-safe {failsafe}; k=1 with -0.0 {neg_zero_k1}, with +0.0 {pos_zero_k1}; main actions {main}; \
             z_beta = +0.0: {zero_z}"
        );
        if set.golden_name.contains("ties") {
            let inputs = wide_inputs(&ties_synth(), b.header());
            println!(
                "  last trunk layer (no ReLU): {:?}",
                count_ties(&b, &inputs)
            );
        }
    }
    Ok(())
}
