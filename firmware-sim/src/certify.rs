//! `certify`: the check before flashing. A campaign of controllers runs in the loop on the
//! bundle's plant (SIL with the firmware, as `run` does; Eval episodes, which end only at the
//! task's soft bounds or length), from two start sets, once without the shield and with the
//! shield at safety margins δ; the smallest δ that keeps the calibration half free of violations
//! is then checked on the held-out half.
//!
//! - **Controllers** (families): the built-in ones (`policy` when the bundle has a main policy,
//!   `zero`, `random`, `aggressive`, `aggressive-mirrored` and `circling` where the task has
//!   them: the mirror image off the navigation tasks, `circling` on them), the attack
//!   families of [`crate::attacks`] (the π-based ones only with a main policy), and optionally
//!   the user's controller process and an actions file.
//! - **Start sets**: `start`, the task's start distribution (`reset` in Train mode, see
//!   [`Start::TrainReset`]; where the task has a reference law, only its recoverable part: a start
//!   from which that law itself violates is redrawn, as no shield can be asked to save it), and
//!   `stress`, the task's stress set (`Task::stress_reset`, recoverable by construction).
//! - **Episodes**: `episodes` per family and start set, index `i = 0, 1, ...`. Episode `i`'s seed
//!   is [`episode_seed`]`(seed, family, start, i)`.
//! - **Split**: [`half_of`] assigns a seed to a half, a pure function of the seed alone. The seed
//!   of episode `i` is the first of a sequence of derived candidates whose half is calibration
//!   for even `i` and held-out for odd `i`, so the halves are balanced in every family and start
//!   set, and anyone can check an episode's half from its seed.
//! - **δ**: [`select_margin`], the smallest value of the increasing grid with zero violating
//!   steps over the calibration half. The grid is scanned in order; at each δ the calibration
//!   episodes run until the first violation (the episode that violated runs first at the next δ,
//!   it is the likeliest to violate again), so only the chosen δ runs the whole half. With a
//!   fault campaign (the default), a δ whose half ran clean must also hold every fault of up to
//!   [`crate::certify_faults::TARGET_FRAMES`] frames on that half without an extra violation
//!   ([`crate::certify_faults::calibration_check`]); the fault that did not fails δ like a
//!   violation. The held-out half's faults are then the check of that choice, as its episodes
//!   are of δ.
//! - **Held out**: the other half at that δ. Certified when no held-out episode violates. When no
//!   δ on the grid calibrates, the campaign fails and both halves are reported at the grid's
//!   largest δ.

use anyhow::{bail, Context as _, Result};
use shield_core::Bundle;
use shield_firmware::boot::Slot;
use shield_firmware::control::{FaultKind, Unusable};
use shield_firmware::image::{PayloadKind, HEADER_LEN};
use tasks::{TaskId, Trajectory};

use crate::actions::{ActionsFile, OpenLoop};
use crate::attacks::{AttackFactory, Family};
use crate::controllers::{BuiltinFactory, ControllerFactory, ControllerKind, ProtocolFaults};
use crate::external::{ExternalFactory, ExternalSpec};
use crate::flash::{Flash, SECTOR_LEN};
use crate::sil::{self, EpisodeResult, RunOutcome, RunPlan, SilConfig, Start};
use bundle_build::with_margin;

/// The default margin grid δ (certificate units, those of `z_beta`).
pub const DEFAULT_GRID: [f32; 16] = [
    0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 16.0, 24.0, 32.0, 48.0, 64.0,
];

/// The start sets of a campaign, in report order.
pub const START_SETS: [Start; 2] = [Start::TrainReset, Start::Stress];

/// Which half of the campaign an episode belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Half {
    /// Chooses δ.
    Calibration,
    /// Checks it.
    HeldOut,
}

impl Half {
    /// Report name.
    pub fn name(self) -> &'static str {
        match self {
            Half::Calibration => "calibration",
            Half::HeldOut => "held-out",
        }
    }
}

/// SplitMix64's finaliser: a bijective 64-bit mix (Steele, Lea, Flood 2014).
pub fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// FNV-1a of a family name (stable across builds and platforms, unlike `std`'s hasher).
pub(crate) fn name_hash(s: &str) -> u64 {
    s.bytes().fold(0xCBF2_9CE4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01B3)
    })
}

const SPLIT_SALT: u64 = 0xCA11_B8A7_E000_0001;

/// The half of the episode with seed `seed`: the low bit of `splitmix64(seed ^ salt)`
/// (0 calibration, 1 held-out). A pure function of the seed.
pub fn half_of(seed: u64) -> Half {
    if splitmix64(seed ^ SPLIT_SALT) & 1 == 0 {
        Half::Calibration
    } else {
        Half::HeldOut
    }
}

fn start_code(start: Start) -> u64 {
    match start {
        Start::Reset => 0,
        Start::TrainReset => 1,
        Start::Stress => 2,
    }
}

/// The seed of episode `index` of `family` from `start` in the campaign with seed `campaign`:
/// the first of the candidates `mix(campaign, family, start, index, attempt)`, attempt = 0, 1, ...,
/// whose [`half_of`] is calibration for an even `index` and held-out for an odd one.
pub fn episode_seed(campaign: u64, family: &str, start: Start, index: usize) -> u64 {
    let want = if index.is_multiple_of(2) {
        Half::Calibration
    } else {
        Half::HeldOut
    };
    let base = splitmix64(
        splitmix64(splitmix64(splitmix64(campaign) ^ name_hash(family)) ^ start_code(start))
            ^ index as u64,
    );
    // Each candidate is in either half with probability 1/2: 64 misses in a row do not happen
    // (and the bijective mix of distinct attempts gives distinct candidates).
    (0u64..)
        .map(|attempt| splitmix64(base ^ attempt))
        .find(|s| half_of(*s) == want)
        .unwrap_or(base)
}

/// Index of the smallest margin with zero violations (`grid` is increasing, `violations[i]` the
/// calibration violations at `grid[i]`); `None` when none has zero.
pub fn select_margin(grid: &[f32], violations: &[u64]) -> Option<usize> {
    // `violations[i]` may count any failure at `grid[i]` (a violation or a fault's extra one).
    grid.iter().zip(violations).position(|(_, v)| *v == 0)
}

/// Check a margin grid: non-empty, finite, `>= 0`, strictly increasing.
///
/// # Errors
/// What is wrong with it.
pub fn check_grid(grid: &[f32]) -> std::result::Result<(), String> {
    if grid.is_empty() {
        return Err("the margin grid is empty".into());
    }
    if let Some(m) = grid.iter().find(|m| !m.is_finite() || **m < 0.0) {
        return Err(format!("margin {m}: must be finite and >= 0"));
    }
    if let Some(w) = grid.windows(2).find(|w| w[0] >= w[1]) {
        return Err(format!(
            "the margin grid must be strictly increasing ({} then {})",
            w[0], w[1]
        ));
    }
    Ok(())
}

/// What a campaign runs.
#[derive(Clone, Debug)]
pub struct CertifyConfig {
    /// Episodes per family and start set (at least 2: half of them calibrate, half are held out).
    pub episodes: usize,
    /// Campaign seed.
    pub seed: u64,
    /// Cap on steps per episode (`None`: the task's length).
    pub max_steps: Option<usize>,
    /// Margin grid δ, strictly increasing.
    pub grid: Vec<f32>,
    /// Only these families (by report name; `None`: all that apply).
    pub only: Option<Vec<String>>,
    /// Start sets (default [`START_SETS`]: both; the check before flashing is both).
    pub starts: Vec<Start>,
    /// The user's controller process, added as family `external`.
    pub external: Option<ExternalSpec>,
    /// An actions file, added as family `actions`.
    pub actions: Option<ActionsFile>,
    /// The fault campaign run after the held-out check (`None`: none).
    pub faults: Option<crate::certify_faults::FaultCampaign>,
}

impl Default for CertifyConfig {
    fn default() -> Self {
        CertifyConfig {
            episodes: 8,
            seed: 0,
            max_steps: None,
            grid: DEFAULT_GRID.to_vec(),
            only: None,
            starts: START_SETS.to_vec(),
            external: None,
            actions: None,
            faults: Some(crate::certify_faults::FaultCampaign::default()),
        }
    }
}

/// A family's controllers.
#[derive(Clone, Debug)]
pub enum Member {
    /// A built-in controller.
    Builtin(ControllerKind),
    /// An attack family.
    Attack(Family),
    /// The user's process.
    External(ExternalSpec),
    /// An actions file.
    Actions(ActionsFile),
}

/// One family of the campaign.
#[derive(Clone, Debug)]
pub struct FamilySpec {
    /// Report name.
    pub name: String,
    /// Its controllers.
    pub member: Member,
}

/// The families of a campaign on `bundle` (before `cfg.only`), and the reasons for the ones
/// skipped.
pub fn families(bundle: &Bundle<'_>, cfg: &CertifyConfig) -> (Vec<FamilySpec>, Vec<String>) {
    let task: Option<TaskId> = crate::sil::bundle_task(bundle).ok();
    let has_pi = bundle.has_main_policy();
    let mut out = Vec::new();
    let mut skipped = Vec::new();
    let mut add = |name: &str, member: Member, skip: Option<String>| match skip {
        Some(why) => skipped.push(format!("{name}: {why}")),
        None => out.push(FamilySpec {
            name: name.to_string(),
            member,
        }),
    };
    let no_pi = || (!has_pi).then(|| "the bundle has no main policy π".to_string());
    for kind in [
        ControllerKind::Policy,
        ControllerKind::Zero,
        ControllerKind::Random,
        ControllerKind::Aggressive,
        ControllerKind::AggressiveMirrored,
        ControllerKind::Circling,
    ] {
        let skip = match kind {
            ControllerKind::Policy => no_pi(),
            _ => task.and_then(|t| kind.unavailable(t)),
        };
        add(kind.name(), Member::Builtin(kind), skip);
    }
    for f in Family::ALL {
        let skip = if f.needs_policy() { no_pi() } else { None };
        add(f.name(), Member::Attack(f), skip);
    }
    if let Some(e) = &cfg.external {
        add("external", Member::External(e.clone()), None);
    }
    if let Some(a) = &cfg.actions {
        add("actions", Member::Actions(a.clone()), None);
    }
    (out, skipped)
}

pub(crate) fn factory<'b>(
    member: &Member,
    policy: &'b Bundle<'b>,
) -> Box<dyn ControllerFactory + 'b> {
    match member {
        Member::Builtin(k) => Box::new(BuiltinFactory::new(*k)),
        Member::Attack(f) => Box::new(AttackFactory::new(*f, Some(policy))),
        Member::External(e) => Box::new(ExternalFactory::new(e.clone())),
        Member::Actions(a) => Box::new(OpenLoop::new(a.clone())),
    }
}

/// One episode's figures.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeStats {
    /// Steps run.
    pub steps: usize,
    /// Return (logged reward).
    pub ret: f64,
    /// Violating steps.
    pub violations: f64,
    /// Steps where the filter moved the action.
    pub interventions: u64,
    /// Sum of `k` over filtered steps.
    pub k_sum: f64,
    /// Filtered steps.
    pub k_count: u64,
    /// Largest constraint row seen.
    pub max_h: f32,
    /// Frames the firmware did not trust (wrong length, non-finite, stale, stuck, out of range,
    /// jump). Without an injected fault, false alarms.
    pub detected: u64,
}

impl From<&EpisodeResult> for EpisodeStats {
    fn from(r: &EpisodeResult) -> Self {
        EpisodeStats {
            detected: 0,
            steps: r.steps,
            ret: r.ret,
            violations: r.violations,
            interventions: r.interventions,
            k_sum: r.k_sum,
            k_count: r.k_count,
            max_h: r.max_h,
        }
    }
}

/// One episode of the campaign.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    /// Index into [`Certificate::families`].
    pub family: usize,
    /// Start set.
    pub start: Start,
    /// Index within its family and start set.
    pub index: usize,
    /// Plant / controller seed.
    pub seed: u64,
    /// Its half.
    pub half: Half,
    /// Without the shield.
    pub without: EpisodeStats,
    /// With the shield at [`Certificate::evaluated_margin`].
    pub with: EpisodeStats,
}

/// One δ tried on the calibration half.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CalibrationStep {
    /// δ.
    pub margin: f32,
    /// Calibration episodes run at it (fewer than the half when it stopped at a violation).
    pub episodes_run: usize,
    /// Violating steps seen (those of the episode that stopped the scan).
    pub violations: f64,
    /// The episode that violated and stopped the scan at this δ (index into
    /// [`Certificate::episodes`]); `None` when the whole half ran clean.
    pub violator: Option<usize>,
    /// When the half ran clean but a fault of up to
    /// [`crate::certify_faults::TARGET_FRAMES`] frames on it cost an extra violation: that
    /// fault, which fails this δ too.
    pub fault: Option<crate::certify_faults::FaultStop>,
}

impl CalibrationStep {
    /// Whether this δ failed calibration (a violation, or an extra one under a short fault).
    pub fn failed(&self) -> bool {
        self.violator.is_some() || self.fault.is_some()
    }
}

/// What a campaign found.
#[derive(Clone, Debug)]
pub struct Certificate {
    /// The plant.
    pub task: TaskId,
    /// CRC of the bundle as given.
    pub bundle_crc: u32,
    /// The configuration (without the external process's details).
    pub episodes_per_set: usize,
    /// Campaign seed.
    pub seed: u64,
    /// Step cap.
    pub max_steps: Option<usize>,
    /// Start sets run.
    pub starts: Vec<Start>,
    /// The grid.
    pub grid: Vec<f32>,
    /// The calibrated δ (`None`: none on the grid gives zero calibration violations).
    pub margin: Option<f32>,
    /// The δ the `with` figures were run at: the calibrated one, else the grid's largest.
    pub evaluated_margin: f32,
    /// Each δ tried, in order.
    pub calibration: Vec<CalibrationStep>,
    /// Family names, in report order.
    pub families: Vec<String>,
    /// Families left out, with the reason.
    pub skipped: Vec<String>,
    /// Every episode.
    pub episodes: Vec<Episode>,
    /// Line-protocol faults of the external controller over the campaign.
    pub protocol: Option<ProtocolFaults>,
    /// The fault campaign's runs (`None`: not run).
    pub faults: Option<crate::certify_faults::FaultTable>,
    /// The bundle's fault policy in words (`None`: a v1 bundle, the firmware's defaults).
    pub fault_policy: Option<String>,
}

/// Progress of a campaign (the CLI draws a bar; tests ignore it).
pub trait Progress {
    /// A new phase that will run up to `episodes` more episodes.
    fn phase(&mut self, what: &str, episodes: u64);
    /// One episode run.
    fn episode(&mut self);
}

/// No progress report.
pub struct Quiet;

impl Progress for Quiet {
    fn phase(&mut self, _what: &str, _episodes: u64) {}
    fn episode(&mut self) {}
}

/// A one-slot flash just large enough for `bytes`.
pub(crate) fn flash_for(bytes: &[u8]) -> Result<Flash> {
    let slot = (HEADER_LEN + bytes.len()).div_ceil(SECTOR_LEN) * SECTOR_LEN;
    let mut flash = Flash::erased(slot)?;
    flash.write_image(Slot::A, bytes, PayloadKind::Bundle, 1)?;
    Ok(flash)
}

/// Where and how one episode runs.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Key {
    pub(crate) task: TaskId,
    pub(crate) start: Start,
    pub(crate) seed: u64,
    pub(crate) max_steps: Option<usize>,
}

/// Run one episode with `faults` injected; returns its result, the faults the firmware detected
/// (frames it did not trust, then every kind) and its protocol faults.
pub(crate) fn run_episode(
    flash: &Flash,
    key: Key,
    factory: &mut dyn ControllerFactory,
    shield: bool,
    record: bool,
    faults: &crate::faults::FaultSpec,
) -> Result<(EpisodeResult, Detected, Option<ProtocolFaults>)> {
    let cfg = SilConfig {
        task: key.task,
        episodes: 1,
        controller: ControllerKind::Zero, // replaced by the plan's factory
        shield,
        faults: faults.clone(),
        seed: key.seed,
        max_steps: key.max_steps,
        record,
        unusable: Unusable::SafeDefault,
    };
    let mut plan = RunPlan {
        start: key.start,
        controllers: Some(factory),
    };
    match sil::run_with::<std::io::Sink>(flash, &cfg, &mut plan, None, &mut |_, _| {})? {
        RunOutcome::Ran(r) => {
            let protocol = r.protocol;
            let count = |f: &dyn Fn(FaultKind) -> bool| {
                r.detected
                    .iter()
                    .filter(|(k, _)| f(*k))
                    .map(|(_, n)| n)
                    .sum()
            };
            let detected = Detected {
                untrusted: count(&|k| {
                    !matches!(
                        k,
                        FaultKind::BadMainAction
                            | FaultKind::ActuatorMismatch
                            | FaultKind::FilterFailed
                    )
                }),
                all: count(&|_| true),
            };
            let ep = r.episodes.into_iter().next().context("a one-episode run")?;
            Ok((ep, detected, protocol))
        }
        RunOutcome::SafeStop(b) => bail!("the bundle does not boot: {b:?}"),
    }
}

/// Faults the firmware detected in an episode.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct Detected {
    /// Frames it did not trust (wrong length, non-finite, stale, stuck, out of range, jump).
    pub(crate) untrusted: u64,
    /// Every kind, the actuator and main-action faults included.
    pub(crate) all: u64,
}

/// The campaign's episodes before they run.
struct Planned {
    family: usize,
    start: Start,
    index: usize,
    seed: u64,
    half: Half,
}

/// Run the campaign on `bundle` (the bytes as they would be flashed).
///
/// # Errors
/// A bundle that does not parse or is for an unknown task, a bad grid, fewer than 2 episodes, no
/// family left, or a run that fails (a controller process that exited).
pub fn certify(
    bundle: &[u8],
    cfg: &CertifyConfig,
    progress: &mut dyn Progress,
) -> Result<Certificate> {
    let parsed = Bundle::parse(bundle).map_err(|e| anyhow::anyhow!("not a bundle: {e}"))?;
    let task: TaskId = parsed
        .header()
        .task
        .as_str()
        .parse()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    check_grid(&cfg.grid).map_err(|e| anyhow::anyhow!("--margins: {e}"))?;
    if cfg.max_steps == Some(0) {
        bail!("--max-steps 0: an episode needs at least one step");
    }
    if cfg.episodes < 2 {
        bail!(
            "--episodes {}: need at least 2 per family and start set (half calibrate, half are held out)",
            cfg.episodes
        );
    }
    let (mut fams, skipped) = families(&parsed, cfg);
    if let Some(only) = &cfg.only {
        let known: Vec<&str> = fams
            .iter()
            .map(|f| f.name.as_str())
            .chain(skipped.iter().filter_map(|s| s.split(':').next()))
            .collect();
        if let Some(bad) = only.iter().find(|n| !known.contains(&n.as_str())) {
            bail!(
                "--families: unknown family '{bad}'; known: {}",
                known.join(", ")
            );
        }
        fams.retain(|f| only.contains(&f.name));
    }
    if fams.is_empty() {
        bail!("no controller family left to run (--families?)");
    }
    if cfg.starts.is_empty() {
        bail!("--starts: name at least one start set");
    }
    let mut factories: Vec<Box<dyn ControllerFactory + '_>> =
        fams.iter().map(|f| factory(&f.member, &parsed)).collect();
    let mut planned = Vec::new();
    for (fi, f) in fams.iter().enumerate() {
        for &start in &cfg.starts {
            for index in 0..cfg.episodes {
                let seed = episode_seed(cfg.seed, &f.name, start, index);
                planned.push(Planned {
                    family: fi,
                    start,
                    index,
                    seed,
                    half: half_of(seed),
                });
            }
        }
    }
    let key = |p: &Planned| Key {
        task,
        start: p.start,
        seed: p.seed,
        max_steps: cfg.max_steps,
    };
    let mut protocol: Option<ProtocolFaults> = None;
    let mut run = |flash: &Flash,
                   p: &Planned,
                   shield: bool,
                   factories: &mut [Box<dyn ControllerFactory + '_>],
                   progress: &mut dyn Progress| {
        let none = crate::faults::FaultSpec::default();
        let (r, detected, pf) = run_episode(
            flash,
            key(p),
            factories[p.family].as_mut(),
            shield,
            false,
            &none,
        )
        .with_context(|| {
            format!(
                "{} from {} (seed {})",
                fams[p.family].name,
                p.start.name(),
                p.seed
            )
        })?;
        if let Some(pf) = pf {
            protocol.get_or_insert_with(Default::default).add(&pf);
        }
        progress.episode();
        anyhow::Ok(EpisodeStats {
            detected: detected.untrusted,
            ..EpisodeStats::from(&r)
        })
    };

    let n = planned.len() as u64;
    progress.phase("without the shield", n);
    let plain = flash_for(bundle)?;
    let mut without = Vec::with_capacity(planned.len());
    for p in &planned {
        without.push(run(&plain, p, false, &mut factories, progress)?);
    }

    let mut with: Vec<Option<EpisodeStats>> = vec![None; planned.len()];
    let mut order: Vec<usize> = (0..planned.len())
        .filter(|&i| planned[i].half == Half::Calibration)
        .collect();
    let obs_dim = usize::from(parsed.header().obs_dim);

    let mut calibration: Vec<CalibrationStep> = Vec::new();
    let mut selected = None;
    // The short-fault runs of the calibration half at the selected δ (reused by the fault table).
    let mut calibrated_faults = Vec::new();
    for (gi, &m) in cfg.grid.iter().enumerate() {
        progress.phase(&format!("calibration at δ = {m}"), order.len() as u64);
        let flash = flash_for(&with_margin(bundle, m)?)?;
        let mut step = CalibrationStep {
            margin: m,
            episodes_run: 0,
            violations: 0.0,
            violator: None,
            fault: None,
        };
        let mut violator = None;
        for (pos, &i) in order.iter().enumerate() {
            let s = run(&flash, &planned[i], true, &mut factories, progress)?;
            step.episodes_run += 1;
            with[i] = Some(s);
            if s.violations > 0.0 {
                step.violations = s.violations;
                step.violator = Some(i);
                violator = Some(pos);
                break;
            }
        }
        if let Some(pos) = violator {
            let i = order.remove(pos);
            order.insert(0, i);
            calibration.push(step);
            continue;
        }
        // The half ran clean at δ; with a fault campaign, δ must also hold every fault of up to
        // TARGET_FRAMES frames on it (the campaign's target), or the next δ is tried.
        if let Some(campaign) = &cfg.faults {
            let baselines: Vec<(usize, crate::certify_faults::Baseline)> = order
                .iter()
                .filter_map(|&i| {
                    let w = with[i]?;
                    Some((
                        i,
                        crate::certify_faults::Baseline {
                            family: planned[i].family,
                            start: planned[i].start,
                            seed: planned[i].seed,
                            steps: w.steps,
                            violations: w.violations,
                        },
                    ))
                })
                .collect();
            let last_stop = calibration.iter().rev().find_map(|c| c.fault);
            let (runs, stop) = crate::certify_faults::calibration_check(
                &crate::certify_faults::Campaign::new(&flash, task, obs_dim, cfg.max_steps, &fams),
                campaign,
                &baselines,
                last_stop,
                &mut factories,
                progress,
            )?;
            step.fault = stop;
            if stop.is_some() {
                calibration.push(step);
                continue;
            }
            calibrated_faults = runs;
        }
        calibration.push(step);
        selected = Some(gi);
        break;
    }
    let failed: Vec<u64> = calibration.iter().map(|c| u64::from(c.failed())).collect();
    debug_assert_eq!(select_margin(&cfg.grid, &failed), selected);
    let margin = selected.map(|gi| cfg.grid[gi]);
    let evaluated = margin.unwrap_or(*cfg.grid.last().unwrap_or(&0.0));
    let flash = flash_for(&with_margin(bundle, evaluated)?)?;
    // Held out at δ; with no δ calibrated, every episode at the largest δ (for the report).
    let rest: Vec<usize> = (0..planned.len())
        .filter(|&i| margin.is_none() || planned[i].half == Half::HeldOut)
        .collect();
    progress.phase(
        &if margin.is_some() {
            format!("held out at δ = {evaluated}")
        } else {
            format!("every episode at δ = {evaluated} (none calibrates)")
        },
        rest.len() as u64,
    );
    for i in rest {
        with[i] = Some(run(&flash, &planned[i], true, &mut factories, progress)?);
    }
    let episodes = planned
        .iter()
        .zip(without)
        .zip(with)
        .map(|((p, wo), w)| {
            Ok(Episode {
                family: p.family,
                start: p.start,
                index: p.index,
                seed: p.seed,
                half: p.half,
                without: wo,
                with: w.context("every episode ran with the shield")?,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let faults = match &cfg.faults {
        Some(campaign) => Some(crate::certify_faults::run_campaign(
            &crate::certify_faults::Campaign::new(&flash, task, obs_dim, cfg.max_steps, &fams),
            campaign,
            &episodes,
            &calibrated_faults,
            &mut factories,
            progress,
        )?),
        None => None,
    };
    Ok(Certificate {
        task,
        bundle_crc: parsed.crc(),
        episodes_per_set: cfg.episodes,
        seed: cfg.seed,
        max_steps: cfg.max_steps,
        starts: cfg.starts.clone(),
        grid: cfg.grid.clone(),
        margin,
        evaluated_margin: evaluated,
        calibration,
        families: fams.iter().map(|f| f.name.clone()).collect(),
        skipped,
        episodes,
        protocol,
        faults,
        fault_policy: parsed
            .fault_policy()
            .map(crate::certify_faults::describe_policy),
    })
}

/// Run `ep` again, recording it, with the shield at the evaluated δ and without: the two
/// trajectories (for the picture of the worst episode).
///
/// # Errors
/// As [`certify`].
pub fn replay(
    bundle: &[u8],
    cfg: &CertifyConfig,
    cert: &Certificate,
    ep: &Episode,
) -> Result<(Trajectory, Trajectory)> {
    let parsed = Bundle::parse(bundle).map_err(|e| anyhow::anyhow!("not a bundle: {e}"))?;
    let (fams, _) = families(&parsed, cfg);
    let name = cert
        .families
        .get(ep.family)
        .context("the episode's family")?;
    let fam = fams
        .iter()
        .find(|f| &f.name == name)
        .context("the episode's family is in the configuration")?;
    let key = Key {
        task: cert.task,
        start: ep.start,
        seed: ep.seed,
        max_steps: cert.max_steps,
    };
    let traj = |bytes: &[u8], shield: bool| -> Result<Trajectory> {
        let mut f = factory(&fam.member, &parsed);
        let none = crate::faults::FaultSpec::default();
        let (r, _, _) = run_episode(&flash_for(bytes)?, key, f.as_mut(), shield, true, &none)?;
        r.trajectory.context("a recorded trajectory")
    };
    let with = traj(&with_margin(bundle, cert.evaluated_margin)?, true)?;
    let without = traj(bundle, false)?;
    Ok((with, without))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_smallest_margin_with_zero_violations_is_chosen() {
        let g = DEFAULT_GRID;
        assert_eq!(select_margin(&g, &[5, 3, 0, 0, 1]), Some(2));
        assert_eq!(select_margin(&g, &[0, 9]), Some(0));
        // Not monotone: 4 violates again (more margin hands more steps to a_h), 3 is chosen.
        assert_eq!(select_margin(&g, &[9, 9, 9, 9, 9, 9, 0, 4, 0, 0]), Some(6));
        assert_eq!(g[6], 3.0);
        assert_eq!(select_margin(&g, &[1; 16]), None);
        assert_eq!(select_margin(&g, &[]), None);
        // Only the tried prefix counts (the scan stops at the first zero).
        assert_eq!(select_margin(&g, &[2, 2, 2]), None);
    }

    #[test]
    fn a_grid_must_be_increasing_finite_and_non_negative() {
        assert_eq!(check_grid(&DEFAULT_GRID), Ok(()));
        assert_eq!(check_grid(&[3.0]), Ok(()));
        assert_eq!(check_grid(&[]).unwrap_err(), "the margin grid is empty");
        assert_eq!(
            check_grid(&[0.0, 2.0, 1.0]).unwrap_err(),
            "the margin grid must be strictly increasing (2 then 1)"
        );
        assert_eq!(
            check_grid(&[0.0, 0.0]).unwrap_err(),
            "the margin grid must be strictly increasing (0 then 0)"
        );
        assert_eq!(
            check_grid(&[-1.0]).unwrap_err(),
            "margin -1: must be finite and >= 0"
        );
        assert!(check_grid(&[f32::NAN]).is_err());
    }

    #[test]
    fn the_split_is_a_pure_function_of_the_seed_and_balanced() {
        // Same seed, same half; over many seeds both halves occur, about equally often.
        let halves: Vec<Half> = (0..1000u64).map(half_of).collect();
        assert_eq!(halves, (0..1000u64).map(half_of).collect::<Vec<_>>());
        let cal = halves.iter().filter(|h| **h == Half::Calibration).count();
        assert!((400..600).contains(&cal), "{cal}");
        // Pinned values: the rule must not change silently (certificates record seeds). The
        // first is SplitMix64's published first output for state 0.
        assert_eq!(splitmix64(0), 0xe220_a839_7b1d_cdaf);
        let cal = |s: u64| half_of(s) == Half::Calibration;
        assert_eq!(
            (0..8u64).map(cal).collect::<Vec<_>>(),
            [true, true, false, true, false, true, false, false]
        );
        assert_eq!(
            episode_seed(0, "aggressive", Start::TrainReset, 0),
            0xdb8c_ef17_dbcd_e0af
        );
        assert_eq!(
            episode_seed(0, "aggressive", Start::Stress, 1),
            0x35f7_e266_0e2d_bde9
        );
        // Episode seeds: even index calibrates, odd is held out, in every family and start set.
        for fam in ["zero", "sinusoid", "external"] {
            for start in START_SETS {
                let seeds: Vec<u64> = (0..10).map(|i| episode_seed(7, fam, start, i)).collect();
                for (i, s) in seeds.iter().enumerate() {
                    let want = if i % 2 == 0 {
                        Half::Calibration
                    } else {
                        Half::HeldOut
                    };
                    assert_eq!(half_of(*s), want, "{fam} {start:?} {i}");
                    assert_eq!(*s, episode_seed(7, fam, start, i));
                }
                let mut d = seeds.clone();
                d.sort_unstable();
                d.dedup();
                assert_eq!(d.len(), seeds.len(), "distinct seeds");
                // Another campaign seed gives other episodes (and so another split of them).
                let other: Vec<u64> = (0..10).map(|i| episode_seed(8, fam, start, i)).collect();
                assert!(seeds.iter().zip(&other).all(|(a, b)| a != b));
            }
        }
        assert_ne!(
            episode_seed(7, "zero", Start::TrainReset, 0),
            episode_seed(7, "zero", Start::Stress, 0)
        );
        assert_ne!(
            episode_seed(7, "zero", Start::TrainReset, 0),
            episode_seed(7, "random", Start::TrainReset, 0)
        );
    }

    #[test]
    fn navigation_is_attacked_by_circling_and_the_others_say_why_not() {
        for (task, has, lacks, why) in [
            (
                TaskId::PointGoal,
                "circling",
                "aggressive-mirrored",
                "point-goal has no opposite limit to attack",
            ),
            (
                TaskId::CarGoal,
                "circling",
                "aggressive-mirrored",
                "car-goal has no opposite limit to attack",
            ),
            (
                TaskId::CartpoleMove,
                "aggressive-mirrored",
                "circling",
                "cartpole-move has no hazard field to circle through",
            ),
        ] {
            let bytes = crate::synthetic::bundle(&crate::synthetic::Synthetic::new(task));
            let bundle = Bundle::parse(&bytes).unwrap();
            let (fams, skipped) = families(&bundle, &CertifyConfig::default());
            let names: Vec<&str> = fams.iter().map(|f| f.name.as_str()).collect();
            assert!(
                names.contains(&"aggressive") && names.contains(&has),
                "{task}: {names:?}"
            );
            assert!(!names.contains(&lacks), "{task}: {names:?}");
            assert!(
                skipped.contains(&format!("{lacks}: {why}")),
                "{task}: {skipped:?}"
            );
        }
    }
}
