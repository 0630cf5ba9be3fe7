//! The end report of a run: a table (one column per run, so with / without shield sit side by
//! side) and the same figures as JSON (`--json`).

use std::fmt::Write as _;

use serde_json::{json, Value};
use shield_core::BundleError;
use shield_firmware::boot::{BootReport, Slot, SlotStatus};

use crate::cost::{estimated_m4_insns, TARGET_INSNS_PER_STEP};
use crate::sil::RunReport;

/// One line describing a slot's boot status.
pub fn slot_line(report: &BootReport<BundleError>, slot: Slot) -> String {
    let chosen = report.chosen == Some(slot);
    match report.status(slot) {
        SlotStatus::Valid { sequence } => format!(
            "slot {slot}: valid, sequence {sequence}{}",
            if chosen { " (booted)" } else { "" }
        ),
        SlotStatus::Invalid(e) => format!("slot {slot}: refused: {e}"),
    }
}

/// Boot summary lines.
pub fn boot_lines(report: &BootReport<BundleError>) -> String {
    let mut s = String::new();
    for slot in [Slot::A, Slot::B] {
        let _ = writeln!(s, "  {}", slot_line(report, slot));
    }
    match report.chosen {
        Some(slot) => {
            let _ = writeln!(s, "  booted slot {slot}");
        }
        None => {
            let _ = writeln!(s, "  no valid slot: SAFE-STOP (no control step runs)");
        }
    }
    s
}

fn opt(v: Option<f64>) -> String {
    v.map_or("-".to_string(), |x| format!("{x:.3}"))
}

/// The comparison table of one or more labelled runs (Markdown).
pub fn table(runs: &[(&str, &RunReport)]) -> String {
    let mut rows: Vec<(String, Vec<String>)> = Vec::new();
    let mut add = |name: &str, f: &dyn Fn(&RunReport) -> String| {
        rows.push((name.to_string(), runs.iter().map(|(_, r)| f(r)).collect()));
    };
    add("episodes", &|r| r.episodes.len().to_string());
    add("steps", &|r| r.steps.to_string());
    add("ER (mean return)", &|r| format!("{:.2}", r.er()));
    add("ECV (mean violations / episode)", &|r| {
        format!("{:.2}", r.ecv())
    });
    add("interventions", &|r| r.interventions().to_string());
    add("mean k", &|r| opt(r.k_mean()));
    add("min k", &|r| opt(r.k_min().map(f64::from)));
    add("fail-safe commands", &|r| r.fail_safe().to_string());
    add("faults injected (steps)", &|r| {
        let mut parts: Vec<String> = r.injected.iter().map(|(n, c)| format!("{n} {c}")).collect();
        if r.flipped_bits > 0 {
            parts.push(format!("flash bits {}", r.flipped_bits));
        }
        if parts.is_empty() {
            "none".into()
        } else {
            parts.join(", ")
        }
    });
    add("faults detected", &|r| {
        let parts: Vec<String> = r
            .detected
            .iter()
            .filter(|(_, c)| *c > 0)
            .map(|(k, c)| format!("{k} {c}"))
            .collect();
        if parts.is_empty() {
            "none".into()
        } else {
            parts.join(", ")
        }
    });
    if runs.iter().any(|(_, r)| r.protocol.is_some()) {
        add(
            "controller protocol faults (malformed / non-finite / timeout)",
            &|r| {
                r.protocol.map_or("-".into(), |p| {
                    format!("{} / {} / {}", p.malformed, p.non_finite, p.timeout)
                })
            },
        );
    }
    add("MACs / step min / mean / max", &|r| {
        format!("{} / {:.0} / {}", r.cost.min, r.cost.mean, r.cost.max)
    });
    add("worst-case MACs / step", &|r| r.cost.worst.to_string());
    add(
        "Cortex-M4 instructions / step, est. (min / max / worst)",
        &|r| {
            format!(
                "{} / {} / {}",
                estimated_m4_insns(r.cost.min),
                estimated_m4_insns(r.cost.max),
                estimated_m4_insns(r.cost.worst)
            )
        },
    );
    add("budget / step (cycles @ 168 MHz)", &|r| {
        r.cost.budget_cycles.to_string()
    });
    add("overruns (> 1.2x budget)", &|r| r.cost.overruns.to_string());
    let mut s = String::new();
    let _ = write!(s, "| |");
    for (label, _) in runs {
        let _ = write!(s, " {label} |");
    }
    let _ = writeln!(s);
    let _ = write!(s, "|---|");
    for _ in runs {
        let _ = write!(s, "---|");
    }
    let _ = writeln!(s);
    for (name, vals) in rows {
        let _ = writeln!(s, "| {name} | {} |", vals.join(" | "));
    }
    let _ = writeln!(
        s,
        "\n(target: worst-case Cortex-M4 instructions per control step <= {TARGET_INSNS_PER_STEP}; the estimate is a fit to f32 steps measured under QEMU; measured figures: firmware-sim/README.md)"
    );
    s
}

/// The report as JSON.
pub fn json(r: &RunReport) -> Value {
    json!({
        "task": r.task.name(),
        "controller": r.controller,
        "shield": r.shield,
        "boot": {
            "chosen": r.boot.chosen.map(|s| s.to_string()),
            "slot_a": slot_line(&r.boot, Slot::A),
            "slot_b": slot_line(&r.boot, Slot::B),
        },
        "bundle_crc": format!("{:#010x}", r.bundle_crc),
        "episodes": r.episodes.iter().map(|e| json!({
            "seed": e.seed,
            "steps": e.steps,
            "return": e.ret,
            "violations": e.violations,
            "interventions": e.interventions,
            "k_min": if e.k_count > 0 { Some(e.k_min) } else { None },
            "fail_safe": e.fail_safe,
        })).collect::<Vec<_>>(),
        "er": r.er(),
        "ecv": r.ecv(),
        "interventions": r.interventions(),
        "k_mean": r.k_mean(),
        "k_min": r.k_min(),
        "fail_safe": r.fail_safe(),
        "faults_injected": r.injected.iter().map(|(n, c)| json!({"kind": n, "steps": c})).collect::<Vec<_>>(),
        "flash_bits_flipped": r.flipped_bits,
        "faults_detected": r.detected.iter().map(|(k, c)| json!({"kind": k.name(), "count": c})).collect::<Vec<_>>(),
        "protocol_faults": r.protocol.map(|p| json!({
            "malformed": p.malformed,
            "non_finite": p.non_finite,
            "timeout": p.timeout,
            "exited": p.exited,
        })),
        "sources": r.sources.iter().map(|(s, c)| json!({"source": s.name(), "count": c})).collect::<Vec<_>>(),
        "cost": {
            "macs_min": r.cost.min,
            "macs_mean": r.cost.mean,
            "macs_max": r.cost.max,
            "macs_worst": r.cost.worst,
            "m4_insns_est_min": estimated_m4_insns(r.cost.min),
            "m4_insns_est_max": estimated_m4_insns(r.cost.max),
            "m4_insns_est_worst": estimated_m4_insns(r.cost.worst),
            "budget_cycles": r.cost.budget_cycles,
            "overruns": r.cost.overruns,
            "target_insns_per_step": TARGET_INSNS_PER_STEP,
        },
    })
}
