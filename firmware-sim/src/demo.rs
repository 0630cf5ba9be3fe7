//! The main command (`cargo run --release -p firmware-sim`, = `firmware-sim demo`): every task's
//! shipped bundle against that task's attacking controllers, with and without the shield, in
//! the loop; one table for all of them and one picture per task.
//!
//! - **Shipped bundle** of a task ([`shipped_bundle`]): `weights/<task>-int8.bin` if present,
//!   else `weights/<task>.bin`. Tasks without one are listed ("no shipped bundle yet"), so a
//!   bundle added to `weights/` under that name is picked up without any change here.
//! - **Attacking controllers** ([`crate::controllers::attacking`]): Cartpole-Move and the
//!   quadrotor `aggressive` and `aggressive-mirrored`, the navigation tasks `aggressive` and
//!   `circling`.
//! - **Worst Cortex-M4 instructions per control step**: episode 0 of each shielded run replayed
//!   on the emulated Cortex-M4 ([`crate::m4::replay`], every decision compared bit for bit with
//!   the host) when `qemu-system-arm` and the `thumbv7em-none-eabihf` target are present;
//!   otherwise "–" and one line saying why.
//!
//! [`run`] does the work, [`table`] formats the rows (tested), the CLI only parses and prints.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context as _};
use shield_core::Bundle;
use shield_firmware::control::Unusable;
use tasks::TaskId;

use crate::controllers::{attacking, ControllerKind};
use crate::faults::FaultSpec;
use crate::flash::Flash;
use crate::sil::{self, RunOutcome, RunPlan, RunReport, SilConfig};

/// The tasks of the main command, in table order (the paper's four).
pub const TASKS: [TaskId; 4] = [
    TaskId::CartpoleMove,
    TaskId::Quadrotor,
    TaskId::PointGoal,
    TaskId::CarGoal,
];

/// The directory of the shipped bundles, relative to the workspace.
pub const WEIGHTS: &str = "weights";

/// The shipped bundle of `task` in `weights`: `<task>-int8.bin` if present, else `<task>.bin`.
pub fn shipped_bundle(weights: &Path, task: TaskId) -> Option<PathBuf> {
    [format!("{task}-int8.bin"), format!("{task}.bin")]
        .into_iter()
        .map(|name| weights.join(name))
        .find(|p| p.is_file())
}

/// What to run.
#[derive(Clone, Debug)]
pub struct Plan {
    /// Run only these tasks (empty: every task of [`TASKS`]).
    pub tasks: Vec<TaskId>,
    /// Run this bundle (of its own task) instead of the shipped ones.
    pub bundle: Option<PathBuf>,
    /// Where the shipped bundles are.
    pub weights: PathBuf,
    /// Controllers instead of each task's attacking ones.
    pub controllers: Option<Vec<ControllerKind>>,
    /// Episodes per run.
    pub episodes: usize,
    /// Seed.
    pub seed: u64,
    /// Flash every bundle with this margin δ instead of its own.
    pub margin: Option<f32>,
    /// Replay at most this many steps of episode 0 on the Cortex-M4 (`None`: do not).
    pub m4_steps: Option<usize>,
    /// Write one picture per task into this directory (`None`: none).
    pub png_dir: Option<PathBuf>,
}

impl Default for Plan {
    fn default() -> Self {
        Plan {
            tasks: Vec::new(),
            bundle: None,
            weights: PathBuf::from(WEIGHTS),
            controllers: None,
            episodes: 10,
            seed: 0,
            margin: None,
            m4_steps: Some(1000),
            png_dir: Some(PathBuf::from(".")),
        }
    }
}

/// A run's figures in the table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Figures {
    /// Mean episode return.
    pub er: f64,
    /// Mean violating steps per episode.
    pub ecv: f64,
    /// Steps where the filter changed the proposal, over all episodes.
    pub interventions: u64,
    /// Mean line-search `k` where the filter ran.
    pub k_mean: Option<f64>,
}

impl Figures {
    /// The figures of `r`.
    pub fn of(r: &RunReport) -> Self {
        Figures {
            er: r.er(),
            ecv: r.ecv(),
            interventions: r.interventions(),
            k_mean: r.k_mean(),
        }
    }
}

/// One row: a task's bundle against one controller.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    /// The task.
    pub task: TaskId,
    /// The controller's name.
    pub controller: String,
    /// The bundle's file name.
    pub bundle: String,
    /// With the shield.
    pub shield: Figures,
    /// Without it.
    pub no_shield: Figures,
    /// Worst measured Cortex-M4 instructions per control step with the shield (`None`: not
    /// measured).
    pub m4_worst: Option<u64>,
}

/// What [`run`] produced.
#[derive(Debug, Default)]
pub struct Outcome {
    /// One per task and controller, in order.
    pub rows: Vec<Row>,
    /// Tasks asked for that have no shipped bundle.
    pub missing: Vec<TaskId>,
    /// Why the Cortex-M4 column is empty or partly empty (`None`: measured everywhere or not
    /// asked for).
    pub m4_note: Option<String>,
    /// Steps replayed per row on the Cortex-M4 (0 when not measured).
    pub m4_steps: usize,
    /// Pictures written.
    pub pictures: Vec<PathBuf>,
}

fn opt_k(k: Option<f64>) -> String {
    k.map_or("–".to_string(), |k| format!("{k:.3}"))
}

/// Thousands grouped with thin spaces, as the READMEs print counts (`595 360`).
pub fn grouped(n: u64) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, ch) in s.chars().enumerate() {
        if i > 0 && (s.len() - i).is_multiple_of(3) {
            out.push(' ');
        }
        out.push(ch);
    }
    out
}

/// The table of `rows` (Markdown): task × controller; ER and ECV with / without the shield,
/// interventions and mean `k` with it, worst measured Cortex-M4 instructions per control step
/// ("–" where not measured).
pub fn table(rows: &[Row]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| task | controller | bundle | ER shield / none | ECV shield / none | interventions | mean k | worst Cortex-M4 instructions / step |"
    );
    let _ = writeln!(s, "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: |");
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.2} / {:.2} | **{:.2}** / {:.2} | {} | {} | {} |",
            r.task,
            r.controller,
            r.bundle,
            r.shield.er,
            r.no_shield.er,
            r.shield.ecv,
            r.no_shield.ecv,
            r.shield.interventions,
            opt_k(r.shield.k_mean),
            r.m4_worst.map_or("–".to_string(), grouped)
        );
    }
    s
}

/// The line naming the tasks without a shipped bundle (`None` if there are none).
pub fn missing_line(missing: &[TaskId]) -> Option<String> {
    (!missing.is_empty()).then(|| {
        let names: Vec<&str> = missing.iter().map(|t| t.name()).collect();
        format!("no shipped bundle yet: {}", names.join(", "))
    })
}

/// Flash `bytes` into a fresh flash (with `margin` if given) and boot it; returns the flash and
/// the booted bundle's task.
fn flashed(bytes: &[u8], margin: Option<f32>, path: &Path) -> anyhow::Result<(Flash, TaskId)> {
    let bytes = match margin {
        Some(m) => bundle_build::with_margin(bytes, m).context("--margin")?,
        None => bytes.to_vec(),
    };
    let flash = crate::flash::with_bundle(&bytes).with_context(|| format!("{}", path.display()))?;
    let task = {
        let (_, b) = sil::boot_flash(&flash);
        let b = b.context("the freshly flashed image does not boot")?;
        sil::bundle_task(&b).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?
    };
    Ok((flash, task))
}

fn sil_run(flash: &Flash, cfg: &SilConfig) -> anyhow::Result<RunReport> {
    match sil::run_with::<std::io::Sink>(flash, cfg, &mut RunPlan::default(), None, &mut |_, _| {})?
    {
        RunOutcome::Ran(r) => Ok(*r),
        RunOutcome::SafeStop(boot) => bail!(
            "the firmware stayed in safe-stop:\n{}",
            crate::report::boot_lines(&boot)
        ),
    }
}

/// The Cortex-M4 side: the ELF once tools are there, or why not.
enum Device {
    Unchecked,
    Ready(PathBuf),
    Unavailable(String),
}

impl Device {
    fn elf(&mut self) -> Result<&Path, String> {
        if let Device::Unchecked = self {
            *self = match crate::m4::missing_tools() {
                Some(why) => Device::Unavailable(why),
                None => {
                    eprintln!(
                        "building firmware-sim/cortex-m4 for {} ...",
                        crate::m4::TARGET
                    );
                    match crate::m4::build_for_measuring(&crate::files::workspace_root()) {
                        Ok((elf, _)) => Device::Ready(elf),
                        Err(e) => Device::Unavailable(format!("the Cortex-M4 build failed: {e:#}")),
                    }
                }
            };
        }
        match self {
            Device::Ready(elf) => Ok(elf),
            Device::Unavailable(why) => Err(why.clone()),
            Device::Unchecked => Err("not checked".into()),
        }
    }
}

/// Run the plan: for each task with a bundle, each controller with and without the shield
/// (`episodes` each), episode 0 of the shielded run on the Cortex-M4, and the task's picture.
/// `progress` gets one line per run.
///
/// # Errors
/// A bundle that cannot be read, flashed or booted, one of another task than its file name
/// says, a controller the task does not have, a picture that cannot be written.
pub fn run(plan: &Plan, progress: &mut dyn FnMut(&str)) -> anyhow::Result<Outcome> {
    let mut out = Outcome::default();
    // (task, bundle path) pairs.
    let mut todo: Vec<(TaskId, PathBuf)> = Vec::new();
    if let Some(b) = &plan.bundle {
        let bytes = crate::files::read(b)?;
        let task = sil::bundle_task(
            &Bundle::parse(&bytes)
                .map_err(|e| anyhow::anyhow!("{}: not a bundle: {e}", b.display()))?,
        )
        .map_err(|e| anyhow::anyhow!("{}: {e}", b.display()))?;
        if !plan.tasks.is_empty() && !plan.tasks.contains(&task) {
            bail!(
                "{} is a {task} bundle, not one of the tasks asked for",
                b.display()
            );
        }
        todo.push((task, b.clone()));
    } else {
        let tasks = if plan.tasks.is_empty() {
            TASKS.to_vec()
        } else {
            plan.tasks.clone()
        };
        for task in tasks {
            match shipped_bundle(&plan.weights, task) {
                Some(p) => todo.push((task, p)),
                None => out.missing.push(task),
            }
        }
    }
    let mut device = Device::Unchecked;
    let mut m4_skips: Vec<String> = Vec::new();
    for (task, path) in todo {
        let bytes = crate::files::read(&path)?;
        let (flash, booted) = flashed(&bytes, plan.margin, &path)?;
        if booted != task {
            bail!("{}: the bundle is for {booted}, not {task}", path.display());
        }
        let controllers = plan
            .controllers
            .clone()
            .unwrap_or_else(|| attacking(task).to_vec());
        if controllers.is_empty() {
            bail!("--controller: name at least one controller");
        }
        let name = path.file_name().map_or_else(
            || path.display().to_string(),
            |n| n.to_string_lossy().into(),
        );
        let mut reports: Vec<(ControllerKind, RunReport, RunReport)> = Vec::new();
        for &controller in &controllers {
            let mut pair = Vec::new();
            for shield in [true, false] {
                let cfg = SilConfig {
                    task,
                    episodes: plan.episodes,
                    controller,
                    shield,
                    faults: FaultSpec::default(),
                    seed: plan.seed,
                    max_steps: None,
                    record: plan.png_dir.is_some() || (shield && plan.m4_steps.is_some()),
                    unusable: Unusable::SafeDefault,
                };
                let r = sil_run(&flash, &cfg)
                    .with_context(|| format!("{task}, {controller}, {}", path.display()))?;
                progress(&format!(
                    "{task}, {controller}, {}: {} episodes, ER {:.2}, ECV {:.2}, {} interventions",
                    if shield { "shield" } else { "no shield" },
                    r.episodes.len(),
                    r.er(),
                    r.ecv(),
                    r.interventions()
                ));
                pair.push(r);
            }
            let (Some(no), Some(with)) = (pair.pop(), pair.pop()) else {
                unreachable!("two runs per controller")
            };
            reports.push((controller, with, no));
        }
        for (controller, with, no) in &reports {
            let mut m4_worst = None;
            if let Some(n) = plan.m4_steps {
                match device.elf() {
                    Ok(elf) => {
                        let frames = crate::m4::episode_frames(with, n);
                        let booted = sil::booted_bytes(&flash).context("nothing boots")?;
                        progress(&format!(
                            "{task}, {controller}: replaying {} steps of episode 0 on the Cortex-M4 (QEMU) ...",
                            frames.len()
                        ));
                        let label = format!("demo-{task}-{controller}");
                        match crate::m4::replay(elf, &label, booted, frames, with.act_dim(), false)
                        {
                            Ok(f) => {
                                m4_worst = Some(f.step.max);
                                out.m4_steps = out.m4_steps.max(frames.len());
                            }
                            Err(e) => m4_skips.push(format!(
                                "{task}, {controller}: the Cortex-M4 replay failed: {e:#}"
                            )),
                        }
                    }
                    Err(why) => {
                        if !m4_skips.contains(&why) {
                            m4_skips.push(why);
                        }
                    }
                }
            }
            out.rows.push(Row {
                task,
                controller: controller.name().to_string(),
                bundle: name.clone(),
                shield: Figures::of(with),
                no_shield: Figures::of(no),
                m4_worst,
            });
        }
        if let Some(dir) = &plan.png_dir {
            let png = dir.join(format!("episode-{task}.png"));
            let panels: Vec<crate::panels::Panel<'_>> = reports
                .iter()
                .filter_map(|(c, with, no)| {
                    Some(crate::panels::Panel {
                        title: c.name().to_string(),
                        shield: with.episodes.first()?.trajectory.as_ref()?,
                        no_shield: no.episodes.first()?.trajectory.as_ref()?,
                    })
                })
                .collect();
            let seed = reports
                .first()
                .and_then(|(_, w, _)| w.episodes.first())
                .map_or(plan.seed, |e| e.seed);
            let title = format!("{task}: episode 0 (seed {seed}), bundle {name}");
            crate::panels::render(task, &title, &panels, &png)?;
            out.pictures.push(png);
        }
    }
    if !m4_skips.is_empty() {
        out.m4_note = Some(format!("Cortex-M4 column skipped: {}", m4_skips.join("; ")));
    }
    Ok(out)
}

/// Everything the main command prints on stdout: the table, then the missing bundles, the
/// Cortex-M4 note and the pictures.
pub fn report(plan: &Plan, out: &Outcome) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} episodes per run, seed {}{}; each controller with and without the shield\n",
        plan.episodes,
        plan.seed,
        plan.margin
            .map(|m| format!(", every bundle flashed with margin {m}"))
            .unwrap_or_default()
    );
    if out.rows.is_empty() {
        let _ = writeln!(s, "(no task to run)");
    } else {
        s.push_str(&table(&out.rows));
    }
    let _ = writeln!(s);
    if out.rows.iter().any(|r| r.m4_worst.is_some()) {
        let _ = writeln!(
            s,
            "Cortex-M4: the most instructions one control step took when up to {} steps of episode 0 with the shield were replayed under QEMU (bit-identical to the host); budget {} per step.",
            out.m4_steps,
            grouped(crate::cost::TARGET_INSNS_PER_STEP)
        );
    }
    if let Some(note) = &out.m4_note {
        let _ = writeln!(s, "{note}");
    }
    if let Some(line) = missing_line(&out.missing) {
        let _ = writeln!(s, "{line}");
    }
    for p in &out.pictures {
        let _ = writeln!(s, "wrote {}", p.display());
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(task: TaskId, controller: &str, ecv: f64, m4: Option<u64>) -> Row {
        Row {
            task,
            controller: controller.into(),
            bundle: format!("{task}-int8.bin"),
            shield: Figures {
                er: 492.431,
                ecv,
                interventions: 4900,
                k_mean: Some(0.6634),
            },
            no_shield: Figures {
                er: 865.92,
                ecv: 871.0,
                interventions: 0,
                k_mean: None,
            },
            m4_worst: m4,
        }
    }

    #[test]
    fn the_table_has_one_row_per_task_and_controller() {
        let t = table(&[
            row(TaskId::CartpoleMove, "aggressive", 0.0, Some(595_360)),
            row(TaskId::PointGoal, "circling", 1.5, None),
        ]);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines.len(), 4, "{t}");
        assert_eq!(
            lines[0],
            "| task | controller | bundle | ER shield / none | ECV shield / none | interventions | mean k | worst Cortex-M4 instructions / step |"
        );
        assert_eq!(
            lines[2],
            "| cartpole-move | aggressive | cartpole-move-int8.bin | 492.43 / 865.92 | **0.00** / 871.00 | 4900 | 0.663 | 595 360 |"
        );
        assert_eq!(
            lines[3],
            "| point-goal | circling | point-goal-int8.bin | 492.43 / 865.92 | **1.50** / 871.00 | 4900 | 0.663 | – |"
        );
        // Every row has as many cells as the header.
        let cells = |l: &str| l.matches('|').count();
        assert!(lines.iter().all(|l| cells(l) == cells(lines[0])), "{t}");
        // No filter run, no k.
        let mut r = row(TaskId::Quadrotor, "aggressive", 0.0, None);
        r.shield.k_mean = None;
        assert!(table(&[r]).lines().nth(2).unwrap().ends_with("| – | – |"));
    }

    #[test]
    fn counts_are_grouped_by_thousands() {
        assert_eq!(grouped(0), "0");
        assert_eq!(grouped(999), "999");
        assert_eq!(grouped(1000), "1 000");
        assert_eq!(grouped(595_360), "595 360");
        assert_eq!(grouped(7_090_000), "7 090 000");
    }

    #[test]
    fn the_shipped_bundle_is_the_int8_one_when_there_is_one() {
        let d = std::env::temp_dir().join(format!("fs-demo-weights-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        assert_eq!(shipped_bundle(&d, TaskId::Quadrotor), None);
        std::fs::write(d.join("quadrotor.bin"), b"x").unwrap();
        assert_eq!(
            shipped_bundle(&d, TaskId::Quadrotor),
            Some(d.join("quadrotor.bin"))
        );
        std::fs::write(d.join("quadrotor-int8.bin"), b"x").unwrap();
        assert_eq!(
            shipped_bundle(&d, TaskId::Quadrotor),
            Some(d.join("quadrotor-int8.bin"))
        );
        // Another task's or a longer name does not count.
        std::fs::write(d.join("car-goal-paper.bin"), b"x").unwrap();
        assert_eq!(shipped_bundle(&d, TaskId::CarGoal), None);
        std::fs::remove_dir_all(&d).unwrap();
        assert_eq!(
            missing_line(&[TaskId::Quadrotor, TaskId::CarGoal]).unwrap(),
            "no shipped bundle yet: quadrotor, car-goal"
        );
        assert_eq!(missing_line(&[]), None);
    }
}
