//! Regenerate `weights/golden-v1.bin` and `weights/golden-v1.golden` from the fixed seed:
//! `cargo run --release -p shield-core --example make_golden`.

#[path = "../tests/support/mod.rs"]
mod support;

use shield_core::{Bundle, GoldenFile, Mode};
use support::golden_gen::{golden_bundle, golden_file};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../weights");
    let bundle = golden_bundle();
    let golden = golden_file(&bundle);
    std::fs::write(dir.join("golden-v1.bin"), &bundle)?;
    std::fs::write(dir.join("golden-v1.golden"), &golden)?;
    let b = Bundle::parse(&bundle)?;
    let g = GoldenFile::parse(&golden).map_err(|e| e.to_string())?;
    // What the records cover, so a reader sees every branch is exercised.
    let (mut pass1, mut mid, mut none, mut sw, mut keep, mut failsafe) = (0, 0, 0, 0, 0, 0);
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
    }
    println!(
        "bundle {} bytes (crc {:#010x}), golden {} records, {} bytes",
        bundle.len(),
        b.crc(),
        g.count,
        golden.len()
    );
    println!("train: kept {keep}, switched {sw}; eval: k=1 {pass1}, 0<k<1 or last {mid}, none {none}; fail-safe {failsafe}");
    Ok(())
}
