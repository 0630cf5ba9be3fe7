//! Host side of the layer bench (`shield_firmware::layer_bench`): run it under QEMU, check every
//! layer's outputs against the host's, and report the instructions per multiply-accumulate of
//! each dense-layer kernel call alone.

use std::path::Path;

use anyhow::bail;
use shield_firmware::image::PayloadKind;
use shield_firmware::layer_bench::{self, LayerRecord};

use crate::m4::run_job;

/// Network names in [`LayerRecord::net`] order.
const NETS: [&str; 5] = ["trunk", "mu", "log-sigma", "shield", "main"];

/// Every layer of `bundle` on the Cortex-M4, outputs compared with the host's, with the
/// device's instruction counts.
///
/// # Errors
/// A bundle that does not parse, QEMU failures, or a layer whose outputs differ.
pub fn layer_bench(
    elf: &Path,
    name: &str,
    bundle: &[u8],
    seed: u64,
) -> anyhow::Result<Vec<LayerRecord>> {
    let b = shield_core::Bundle::parse(bundle).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut host = Vec::new();
    layer_bench::run(&b, seed, &mut || 0, &mut |r| host.push(*r));
    let recs = run_job(
        elf,
        name,
        bundle,
        false,
        PayloadKind::LayerBench,
        &seed.to_le_bytes(),
    )?;
    let dev: Vec<_> = recs.iter().filter(|r| r.tag == "LAYER").collect();
    if dev.len() != host.len() {
        bail!(
            "{name}: {} layer records from the device, {} on the host",
            dev.len(),
            host.len()
        );
    }
    let mut out = Vec::new();
    for (h, d) in host.iter().zip(dev) {
        let same = d.num("net") == u64::from(h.net)
            && d.num("l") == u64::from(h.layer)
            && d.num("b") == u64::from(h.lanes)
            && u32::from_str_radix(d.get("chk"), 16).ok() == Some(h.check);
        if !same {
            bail!(
                "{name}: {} layer {} ({} candidates): the device's outputs differ from the host's",
                NETS[usize::from(h.net).min(4)],
                h.layer,
                h.lanes
            );
        }
        out.push(LayerRecord {
            insns: d.num("ins"),
            ..*h
        });
    }
    Ok(out)
}

/// The table of `firmware-sim m4 --layers`: one row per layer and block size.
pub fn layer_report(records: &[LayerRecord]) -> String {
    use std::fmt::Write as _;
    let mut s = String::from(
        "Cortex-M4 (QEMU) dense-layer kernels alone, outputs bit-identical to the host\n\
         | network | layer | shape | candidates | MACs | instructions | insns / MAC |\n\
         |---|---|---|---|---|---|---|\n",
    );
    for r in records {
        let _ = writeln!(
            s,
            "| {} | {} | {}×{} | {} | {} | {} | {:.2} |",
            NETS[usize::from(r.net).min(4)],
            r.layer,
            r.n_out,
            r.n_in,
            r.lanes,
            r.macs(),
            r.insns,
            r.insns as f64 / r.macs().max(1) as f64
        );
    }
    s
}
