//! The `firmware-sim` command line: `flash`, `inspect`, `run`, `certify`, and `demo` (the default
//! with no arguments: every task's shipped bundle against its attacking controllers, with and
//! without the shield; [`crate::demo`]).
//!
//! Exit codes (ripgrep's convention): 0 ok; 1 the tool ran but the check failed (a bad bundle or
//! image in `inspect`, a refused bundle in `flash`, safe-stop at boot in `run`, a bundle that
//! does not certify); 2 tool failure.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{bail, Context as _};
use clap::{Args, Parser, Subcommand};
use shield_core::Bundle;
use shield_firmware::boot::Slot;
use shield_firmware::control::Unusable;
use tasks::TaskId;

use crate::actions::{ActionsFile, OpenLoop};
use crate::controllers::{ControllerFactory, ControllerKind};
use crate::external::{ExternalFactory, ExternalSpec};
use crate::faults::FaultSpec;
use crate::files::{self, read};
use crate::flash::{self, Flash, DEFAULT_SLOT_LEN};
use crate::m4;
use crate::sil::{self, RunOutcome, RunPlan, RunReport, SilConfig};
use crate::synthetic::{self, Certify, Synthetic};
use crate::telemetry::Telemetry;
use crate::{inspect, report};

/// The shipped Cartpole-Move bundle, the default of `margins`.
pub const SHIPPED_BUNDLE: &str = "weights/cartpole-move.bin";

/// Flash a DRPO shield bundle into a simulated controller and run it in the loop.
#[derive(Parser, Debug)]
#[command(name = "firmware-sim", version, about)]
pub struct Cli {
    /// What to do (default: `demo`).
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// Subcommands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Write a bundle into a flash image (into the slot that does not hold the newest good image).
    Flash(FlashArgs),
    /// Describe a bundle or a flash image; exit 1 if it is bad.
    Inspect(InspectArgs),
    /// Boot the image and run the shield in the loop against a task.
    Run(RunArgs),
    /// Every task's shipped bundle against its attacking controllers, with / without the
    /// shield: one table, one picture per task (the default).
    Demo(DemoArgs),
    /// Write a synthetic bundle (random f32 weights) for trials and measurements.
    Synth(SynthArgs),
    /// Run the booted bundle on the emulated Cortex-M4 (QEMU): decisions vs host, instructions, sizes.
    M4(M4Args),
    /// Sweep the safety margin δ: ER, ECV and interventions per controller and δ, in the loop.
    Margins(MarginsArgs),
    /// The check before flashing: attack the bundle in the loop, calibrate δ on half the
    /// episodes, check it on the other half; exit 1 unless no held-out episode violates.
    Certify(crate::cli_certify::CertifyArgs),
    /// Give a bundle its fault policy (format v2): the plausibility table derived from the plant
    /// under the campaign's controllers and the answer to an untrusted frame; weights and margin
    /// unchanged.
    Plausibility(crate::cli_plausibility::PlausibilityArgs),
}

/// A main controller other than the built-in ones: your own process or an actions file.
#[derive(Args, Debug, Clone)]
pub struct OwnController {
    /// Your own controller: a command (words split as a shell would, no expansions) that reads
    /// one observation per line on stdin and writes one action per line on stdout (README, "Your
    /// own controller"). A fresh process per episode.
    #[arg(long, value_name = "CMD ARGS")]
    pub controller_cmd: Option<String>,
    /// Time allowed for each answer of `--controller-cmd` (ms); no answer in time is a fault.
    #[arg(long, default_value_t = 1000, value_name = "MS")]
    pub controller_timeout_ms: u64,
    /// Extra time allowed for the first answer of each process (interpreter start-up), in ms.
    #[arg(long, default_value_t = 5000, value_name = "MS")]
    pub controller_startup_ms: u64,
    /// Open-loop actions: one action per line, comma-separated (README, "Your own controller").
    #[arg(long, value_name = "FILE.csv", conflicts_with = "controller_cmd")]
    pub actions: Option<PathBuf>,
}

impl OwnController {
    /// The process spec, if `--controller-cmd` was given.
    ///
    /// # Errors
    /// An empty command or an unterminated quote.
    pub fn external(&self) -> anyhow::Result<Option<ExternalSpec>> {
        self.controller_cmd
            .as_deref()
            .map(|c| {
                ExternalSpec::new(
                    c,
                    Duration::from_millis(self.controller_timeout_ms),
                    Duration::from_millis(self.controller_startup_ms),
                )
                .map_err(|e| anyhow::anyhow!("--controller-cmd: {e}"))
            })
            .transpose()
    }

    /// The actions file, loaded and checked for actions of `act_dim` components.
    ///
    /// # Errors
    /// An unreadable file or a bad line (named).
    pub fn actions_file(&self, act_dim: usize) -> anyhow::Result<Option<ActionsFile>> {
        self.actions
            .as_deref()
            .map(|p| ActionsFile::load(p, act_dim).context("--actions"))
            .transpose()
    }

    /// The factory for `run`, if one of the two was given.
    ///
    /// # Errors
    /// As [`Self::external`] and [`Self::actions_file`].
    pub fn factory(&self, act_dim: usize) -> anyhow::Result<Option<Box<dyn ControllerFactory>>> {
        if let Some(spec) = self.external()? {
            return Ok(Some(Box::new(ExternalFactory::new(spec))));
        }
        Ok(self
            .actions_file(act_dim)?
            .map(|f| Box::new(OpenLoop::new(f)) as Box<dyn ControllerFactory>))
    }
}

/// `margins` arguments.
#[derive(Args, Debug)]
pub struct MarginsArgs {
    /// Bundle to sweep.
    #[arg(long, default_value = SHIPPED_BUNDLE)]
    pub bundle: PathBuf,
    /// Margins δ to flash, comma-separated (certificate units).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0,1,2,4,8",
        allow_negative_numbers = true
    )]
    pub margins: Vec<f32>,
    /// Controllers in front of the shield, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "policy,aggressive")]
    pub controllers: Vec<ControllerKind>,
    /// Episodes per cell.
    #[arg(long, default_value_t = 1)]
    pub episodes: usize,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// `m4` arguments.
#[derive(Args, Debug)]
#[group(required = true, multiple = false, id = "source")]
pub struct M4Source {
    /// Bundle file.
    #[arg(long)]
    pub bundle: Option<PathBuf>,
    /// Flash image (its booting bundle is used).
    #[arg(long)]
    pub image: Option<PathBuf>,
}

/// `m4` arguments.
#[derive(Args, Debug)]
pub struct M4Args {
    /// What to run.
    #[command(flatten)]
    pub source: M4Source,
    /// Bench inputs.
    #[arg(long, default_value_t = 20)]
    pub count: u32,
    /// Seed of the bench inputs.
    #[arg(long, default_value_t = 42)]
    pub seed: u64,
    /// Run the bundle with this Eval line-search rule (`scan`, `bisection`: a format v3 copy,
    /// docs/bundle-v3.md) instead of the one it carries.
    #[arg(long)]
    pub line_search: Option<String>,
    /// Count the dense-layer kernels alone instead: every layer of every network, for one and
    /// two candidates (instructions per multiply-accumulate, outputs checked against the host).
    #[arg(long)]
    pub layers: bool,
    /// Run a copy with word-aligned f32 weights (`bundle_build::with_aligned_f32_weights`: the
    /// same values, padded varints), which the Cortex-M4 kernels load with `VLDMIA`.
    #[arg(long)]
    pub aligned: bool,
}

/// `synth` arguments.
#[derive(Args, Debug)]
pub struct SynthArgs {
    /// Output bundle file.
    #[arg(long)]
    pub out: PathBuf,
    /// Task whose dimensions and bounds to use.
    #[arg(long, default_value = "cartpole-move")]
    pub task: TaskId,
    /// Hidden width of every network (the paper: 256).
    #[arg(long, default_value_t = 64)]
    pub hidden: u16,
    /// Line-search resolution N.
    #[arg(long, default_value_t = 10)]
    pub line_search_n: u8,
    /// A shield that certifies everything as unsafe (the filter always returns a_h).
    #[arg(long, conflicts_with = "all_safe")]
    pub all_unsafe: bool,
    /// A shield that certifies everything as safe (it never intervenes, at any margin up to 10^30).
    #[arg(long)]
    pub all_safe: bool,
    /// Seed of the weights.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// `flash` arguments.
#[derive(Args, Debug)]
pub struct FlashArgs {
    /// Bundle file (`weights/X.bin`).
    #[arg(long)]
    pub bundle: PathBuf,
    /// Flash image file (created erased if missing).
    #[arg(long)]
    pub image: PathBuf,
    /// Force a slot (default: the one not holding the newest valid image).
    #[arg(long, value_parser = parse_slot)]
    pub slot: Option<Slot>,
    /// Slot size in bytes for a new image (a multiple of 4096).
    #[arg(long, default_value_t = DEFAULT_SLOT_LEN)]
    pub slot_size: usize,
    /// Flash the bundle with this safety margin δ (certificate units, ≥ 0): a candidate passes
    /// only when `z_beta + δ ≤` the threshold. Default: the bundle's own margin.
    #[arg(long, allow_negative_numbers = true)]
    pub margin: Option<f32>,
}

/// `inspect` arguments.
#[derive(Args, Debug)]
#[group(required = true, multiple = false)]
pub struct InspectArgs {
    /// A flash image.
    #[arg(long)]
    pub image: Option<PathBuf>,
    /// A bundle file.
    #[arg(long)]
    pub bundle: Option<PathBuf>,
}

/// `run` arguments.
#[derive(Args, Debug)]
pub struct RunArgs {
    /// Flash image to boot.
    #[arg(long)]
    pub image: PathBuf,
    /// Task (plant): cartpole-move, quadrotor, point-goal, car-goal, point-goal1, car-goal1
    /// (default: the booted bundle's task).
    #[arg(long)]
    pub task: Option<TaskId>,
    /// Episodes.
    #[arg(long, default_value_t = 10)]
    pub episodes: usize,
    /// Main controller: policy (the bundle's π), aggressive, aggressive-mirrored, circling
    /// (navigation: orbits the goal through the hazards), zero, random.
    #[arg(long, default_value = "policy")]
    pub controller: ControllerKind,
    /// Your own controller instead (`--controller-cmd`, `--actions`).
    #[command(flatten)]
    pub own: OwnController,
    /// Bypass the shield filter (faults are still detected).
    #[arg(long)]
    pub no_shield: bool,
    /// Faults to inject (see README: e.g. `nan@50..60,dropout@100..110,flip:bits=1`).
    #[arg(long, default_value = "")]
    pub faults: FaultSpec,
    /// Write per-step telemetry CSV here.
    #[arg(long)]
    pub telemetry: Option<PathBuf>,
    /// Seed of everything random.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Cap on steps per episode.
    #[arg(long)]
    pub max_steps: Option<usize>,
    /// Print the report as JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Picture of episode 0 with and without the shield.
    #[arg(long, default_value = "episode.png")]
    pub png: PathBuf,
    /// Do not draw the picture.
    #[arg(long)]
    pub no_png: bool,
    /// Also replay the first N steps of episode 0 on the emulated Cortex-M4 (QEMU) and report
    /// their measured instructions per control step (needs the thumbv7em target and QEMU).
    #[arg(long, value_name = "N")]
    pub m4: Option<u32>,
    /// Command on an unusable observation: `safe-default` (zero action) or `shield-last-good`
    /// (π_h on the last usable observation).
    #[arg(long, default_value = "safe-default", value_parser = parse_unusable)]
    pub on_unusable: Unusable,
}

fn parse_unusable(s: &str) -> Result<Unusable, String> {
    match s {
        "safe-default" => Ok(Unusable::SafeDefault),
        "shield-last-good" => Ok(Unusable::ShieldOnLastGood),
        _ => Err(format!("'{s}': expected safe-default or shield-last-good")),
    }
}

/// `demo` arguments (the main command).
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Only this task (default: every task with a shipped bundle).
    #[arg(long)]
    pub task: Option<TaskId>,
    /// Run this bundle (of its own task) instead of the shipped ones.
    #[arg(long)]
    pub bundle: Option<PathBuf>,
    /// Directory of the shipped bundles: `<task>-int8.bin`, else `<task>.bin`.
    #[arg(long, default_value = crate::demo::WEIGHTS)]
    pub weights: PathBuf,
    /// Episodes per run.
    #[arg(long, default_value_t = 10)]
    pub episodes: usize,
    /// Main controllers, comma-separated, instead of each task's attacking ones
    /// (Cartpole-Move and quadrotor: aggressive, aggressive-mirrored; navigation: aggressive,
    /// circling). Each runs with and without the shield.
    #[arg(long = "controller", value_delimiter = ',')]
    pub controllers: Option<Vec<ControllerKind>>,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Directory for the pictures, one per task: `episode-<task>.png`.
    #[arg(long, default_value = ".")]
    pub png_dir: PathBuf,
    /// Do not draw the pictures.
    #[arg(long)]
    pub no_png: bool,
    /// Replay up to N steps of episode 0 with the shield on the emulated Cortex-M4 (QEMU) for
    /// the worst instructions per control step (skipped, and said why, without QEMU or the
    /// thumbv7em target).
    #[arg(long, default_value_t = 1000, value_name = "N")]
    pub m4: usize,
    /// Do not run the Cortex-M4 replay.
    #[arg(long)]
    pub no_m4: bool,
    /// Flash every bundle with this safety margin δ (see `flash --margin`).
    #[arg(long, allow_negative_numbers = true)]
    pub margin: Option<f32>,
}

impl Default for DemoArgs {
    fn default() -> Self {
        DemoArgs {
            task: None,
            bundle: None,
            weights: PathBuf::from(crate::demo::WEIGHTS),
            episodes: 10,
            controllers: None,
            seed: 0,
            png_dir: PathBuf::from("."),
            no_png: false,
            m4: 1000,
            no_m4: false,
            margin: None,
        }
    }
}

fn parse_slot(s: &str) -> Result<Slot, String> {
    match s {
        "a" | "A" => Ok(Slot::A),
        "b" | "B" => Ok(Slot::B),
        _ => Err(format!("slot '{s}': expected a or b")),
    }
}

/// Run the parsed command line.
///
/// # Errors
/// Tool failures (I/O, bad arguments); `main` prints them and exits 2.
pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command.unwrap_or(Command::Demo(DemoArgs::default())) {
        Command::Flash(a) => flash(&a),
        Command::Inspect(a) => inspect(&a),
        Command::Run(a) => run_cmd(&a),
        Command::Demo(a) => demo(&a),
        Command::Synth(a) => synth(&a),
        Command::M4(a) => m4_cmd(&a),
        Command::Margins(a) => margins(&a),
        Command::Certify(a) => crate::cli_certify::certify(&a),
        Command::Plausibility(a) => crate::cli_plausibility::plausibility(&a),
    }
}

fn flash(a: &FlashArgs) -> anyhow::Result<ExitCode> {
    let bundle = read(&a.bundle)?;
    if let Err(e) = Bundle::parse(&bundle) {
        eprintln!(
            "firmware-sim: {}: refusing to flash: {e}",
            a.bundle.display()
        );
        return Ok(ExitCode::from(1));
    }
    let bundle = match a.margin {
        Some(m) => bundle_build::with_margin(&bundle, m).context("--margin")?,
        None => bundle,
    };
    let written = flash::flash_file(&a.image, &bundle, a.slot, a.slot_size)?;
    println!("{}: {written}", a.image.display());
    Ok(ExitCode::SUCCESS)
}

fn inspect(a: &InspectArgs) -> anyhow::Result<ExitCode> {
    let result = match (&a.image, &a.bundle) {
        (Some(img), _) => {
            let flash = Flash::load(img)?;
            inspect::inspect_image(&flash).map(|s| format!("{}\n{s}", img.display()))
        }
        (None, Some(b)) => {
            let bytes = read(b)?;
            inspect::inspect_bundle(&bytes)
                .map_err(|s| format!("{}\n{s}", b.display()))
                .map(|s| format!("{}\n{s}", b.display()))
        }
        (None, None) => bail!("give --image or --bundle"),
    };
    match result {
        Ok(s) => {
            print!("{s}");
            Ok(ExitCode::SUCCESS)
        }
        Err(s) => {
            print!("{s}");
            Ok(ExitCode::from(1))
        }
    }
}

/// Run the SIL and, if asked, the picture; `Ok(None)` means safe-stop (already reported).
fn sil_run(
    flash: &Flash,
    cfg: &SilConfig,
    plan: &mut RunPlan<'_>,
    telemetry: Option<&Path>,
    quiet: bool,
) -> anyhow::Result<Option<RunReport>> {
    let mut tel = telemetry
        .map(|p| Telemetry::create(p, cfg.task))
        .transpose()?;
    let label = if cfg.shield { "shield" } else { "no shield" };
    let mut progress = |ep: usize, r: &sil::EpisodeResult| {
        if !quiet {
            eprintln!(
                "  [{label}] episode {}/{}: {} steps, return {:.2}, violations {}, interventions {}",
                ep + 1,
                cfg.episodes,
                r.steps,
                r.ret,
                r.violations,
                r.interventions
            );
        }
    };
    let outcome = sil::run_with(flash, cfg, plan, tel.as_mut(), &mut progress)?;
    if let Some(t) = tel.as_mut() {
        t.flush()?;
    }
    match outcome {
        RunOutcome::Ran(r) => Ok(Some(*r)),
        RunOutcome::SafeStop(boot) => {
            eprintln!("firmware-sim: boot failed:\n{}", report::boot_lines(&boot));
            Ok(None)
        }
    }
}

/// Draw episode 0 of each labelled run into `path`.
///
/// # Errors
/// The renderer's error.
pub fn picture(task: TaskId, runs: &[(&str, &RunReport)], path: &Path) -> anyhow::Result<()> {
    let episodes: Vec<(&str, &tasks::Trajectory)> = runs
        .iter()
        .filter_map(|(l, r)| r.episodes.first()?.trajectory.as_ref().map(|t| (*l, t)))
        .collect();
    crate::picture::render(task, &episodes, path)?;
    eprintln!("wrote {}", path.display());
    Ok(())
}

fn run_cmd(a: &RunArgs) -> anyhow::Result<ExitCode> {
    let flash = Flash::load(&a.image)?;
    let task = a
        .task
        .or_else(|| sil::booted_task(&flash))
        .unwrap_or(TaskId::CartpoleMove);
    let cfg = SilConfig {
        task,
        episodes: a.episodes,
        controller: a.controller,
        shield: !a.no_shield,
        faults: a.faults.clone(),
        seed: a.seed,
        max_steps: a.max_steps,
        record: !a.no_png || a.m4.is_some(),
        unusable: a.on_unusable,
    };
    let mut own = a.own.factory(tasks::spec(task).act_dim)?;
    let with_main = own.is_none() && cfg.controller == ControllerKind::Policy;
    let mut plan = RunPlan {
        controllers: own.as_deref_mut().map(|f| f as &mut dyn ControllerFactory),
        ..RunPlan::default()
    };
    let Some(main) = sil_run(&flash, &cfg, &mut plan, a.telemetry.as_deref(), a.json)? else {
        return Ok(ExitCode::from(1));
    };
    // The picture shows episode 0 with and without the shield: run the other mode for one episode.
    if !a.no_png {
        let other_cfg = SilConfig {
            episodes: 1,
            shield: !cfg.shield,
            ..cfg.clone()
        };
        if let Some(other) = sil_run(&flash, &other_cfg, &mut plan, None, true)? {
            let (with, without) = if cfg.shield {
                (&main, &other)
            } else {
                (&other, &main)
            };
            picture(task, &[("shield", with), ("no shield", without)], &a.png)?;
        }
    }
    let m4_line = match a.m4 {
        Some(n) => Some(m4_replay(&flash, &main, n, with_main)?),
        None => None,
    };
    if a.json {
        let mut v = report::json(&main);
        if let Some(line) = &m4_line {
            v["cortex_m4"] = serde_json::Value::String(line.clone());
        }
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!("boot:\n{}", report::boot_lines(&main.boot));
        let label = if cfg.shield { "shield" } else { "no shield" };
        println!("{}", report::table(&[(label, &main)]));
        if let Some(line) = &m4_line {
            println!("{line}");
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Replay the first `n` frames of episode 0 (observation, proposal) on the Cortex-M4
/// through `Firmware::step`; returns the report line with measured instructions per step.
fn m4_replay(flash: &Flash, r: &RunReport, n: u32, with_main: bool) -> anyhow::Result<String> {
    if let Some(why) = m4::missing_tools() {
        bail!("--m4: cannot run the Cortex-M4 build here: {why}");
    }
    let bundle = sil::booted_bytes(flash).context("--m4: nothing boots")?;
    let frames = m4::episode_frames(r, n as usize);
    if frames.is_empty() {
        bail!("--m4: episode 0 has no step to replay");
    }
    let count = frames.len();
    eprintln!("building firmware-sim/cortex-m4 and replaying {count} steps under QEMU ...");
    let (elf, link_error) = m4::build_for_measuring(&files::workspace_root())?;
    let f = m4::replay(&elf, "replay", bundle, frames, r.act_dim(), with_main)?;
    Ok(m4::replay_line(count, &f, link_error.is_some()))
}

fn margins(a: &MarginsArgs) -> anyhow::Result<ExitCode> {
    let path = files::locate_bundle(&a.bundle)?;
    let bytes = read(&path)?;
    let task = sil::bundle_task(
        &Bundle::parse(&bytes)
            .map_err(|e| anyhow::anyhow!("{}: not a bundle: {e}", path.display()))?,
    )
    .map_err(|e| anyhow::anyhow!("{e}"))?;
    let sweep = crate::margin::Sweep {
        task,
        controllers: a.controllers.clone(),
        margins: a.margins.clone(),
        episodes: a.episodes,
        seed: a.seed,
    };
    eprintln!(
        "{}: {} controllers x ({} margins + no shield), {} episodes each ...",
        path.display(),
        sweep.controllers.len(),
        sweep.margins.len(),
        sweep.episodes
    );
    let points = crate::margin::sweep(&bytes, &sweep)?;
    if a.json {
        println!("{}", crate::margin::to_json(&points));
    } else {
        println!("{task}, bundle {}\n", path.display());
        print!("{}", crate::margin::table(&points));
    }
    Ok(ExitCode::SUCCESS)
}

fn demo(a: &DemoArgs) -> anyhow::Result<ExitCode> {
    let bundle = match &a.bundle {
        Some(b) => Some(files::locate_bundle(b)?),
        None => None,
    };
    let weights = files::locate(&a.weights).unwrap_or_else(|| a.weights.clone());
    let plan = crate::demo::Plan {
        tasks: a.task.into_iter().collect(),
        bundle,
        weights,
        controllers: a.controllers.clone(),
        episodes: a.episodes,
        seed: a.seed,
        margin: a.margin,
        m4_steps: (!a.no_m4).then_some(a.m4),
        png_dir: (!a.no_png).then(|| a.png_dir.clone()),
    };
    let out = crate::demo::run(&plan, &mut |line| eprintln!("{line}"))?;
    print!("{}", crate::demo::report(&plan, &out));
    Ok(ExitCode::SUCCESS)
}

fn synth(a: &SynthArgs) -> anyhow::Result<ExitCode> {
    let s = Synthetic {
        task: a.task,
        hidden: a.hidden,
        line_search_n: a.line_search_n,
        certify: match (a.all_unsafe, a.all_safe) {
            (true, _) => Certify::AllUnsafe,
            (_, true) => Certify::AllSafe,
            _ => Certify::Mixed,
        },
        with_main: true,
        seed: a.seed,
    };
    if a.hidden == 0 || usize::from(a.hidden) > shield_core::MAX_WIDTH {
        bail!(
            "--hidden {} is outside 1..={}",
            a.hidden,
            shield_core::MAX_WIDTH
        );
    }
    let bytes = synthetic::bundle(&s);
    std::fs::write(&a.out, &bytes).with_context(|| format!("{}: cannot write", a.out.display()))?;
    println!(
        "{}: {} bytes, synthetic {} bundle, hidden {}",
        a.out.display(),
        bytes.len(),
        a.task,
        a.hidden
    );
    Ok(ExitCode::SUCCESS)
}

fn m4_cmd(a: &M4Args) -> anyhow::Result<ExitCode> {
    let bytes = match (&a.source.bundle, &a.source.image) {
        (Some(b), _) => read(b)?,
        (None, Some(img)) => {
            let flash = Flash::load(img)?;
            let Some(bytes) = sil::booted_bytes(&flash) else {
                eprintln!(
                    "firmware-sim: {}: no bootable slot:\n{}",
                    img.display(),
                    report::boot_lines(&sil::boot_flash(&flash).0)
                );
                return Ok(ExitCode::from(1));
            };
            bytes.to_vec()
        }
        (None, None) => bail!("give --bundle or --image"),
    };
    let bytes = match &a.line_search {
        Some(name) => bundle_build::with_line_search(&bytes, bundle_build::parse_rule(name)?)?,
        None => bytes,
    };
    let bytes = if a.aligned {
        bundle_build::with_aligned_f32_weights(&bytes)?
    } else {
        bytes
    };
    if let Some(why) = m4::missing_tools() {
        bail!("cannot run the Cortex-M4 build here: {why}");
    }
    eprintln!("building firmware-sim/cortex-m4 for {} ...", m4::TARGET);
    let (elf, link_error) = m4::build_for_measuring(&files::workspace_root())?;
    if let Some(e) = &link_error {
        eprintln!(
            "warning: the panic-never release link failed; measuring the find-panics build:\n{}",
            m4::panic_lines(e)
        );
    }
    if a.layers {
        return match crate::m4_layers::layer_bench(&elf, "cli-layers", &bytes, a.seed) {
            Ok(r) => {
                print!("{}", crate::m4_layers::layer_report(&r));
                Ok(ExitCode::SUCCESS)
            }
            Err(e) => {
                eprintln!("firmware-sim: {e:#}");
                Ok(ExitCode::from(1))
            }
        };
    }
    let f = match m4::bench_bundle(&elf, "cli", &bytes, a.count, a.seed) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("firmware-sim: {e:#}");
            return Ok(ExitCode::from(1));
        }
    };
    let sizes = m4::sizes(&elf)?;
    print!("{}", m4::bench_report(a.count, &f, &sizes));
    Ok(ExitCode::SUCCESS)
}
