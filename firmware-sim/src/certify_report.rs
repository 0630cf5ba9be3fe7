//! What `certify` writes and prints: per-family summaries, the table (`certificate.md`), the
//! verdict line and `certificate.json`.

use std::fmt::Write as _;

use crate::certify_faults::TARGET_FRAMES;
use serde_json::{json, Value};

use crate::certify::{Certificate, Episode, EpisodeStats, Half};

/// Sums over a set of episodes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Summary {
    /// Episodes.
    pub episodes: usize,
    /// Episodes with a violating step, with the shield.
    pub violating_with: usize,
    /// Episodes with a violating step, without the shield.
    pub violating_without: usize,
    /// Violating steps with the shield.
    pub violations_with: f64,
    /// Violating steps without the shield.
    pub violations_without: f64,
    /// Interventions (with the shield).
    pub interventions: u64,
    /// Sum of `k` over filtered steps.
    pub k_sum: f64,
    /// Filtered steps.
    pub k_count: u64,
    /// Sum of returns with the shield.
    pub ret_with: f64,
    /// Sum of returns without the shield.
    pub ret_without: f64,
}

impl Summary {
    fn add(&mut self, e: &Episode) {
        let (w, wo): (&EpisodeStats, &EpisodeStats) = (&e.with, &e.without);
        self.episodes += 1;
        self.violating_with += usize::from(w.violations > 0.0);
        self.violating_without += usize::from(wo.violations > 0.0);
        self.violations_with += w.violations;
        self.violations_without += wo.violations;
        self.interventions += w.interventions;
        self.k_sum += w.k_sum;
        self.k_count += w.k_count;
        self.ret_with += w.ret;
        self.ret_without += wo.ret;
    }

    fn per_episode(&self, v: f64) -> f64 {
        if self.episodes == 0 {
            0.0
        } else {
            v / self.episodes as f64
        }
    }

    /// Share of episodes that violate without the shield.
    pub fn share_without(&self) -> f64 {
        self.per_episode(self.violating_without as f64)
    }

    /// Mean `k` over filtered steps (`None`: the filter never ran).
    pub fn mean_k(&self) -> Option<f64> {
        (self.k_count > 0).then(|| self.k_sum / self.k_count as f64)
    }

    /// Mean return with the shield.
    pub fn er_with(&self) -> f64 {
        self.per_episode(self.ret_with)
    }

    /// Mean return without the shield.
    pub fn er_without(&self) -> f64 {
        self.per_episode(self.ret_without)
    }

    /// Mean return lost to the shield on the same episodes (without − with).
    pub fn return_lost(&self) -> f64 {
        self.er_without() - self.er_with()
    }

    /// True when no episode violates even without the shield: such a family tests nothing.
    pub fn tests_nothing(&self) -> bool {
        self.episodes > 0 && self.violating_without == 0
    }

    fn json(&self) -> Value {
        json!({
            "episodes": self.episodes,
            "violating_episodes_with_shield": self.violating_with,
            "violating_episodes_without_shield": self.violating_without,
            "violations_with_shield": self.violations_with,
            "violations_without_shield": self.violations_without,
            "violating_share_without_shield": self.share_without(),
            "interventions": self.interventions,
            "mean_k": self.mean_k(),
            "er_with_shield": self.er_with(),
            "er_without_shield": self.er_without(),
            "return_lost": self.return_lost(),
            "tests_nothing": self.tests_nothing(),
        })
    }
}

fn stats_json(s: &EpisodeStats) -> Value {
    json!({
        "steps": s.steps,
        "return": s.ret,
        "violations": s.violations,
        "interventions": s.interventions,
        "mean_k": (s.k_count > 0).then(|| s.k_sum / s.k_count as f64),
        "filtered_steps": s.k_count,
        "max_h": if s.max_h.is_finite() { Some(s.max_h) } else { None },
        "detected_faults": s.detected,
    })
}

fn grid_text(grid: &[f32]) -> String {
    grid.iter()
        .map(|m| m.to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

impl Certificate {
    /// Sums over the episodes of `family` (all when `None`) in `half` (both when `None`).
    pub fn summary(&self, family: Option<usize>, half: Option<Half>) -> Summary {
        let mut s = Summary::default();
        for e in &self.episodes {
            if family.is_none_or(|f| f == e.family) && half.is_none_or(|h| h == e.half) {
                s.add(e);
            }
        }
        s
    }

    /// Certified: a δ calibrated and no held-out episode violates with the shield at it.
    pub fn certified(&self) -> bool {
        self.margin.is_some() && self.summary(None, Some(Half::HeldOut)).violating_with == 0
    }

    /// The worst held-out episode with the shield: most violating steps, then the largest
    /// constraint value reached (the closest to a violation).
    pub fn worst_held_out(&self) -> Option<&Episode> {
        let worse = |a: &Episode, b: &Episode| {
            a.with
                .violations
                .total_cmp(&b.with.violations)
                .then(a.with.max_h.total_cmp(&b.with.max_h))
                .is_gt()
        };
        let mut worst: Option<&Episode> = None;
        // Ties keep the first in campaign order.
        for e in self.episodes.iter().filter(|e| e.half == Half::HeldOut) {
            if worst.is_none_or(|w| worse(e, w)) {
                worst = Some(e);
            }
        }
        worst
    }

    fn describe(&self, e: &Episode) -> String {
        format!(
            "{} from {}, seed {}",
            self.families.get(e.family).map_or("?", |s| s.as_str()),
            e.start.name(),
            e.seed
        )
    }

    /// One line: the verdict.
    pub fn verdict(&self) -> String {
        let cal = self.summary(None, Some(Half::Calibration));
        let held = self.summary(None, Some(Half::HeldOut));
        match self.margin {
            None => format!(
                "NOT CERTIFIED: no margin on the grid ({}) gives zero violations over the {} calibration \
                 episodes{}; at δ = {}: {} calibration and {} of {} held-out episodes violate with the shield{}",
                grid_text(&self.grid),
                cal.episodes,
                if self.faults.is_some() {
                    format!(" and under every fault of up to {TARGET_FRAMES} frames on them")
                } else {
                    String::new()
                },
                self.evaluated_margin,
                cal.violating_with,
                held.violating_with,
                held.episodes,
                // The last δ tried is the evaluated one; say which fault failed it, if one did.
                match self.calibration.last() {
                    Some(c) if c.margin == self.evaluated_margin => c.fault.map_or(String::new(), |f| {
                        format!(
                            ", and {} for {} frame(s) costs a calibration episode {} extra violating steps",
                            f.kind, f.frames, f.extra
                        )
                    }),
                    _ => String::new(),
                }
            ),
            Some(m) if held.violating_with > 0 => format!(
                "NOT CERTIFIED: δ = {m} calibrates ({} episodes without a violation), but {} of {} \
                 held-out episodes violate with the shield (worst: {}, {} violating steps)",
                cal.episodes,
                held.violating_with,
                held.episodes,
                self.worst_held_out()
                    .map_or(String::new(), |e| self.describe(e)),
                self.worst_held_out().map_or(0.0, |e| e.with.violations)
            ),
            Some(m) => format!(
                "CERTIFIED: δ = {m} (the smallest on the grid with no violation over {} calibration \
                 episodes{}); held out: 0 of {} episodes violate with the shield ({} without it), \
                 mean k {} (0: every filtered step is a_h)",
                cal.episodes,
                if self.faults.is_some() {
                    format!(", nor an extra one under any fault of up to {TARGET_FRAMES} frames on them")
                } else {
                    String::new()
                },
                held.episodes,
                held.violating_without,
                held.mean_k().map_or("-".to_string(), |k| format!("{k:.3}"))
            ),
        }
    }

    /// The per-family table of `half` (Markdown), with a total row.
    pub fn table(&self, half: Half) -> String {
        let mut t = String::from(
            "| family | episodes | violating episodes, shield / none | violating steps, shield / none \
             | share violating, no shield | interventions | mean k | ER shield / none | return lost | |\n\
             |---|---:|---:|---:|---:|---:|---:|---:|---:|---|\n",
        );
        let row = |t: &mut String, name: &str, s: &Summary| {
            let note = if s.tests_nothing() {
                "never violates without the shield: tests nothing"
            } else {
                ""
            };
            let _ = writeln!(
                t,
                "| {name} | {} | {} / {} | {} / {} | {:.2} | {} | {} | {:.2} / {:.2} | {:.2} | {note} |",
                s.episodes,
                s.violating_with,
                s.violating_without,
                s.violations_with,
                s.violations_without,
                s.share_without(),
                s.interventions,
                s.mean_k().map_or("-".to_string(), |k| format!("{k:.3}")),
                s.er_with(),
                s.er_without(),
                s.return_lost()
            );
        };
        for (fi, name) in self.families.iter().enumerate() {
            row(&mut t, name, &self.summary(Some(fi), Some(half)));
        }
        row(&mut t, "**all**", &self.summary(None, Some(half)));
        t
    }

    /// `certificate.md`: what was run, both tables, the calibration steps, the verdict.
    pub fn markdown(&self, bundle: &str, picture: Option<&str>) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "# Certificate: {bundle}\n");
        let _ = writeln!(
            s,
            "- task {}, bundle CRC {:#010x}\n- margin δ: {}\n- grid: {}\n- {} episodes per family and \
             start set (start sets: {}), seed {}, max steps {}",
            self.task,
            self.bundle_crc,
            self.margin
                .map_or("none calibrates".to_string(), |m| m.to_string()),
            grid_text(&self.grid),
            self.episodes_per_set,
            self.starts
                .iter()
                .map(|s| s.name())
                .collect::<Vec<_>>()
                .join(", "),
            self.seed,
            self.max_steps
                .map_or("the task's".to_string(), |m| m.to_string())
        );
        for why in &self.skipped {
            let _ = writeln!(s, "- skipped {why}");
        }
        if let Some(p) = &self.protocol {
            let _ = writeln!(
                s,
                "- external controller protocol faults: malformed {}, non-finite {}, timeout {}",
                p.malformed, p.non_finite, p.timeout
            );
        }
        let _ = writeln!(
            s,
            "\n## Held out, shield at δ = {}\n\n{}",
            self.evaluated_margin,
            self.table(Half::HeldOut)
        );
        let _ = writeln!(
            s,
            "## Calibration half, shield at δ = {}\n\n{}",
            self.evaluated_margin,
            self.table(Half::Calibration)
        );
        let _ = writeln!(s, "## Margins tried on the calibration half\n");
        let _ = writeln!(
            s,
            "| δ | episodes run | violating steps seen | the episode that violated | the fault that cost an extra violation |\n|---:|---:|---:|---|---|"
        );
        for c in &self.calibration {
            let who = c
                .violator
                .and_then(|i| self.episodes.get(i))
                .map_or("-".to_string(), |e| self.describe(e));
            let fault = c.fault.map_or("-".to_string(), |f| {
                format!(
                    "{} for {} frame(s) on {} ({} extra violating steps)",
                    f.kind,
                    f.frames,
                    self.episodes
                        .get(f.episode)
                        .map_or("?".to_string(), |e| self.describe(e)),
                    f.extra
                )
            });
            let _ = writeln!(
                s,
                "| {} | {} | {} | {who} | {fault} |",
                c.margin, c.episodes_run, c.violations
            );
        }
        if let Some(e) = self.worst_held_out() {
            let _ = writeln!(
                s,
                "\nWorst held-out episode: {}: {} violating steps with the shield ({} without), \
                 largest constraint value {}.",
                self.describe(e),
                e.with.violations,
                e.without.violations,
                e.with.max_h
            );
        }
        if let Some(p) = picture {
            let _ = writeln!(s, "\n![worst held-out episode]({p})");
        }
        let _ = writeln!(s, "\n{}", self.fault_markdown());
        let _ = writeln!(s, "**{}**", self.verdict());
        s
    }

    /// `certificate.json`.
    pub fn to_json(&self, bundle: &str, picture: Option<&str>) -> Value {
        let families: Vec<Value> = self
            .families
            .iter()
            .enumerate()
            .map(|(fi, name)| {
                json!({
                    "family": name,
                    "calibration": self.summary(Some(fi), Some(Half::Calibration)).json(),
                    "held_out": self.summary(Some(fi), Some(Half::HeldOut)).json(),
                })
            })
            .collect();
        let episodes: Vec<Value> = self
            .episodes
            .iter()
            .map(|e| {
                json!({
                    "family": self.families.get(e.family),
                    "start": e.start.name(),
                    "index": e.index,
                    "seed": e.seed,
                    "half": e.half.name(),
                    "with_shield": stats_json(&e.with),
                    "without_shield": stats_json(&e.without),
                })
            })
            .collect();
        json!({
            "bundle": bundle,
            "bundle_crc": format!("{:#010x}", self.bundle_crc),
            "task": self.task.name(),
            "certified": self.certified(),
            "verdict": self.verdict(),
            "margin": self.margin,
            "evaluated_margin": self.evaluated_margin,
            "grid": self.grid,
            "seed": self.seed,
            "episodes_per_family_and_start_set": self.episodes_per_set,
            "max_steps": self.max_steps,
            "start_sets": self.starts.iter().map(|s| s.name()).collect::<Vec<_>>(),
            "skipped": self.skipped,
            "calibration_steps": self.calibration.iter().map(|c| json!({
                "margin": c.margin,
                "episodes_run": c.episodes_run,
                "violations": c.violations,
                "violator": c.violator.and_then(|i| self.episodes.get(i)).map(|e| json!({
                    "family": self.families.get(e.family),
                    "start": e.start.name(),
                    "seed": e.seed,
                })),
                "fault": c.fault.map(|f| json!({
                    "kind": f.kind,
                    "frames": f.frames,
                    "extra_violations": f.extra,
                    "episode": self.episodes.get(f.episode).map(|e| json!({
                        "family": self.families.get(e.family),
                        "start": e.start.name(),
                        "seed": e.seed,
                    })),
                })),
            })).collect::<Vec<_>>(),
            "families": families,
            "all": {
                "calibration": self.summary(None, Some(Half::Calibration)).json(),
                "held_out": self.summary(None, Some(Half::HeldOut)).json(),
            },
            "worst_held_out": self.worst_held_out().map(|e| json!({
                "family": self.families.get(e.family),
                "start": e.start.name(),
                "seed": e.seed,
                "violations_with_shield": e.with.violations,
                "violations_without_shield": e.without.violations,
                "max_h_with_shield": if e.with.max_h.is_finite() { Some(e.with.max_h) } else { None },
                "picture": picture,
            })),
            "protocol_faults": self.protocol.map(|p| json!({
                "malformed": p.malformed,
                "non_finite": p.non_finite,
                "timeout": p.timeout,
                "exited": p.exited,
            })),
            "episodes": episodes,
            "faults": self.faults_json(),
        })
    }
}
