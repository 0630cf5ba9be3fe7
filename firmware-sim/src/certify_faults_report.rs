//! The fault part of `certify`'s report: the table of extra violations by fault kind and
//! duration, its verdict line and its JSON.

use std::fmt::Write as _;

use serde_json::{json, Value};

use crate::certify::Certificate;
use crate::certify_faults::TARGET_FRAMES;

impl Certificate {
    /// The fault table (Markdown): per kind and duration, the episodes with extra violations, the
    /// extra violating steps and the episodes where the firmware detected the fault.
    pub fn fault_table(&self) -> Option<String> {
        let f = self.faults.as_ref()?;
        let mut t = format!(
            "Faults, shield at δ = {}: episodes with extra violations of {} (extra violating steps; episodes where the firmware detected a fault)\n\n| fault |",
            self.evaluated_margin,
            self.episodes.len()
        );
        for d in &f.campaign.durations {
            let _ = write!(t, " {d} frame{} |", if *d == 1 { "" } else { "s" });
        }
        t.push_str("\n|---|");
        for _ in &f.campaign.durations {
            t.push_str("---:|");
        }
        t.push('\n');
        for kind in &f.campaign.kinds {
            let _ = write!(t, "| {kind} |");
            for &d in &f.campaign.durations {
                let c = f.cell(kind, d);
                let bold = if c.with_extra == 0 && d <= TARGET_FRAMES {
                    "**"
                } else {
                    ""
                };
                let _ = write!(
                    t,
                    " {bold}{}{bold} ({}; {}) |",
                    c.with_extra, c.extra, c.detected
                );
            }
            t.push('\n');
        }
        Some(t)
    }

    /// Frames the firmware did not trust without any injected fault, with the shield at δ, and
    /// the steps run: false alarms.
    pub fn false_alarms(&self) -> (u64, u64) {
        self.episodes.iter().fold((0, 0), |(d, n), e| {
            (d + e.with.detected, n + e.with.steps as u64)
        })
    }

    /// One line on the fault campaign (`None` when it did not run).
    pub fn fault_verdict(&self) -> Option<String> {
        let f = self.faults.as_ref()?;
        let (alarms, steps) = self.false_alarms();
        let short: Vec<_> = f
            .runs
            .iter()
            .filter(|r| r.frames <= TARGET_FRAMES)
            .collect();
        let bad = short.iter().filter(|r| r.extra > 0.0).count();
        let head = if f.target_met() {
            format!(
                "FAULTS: no extra violation for any fault of up to {TARGET_FRAMES} frames ({} faulty episodes)",
                short.len()
            )
        } else {
            format!(
                "FAULTS: {bad} of {} faulty episodes of up to {TARGET_FRAMES} frames have extra violations",
                short.len()
            )
        };
        Some(format!(
            "{head}; without faults {alarms} of {steps} frames were not trusted (false alarms)"
        ))
    }

    /// The fault section of `certificate.md`.
    pub fn fault_markdown(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "## Faults\n");
        match &self.fault_policy {
            Some(p) => {
                let _ = writeln!(s, "Fault policy in the bundle: {p}.\n");
            }
            None => {
                let _ = writeln!(
                    s,
                    "No fault policy in the bundle (format v1): the firmware's defaults.\n"
                );
            }
        }
        match (self.fault_table(), self.fault_verdict()) {
            (Some(t), Some(v)) => {
                let _ = writeln!(s, "{t}\n**{v}**");
            }
            _ => {
                let _ = writeln!(s, "Not run (`--no-faults`).");
            }
        }
        s
    }

    /// The fault part of `certificate.json`.
    pub fn faults_json(&self) -> Value {
        let Some(f) = &self.faults else {
            return Value::Null;
        };
        let (alarms, steps) = self.false_alarms();
        let cells: Vec<Value> = f
            .campaign
            .kinds
            .iter()
            .flat_map(|k| f.campaign.durations.iter().map(move |d| (k, *d)))
            .map(|(k, d)| {
                let c = f.cell(k, d);
                json!({
                    "kind": k,
                    "frames": d,
                    "episodes": c.episodes,
                    "episodes_with_extra_violations": c.with_extra,
                    "extra_violations": c.extra,
                    "episodes_detected": c.detected,
                })
            })
            .collect();
        let runs: Vec<Value> = f
            .runs
            .iter()
            .map(|r| {
                json!({
                    "episode": r.episode,
                    "spec": r.spec,
                    "steps": r.steps,
                    "violations": r.violations,
                    "extra_violations": r.extra,
                    "detected": r.detected,
                })
            })
            .collect();
        json!({
            "policy": self.fault_policy,
            "kinds": f.campaign.kinds,
            "durations": f.campaign.durations,
            "target_frames": TARGET_FRAMES,
            "target_met": f.target_met(),
            "verdict": self.fault_verdict(),
            "false_alarms": alarms,
            "steps_without_faults": steps,
            "table": cells,
            "runs": runs,
        })
    }
}
