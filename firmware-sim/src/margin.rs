//! Margin sweeps: the same controller in front of the shield flashed with each margin δ of a
//! grid (the bundle rewritten by `bundle_build::with_margin`, so the line search accepts a
//! candidate only when `z_beta + δ ≤ eval_threshold`), plus the run without the shield.
//!
//! Why here: the margin is a choice made when flashing (how much certificate error to allow on
//! this controller), and the software-in-the-loop run is where its cost in return is measured.

use anyhow::{bail, Result};
use bundle_build::with_margin;
use serde_json::json;
use shield_firmware::image::PayloadKind;
use tasks::TaskId;

use crate::controllers::ControllerKind;
use crate::flash::{Flash, DEFAULT_SLOT_LEN};
use crate::sil::{self, RunOutcome, RunReport, SilConfig};

/// One cell of a margin sweep: a controller in front of the shield flashed with margin δ
/// (`margin: None` is the same controller without the shield).
#[derive(Clone, Debug, PartialEq)]
pub struct SweepPoint {
    /// The main controller.
    pub controller: ControllerKind,
    /// δ, or `None` for the run without the shield.
    pub margin: Option<f32>,
    /// Mean episode return.
    pub er: f64,
    /// Mean violating steps per episode.
    pub ecv: f64,
    /// Episodes with at least one violating step.
    pub violating_episodes: usize,
    /// Steps where the line search moved the action.
    pub interventions: u64,
    /// Mean line-search `k` (`None` without the shield).
    pub k_mean: Option<f64>,
}

/// What to sweep.
#[derive(Clone, Debug)]
pub struct Sweep {
    /// The plant.
    pub task: TaskId,
    /// Controllers in front of the shield.
    pub controllers: Vec<ControllerKind>,
    /// Margins δ to flash.
    pub margins: Vec<f32>,
    /// Episodes per cell.
    pub episodes: usize,
    /// Seed of the runs.
    pub seed: u64,
}

/// Run `bundle` in the loop for every controller: once without the shield, then with the shield
/// at each margin. Every cell is a fresh flash and boot, as a deployment would be.
///
/// # Errors
/// A bad bundle or margin, or a run that ends in safe-stop.
pub fn sweep(bundle: &[u8], s: &Sweep) -> Result<Vec<SweepPoint>> {
    let mut out = Vec::new();
    for &controller in &s.controllers {
        let cells = std::iter::once(None).chain(s.margins.iter().copied().map(Some));
        for margin in cells {
            let bytes = match margin {
                Some(m) => with_margin(bundle, m)?,
                None => bundle.to_vec(),
            };
            let r = run_once(&bytes, s, controller, margin.is_some())?;
            out.push(SweepPoint {
                controller,
                margin,
                er: r.er(),
                ecv: r.ecv(),
                violating_episodes: r.episodes.iter().filter(|e| e.violations > 0.0).count(),
                interventions: r.interventions(),
                k_mean: if margin.is_some() { r.k_mean() } else { None },
            });
        }
    }
    Ok(out)
}

fn run_once(
    bytes: &[u8],
    s: &Sweep,
    controller: ControllerKind,
    shield: bool,
) -> Result<RunReport> {
    let mut flash = Flash::erased(DEFAULT_SLOT_LEN.max(bytes.len() + 4096))?;
    flash.write_image(
        shield_firmware::boot::Slot::A,
        bytes,
        PayloadKind::Bundle,
        1,
    )?;
    let cfg = SilConfig {
        task: s.task,
        episodes: s.episodes,
        controller,
        shield,
        faults: Default::default(),
        seed: s.seed,
        max_steps: None,
        record: false,
        unusable: shield_firmware::control::Unusable::SafeDefault,
    };
    match sil::run::<std::io::Sink>(&flash, &cfg, None, &mut |_, _| {})? {
        RunOutcome::Ran(r) => Ok(*r),
        RunOutcome::SafeStop(b) => bail!("the flashed bundle does not boot: {b:?}"),
    }
}

/// The sweep as a Markdown table, one row per cell.
pub fn table(points: &[SweepPoint]) -> String {
    let mut t = String::from(
        "| controller | margin δ | ER | ECV | episodes violating | interventions | mean k |\n|---|---:|---:|---:|---:|---:|---:|\n",
    );
    for p in points {
        let m = p.margin.map_or("no shield".to_string(), |m| m.to_string());
        let k = p.k_mean.map_or("-".to_string(), |k| format!("{k:.3}"));
        t.push_str(&format!(
            "| {} | {m} | {:.2} | {:.2} | {} | {} | {k} |\n",
            p.controller, p.er, p.ecv, p.violating_episodes, p.interventions
        ));
    }
    t
}

/// The sweep as JSON (an array of cells; `margin` null for the run without the shield).
pub fn to_json(points: &[SweepPoint]) -> serde_json::Value {
    points
        .iter()
        .map(|p| {
            json!({
                "controller": p.controller.to_string(),
                "margin": p.margin,
                "er": p.er,
                "ecv": p.ecv,
                "violating_episodes": p.violating_episodes,
                "interventions": p.interventions,
                "k_mean": p.k_mean,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{bundle, Synthetic};
    use shield_core::{Bundle, Mode};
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
    fn a_sweep_has_a_no_shield_row_per_controller_and_a_huge_margin_always_blends_to_a_h() {
        let b = bundle(&Synthetic::new(TaskId::CartpoleMove));
        let s = Sweep {
            task: TaskId::CartpoleMove,
            controllers: vec![ControllerKind::Aggressive, ControllerKind::Zero],
            margins: vec![0.0, 1e6],
            episodes: 1,
            seed: 3,
        };
        let pts = sweep(&b, &s).unwrap();
        assert_eq!(pts.len(), 6);
        for (i, p) in pts.iter().enumerate() {
            assert_eq!(p.controller, s.controllers[i / 3]);
            assert_eq!(p.margin, [None, Some(0.0), Some(1e6)][i % 3]);
        }
        assert_eq!((pts[0].interventions, pts[0].k_mean), (0, None));
        // δ = 10⁶: no candidate passes, every filtered step executes a_h (k = 0).
        assert_eq!(pts[2].k_mean, Some(0.0));
        assert_eq!(pts[5].k_mean, Some(0.0));
        // Same inputs, same cells.
        assert_eq!(sweep(&b, &s).unwrap(), pts);
        let t = table(&pts);
        assert_eq!(t.lines().count(), 2 + 6);
        assert!(t.contains("| aggressive | no shield |"), "{t}");
        assert_eq!(to_json(&pts).as_array().unwrap().len(), 6);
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
