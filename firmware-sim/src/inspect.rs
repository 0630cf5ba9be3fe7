//! `firmware-sim inspect`: describe a bundle file or a flash image (header, sizes, networks, CRC
//! state, provenance) and say whether it would boot.

use std::fmt::Write as _;

use shield_core::{Bundle, Network, Tensors};
use shield_firmware::boot::Slot;
use shield_firmware::image::{self, ImageHeader};

use crate::cost::{network_macs, BundleCost};
use crate::flash::Flash;

fn network_line(name: &str, net: &Network<'_>) -> String {
    let layers: Vec<String> = net
        .layers
        .iter()
        .map(|l| {
            let kind = match l.tensors {
                Tensors::F32 { .. } => "f32",
                Tensors::I8 { .. } => "i8",
            };
            format!(
                "{}->{}{} {kind}",
                l.n_in,
                l.n_out,
                if l.relu { " relu" } else { "" }
            )
        })
        .collect();
    format!(
        "    {name:<14} {} ({} MACs)\n",
        layers.join(", "),
        network_macs(net)
    )
}

/// A description of a parsed bundle.
pub fn describe_bundle(bundle: &Bundle<'_>, len: usize) -> String {
    let h = bundle.header();
    let p = bundle.parts();
    let c = BundleCost::of(bundle);
    let mut s = String::new();
    let _ = writeln!(s, "  bundle: {len} bytes, CRC {:#010x} (ok)", bundle.crc());
    let _ = writeln!(
        s,
        "  task {}, {:?}, rounding {:?}, obs_dim {}, act_dim {}, rows {}",
        h.task.as_str(),
        h.precision,
        h.rounding,
        h.obs_dim,
        h.act_dim,
        h.rows
    );
    let _ = writeln!(
        s,
        "  actions in [{:?}, {:?}]; beta {} (phi_inv_beta {}), line search N {} ({}), thresholds train {} / eval {}, margin {}",
        h.act_low.as_slice(),
        h.act_high.as_slice(),
        h.beta,
        h.phi_inv_beta,
        h.line_search_n,
        bundle.line_search_rule().name(),
        h.train_threshold,
        h.eval_threshold,
        h.margin
    );
    let _ = writeln!(
        s,
        "  provenance: seed {}, {} env steps, revision {}",
        h.provenance.seed,
        h.provenance.env_steps,
        h.provenance.source_rev.as_str()
    );
    match bundle.fault_policy() {
        Some(f) => {
            let _ = writeln!(
                s,
                "  format v{}, fault policy: {}",
                bundle.format_version(),
                crate::certify_faults::describe_policy(f)
            );
            let _ = writeln!(
                s,
                "    plausibility table (low .. high, max step per step):"
            );
            for i in 0..usize::from(h.obs_dim) {
                let (lo, hi, st) = f.entry(i);
                let _ = writeln!(s, "      {i}: {lo} .. {hi}, {st}");
            }
        }
        None => {
            let _ = writeln!(
                s,
                "  format v{}: no fault policy (the firmware's defaults)",
                bundle.format_version()
            );
        }
    }
    let _ = writeln!(s, "  networks:");
    s.push_str(&network_line("DRC trunk", &p.drc.trunk));
    s.push_str(&network_line("DRC mu", &p.drc.mu));
    s.push_str(&network_line("DRC log-sigma", &p.drc.log_sigma));
    s.push_str(&network_line("shield policy", &p.shield));
    match &p.main {
        Some(m) => s.push_str(&network_line("main policy", m)),
        None => s.push_str("    main policy    none\n"),
    }
    let _ = writeln!(
        s,
        "  MACs: z_beta {}, shield policy {}, main policy {}, worst control step {}",
        c.z_beta,
        c.shield,
        c.main,
        c.worst_step(true)
    );
    s
}

/// Describe bundle bytes; `Ok` if they parse, `Err(description)` if not.
pub fn inspect_bundle(bytes: &[u8]) -> Result<String, String> {
    match Bundle::parse(bytes) {
        Ok(b) => Ok(describe_bundle(&b, bytes.len())),
        Err(e) => Err(format!("  bundle: {} bytes, INVALID: {e}\n", bytes.len())),
    }
}

/// Describe a flash image; `Ok` if a slot would boot, `Err(description)` if none would.
pub fn inspect_image(flash: &Flash) -> Result<String, String> {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "flash image: {} bytes, two slots of {} bytes",
        flash.bytes().len(),
        flash.slot_len()
    );
    let (report, _) = crate::sil::boot_flash(flash);
    for slot in [Slot::A, Slot::B] {
        let bytes = flash.slot(slot);
        let _ = writeln!(s, "{}", crate::report::slot_line(&report, slot));
        match ImageHeader::decode(bytes) {
            Ok(h) => {
                let _ = writeln!(
                    s,
                    "  header: sequence {}, kind {}, payload {} bytes, payload CRC {:#010x}",
                    h.sequence, h.kind, h.payload_len, h.payload_crc
                );
                if let Ok((_, payload)) = image::verify(bytes) {
                    match inspect_bundle(payload) {
                        Ok(d) | Err(d) => s.push_str(&d),
                    }
                }
            }
            Err(e) => {
                let _ = writeln!(s, "  header: {e}");
            }
        }
    }
    match report.chosen {
        Some(slot) => {
            let _ = writeln!(s, "boots slot {slot}");
            Ok(s)
        }
        None => {
            let _ = writeln!(s, "no valid slot: the firmware would SAFE-STOP");
            Err(s)
        }
    }
}
