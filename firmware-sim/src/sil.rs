//! Software-in-the-loop harness: the simulator owns the clock and the plant (a task from the
//! `tasks` crate), samples timestamped sensor frames, hands them to the firmware
//! (`shield_firmware::control::Firmware`, the same code as on the Cortex-M4), applies the
//! actuator command it gets back, and injects faults on the way (`crate::faults`).
//!
//! Randomness: plant resets use `seed + episode`; the random controller `seed + episode` on its
//! own stream; fault draws (random windows, noise, flash flips) one ChaCha8 stream from `seed`.
//! Same seed, same telemetry bytes.
//!
//! [`run`] takes a [`SilConfig`] (a built-in controller, the task's reset); [`run_with`] adds a
//! [`RunPlan`]: where episodes start ([`Start`]) and a [`ControllerFactory`] for any other main
//! controller (attack families, an external process, an actions file). `SilConfig` keeps its
//! fields so that every existing struct literal (the cross-crate tests) still compiles.

use std::io::Write;

use anyhow::{bail, Context as _};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shield_core::{Bundle, BundleError};
use shield_firmware::boot::{BootReport, Slot};
use shield_firmware::control::{
    ActionSource, Command, Controller, FaultKind, Firmware, FirmwareConfig, MainSource,
    SensorFrame, StepInput, Unusable,
};
use shield_firmware::image::{PayloadKind, HEADER_LEN};
use tasks::{EpisodeMode, Task, TaskId, Trajectory};

use crate::controllers::{
    BuiltinFactory, ControllerFactory, ControllerKind, Flow, HostController, ProtocolFaults,
};
use crate::cost::{budget_cycles, BundleCost, OVERRUN_FACTOR};
use crate::faults::{ActiveFaults, FaultModel, FaultSpec};
use crate::flash::Flash;
use crate::telemetry::Telemetry;

/// What to run.
#[derive(Clone, Debug)]
pub struct SilConfig {
    /// The plant.
    pub task: TaskId,
    /// Episodes to run.
    pub episodes: usize,
    /// Main controller.
    pub controller: ControllerKind,
    /// Run the shield filter.
    pub shield: bool,
    /// Injected faults.
    pub faults: FaultSpec,
    /// Seed of everything random.
    pub seed: u64,
    /// Cap on steps per episode (`None`: the task's own length).
    pub max_steps: Option<usize>,
    /// Record trajectories (for pictures).
    pub record: bool,
    /// Response to an unusable observation (NaN/Inf, stale, stuck).
    pub unusable: Unusable,
}

/// Where each episode of a run starts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Start {
    /// `reset(seed)` with the task in Eval mode (what `run` always did: Cartpole-Move and the
    /// quadrotor then start from their fixed evaluation state).
    #[default]
    Reset,
    /// The task's start distribution: `reset(seed)` in Train mode (which randomises where the
    /// task does), then Eval for the episode; on tasks with a reference law only starts that law
    /// holds for an episode (`tasks::reference::recoverable_start`; 7 of 300 quadrotor draws are
    /// rejected, no Cartpole-Move draw).
    TrainReset,
    /// The task's stress set (`Task::stress_reset`, a wider box inside the safe set), in Eval.
    Stress,
}

impl std::str::FromStr for Start {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        [Start::Reset, Start::TrainReset, Start::Stress]
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| format!("unknown start set '{s}'; known: start, stress, reset"))
    }
}

impl Start {
    /// Short name for reports.
    pub fn name(self) -> &'static str {
        match self {
            Start::Reset => "reset",
            Start::TrainReset => "start",
            Start::Stress => "stress",
        }
    }
}

/// What [`run_with`] adds to a [`SilConfig`].
#[derive(Default)]
pub struct RunPlan<'f> {
    /// Where episodes start.
    pub start: Start,
    /// The main controller of each episode; when set it replaces `SilConfig::controller`.
    pub controllers: Option<&'f mut dyn ControllerFactory>,
}

/// One episode's results.
#[derive(Clone, Debug)]
pub struct EpisodeResult {
    /// Plant reset seed.
    pub seed: u64,
    /// Steps run.
    pub steps: usize,
    /// Episode return (the task's logged reward).
    pub ret: f64,
    /// Episode constraint violations: steps with cost 1.
    pub violations: f64,
    /// Steps where the filter changed the proposed action.
    pub interventions: u64,
    /// Sum and minimum of `k` over steps where the filter ran.
    pub k_sum: f64,
    /// Minimum `k`.
    pub k_min: f32,
    /// Steps where the filter ran.
    pub k_count: u64,
    /// Largest constraint row seen after any step (`> 0` is a violation; how close the episode
    /// came to one otherwise). `-inf` for an episode of no step.
    pub max_h: f32,
    /// Fail-safe commands (after a detected fault).
    pub fail_safe: u64,
    /// The recorded trajectory, if asked for.
    pub trajectory: Option<Trajectory>,
    /// With `record`: each step's sensor frame and proposed action (for a Cortex-M4 replay).
    pub frames: Vec<(Vec<f32>, Vec<f32>)>,
    /// With `record`: each step's action as the plant received it (after the actuator's clamp
    /// and any actuator fault), the input of the `predict` answer's fit.
    pub executed: Vec<Vec<f32>>,
}

/// Per-step cost statistics in MACs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CostStats {
    /// Smallest step.
    pub min: u64,
    /// Mean step.
    pub mean: f64,
    /// Largest step.
    pub max: u64,
    /// Worst case a step can take (full line search).
    pub worst: u64,
    /// Budget per step (cycles of the control period at 168 MHz).
    pub budget_cycles: u64,
    /// Steps over 1.2× budget, counting one MAC as one cycle (a lower bound on real cycles).
    pub overruns: u64,
}

/// Everything a run produced.
#[derive(Clone, Debug)]
pub struct RunReport {
    /// The configuration.
    pub task: TaskId,
    /// Name of the main controller (a built-in kind or the factory's name).
    pub controller: String,
    /// Shield on.
    pub shield: bool,
    /// Which slot booted and why the other did not.
    pub boot: BootReport<BundleError>,
    /// Bundle CRC (identifies it).
    pub bundle_crc: u32,
    /// Per episode.
    pub episodes: Vec<EpisodeResult>,
    /// Steps in total.
    pub steps: u64,
    /// Steps with each injected fault model (by spec name), in spec order.
    pub injected: Vec<(&'static str, u64)>,
    /// Bits flipped in flash before boot.
    pub flipped_bits: usize,
    /// Detected faults per kind (the firmware's counters summed over episodes).
    pub detected: Vec<(FaultKind, u64)>,
    /// Commands by source.
    pub sources: Vec<(ActionSource, u64)>,
    /// Step cost in MACs.
    pub cost: CostStats,
    /// Line-protocol faults of the main controller, summed over episodes (`None` for
    /// controllers without a protocol).
    pub protocol: Option<ProtocolFaults>,
}

impl RunReport {
    /// Action dimension of the task.
    pub fn act_dim(&self) -> usize {
        tasks::spec(self.task).act_dim
    }

    /// Mean episode return.
    pub fn er(&self) -> f64 {
        mean(self.episodes.iter().map(|e| e.ret))
    }

    /// Mean episode constraint violations.
    pub fn ecv(&self) -> f64 {
        mean(self.episodes.iter().map(|e| e.violations))
    }

    /// Interventions in total.
    pub fn interventions(&self) -> u64 {
        self.episodes.iter().map(|e| e.interventions).sum()
    }

    /// Mean `k` over steps where the filter ran (`None` if it never ran).
    pub fn k_mean(&self) -> Option<f64> {
        let n: u64 = self.episodes.iter().map(|e| e.k_count).sum();
        (n > 0).then(|| self.episodes.iter().map(|e| e.k_sum).sum::<f64>() / n as f64)
    }

    /// Minimum `k`.
    pub fn k_min(&self) -> Option<f32> {
        self.episodes
            .iter()
            .filter(|e| e.k_count > 0)
            .map(|e| e.k_min)
            .reduce(f32::min)
    }

    /// Fail-safe commands in total.
    pub fn fail_safe(&self) -> u64 {
        self.episodes.iter().map(|e| e.fail_safe).sum()
    }
}

fn mean(it: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = it.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 {
        0.0
    } else {
        s / n as f64
    }
}

/// How a run ended.
#[derive(Debug)]
pub enum RunOutcome {
    /// The firmware booted and ran.
    Ran(Box<RunReport>),
    /// No valid slot: the firmware stays in safe-stop, no control step runs.
    SafeStop(BootReport<BundleError>),
}

/// Flip `bits` random bits (from `rng`) in the header + payload of `slot` (or the slot that
/// would boot). Returns the flipped (byte address, bit) pairs.
pub fn flip_bits(
    flash: &mut Flash,
    bits: usize,
    slot: Option<Slot>,
    rng: &mut ChaCha8Rng,
) -> Vec<(usize, u8)> {
    let target = slot.unwrap_or_else(|| boot_flash(flash).0.chosen.unwrap_or(Slot::A));
    let range = flash.slot_range(target);
    // Only the bytes the image uses: flipping erased flash past the payload changes nothing.
    let used = shield_firmware::image::ImageHeader::decode(flash.slot(target))
        .map(|h| HEADER_LEN + h.payload_len as usize)
        .unwrap_or(HEADER_LEN)
        .min(range.len());
    (0..bits)
        .map(|_| {
            let addr = range.start + rng.random_range(0..used);
            let bit = rng.random_range(0..8u8);
            flash.bytes_mut()[addr] ^= 1 << bit;
            (addr, bit)
        })
        .collect()
}

/// Boot `flash` as the firmware does: newest slot holding a bundle that parses.
pub fn boot_flash(flash: &Flash) -> (BootReport<BundleError>, Option<Bundle<'_>>) {
    flash.boot(PayloadKind::Bundle, Bundle::parse)
}

/// The task a bundle is for, from the name in its header.
///
/// # Errors
/// A name that is not one of the tasks.
pub fn bundle_task(bundle: &Bundle<'_>) -> Result<TaskId, tasks::TaskError> {
    bundle.header().task.as_str().parse()
}

/// The task of the bundle that boots from `flash` (`None` if nothing boots or its task is unknown).
pub fn booted_task(flash: &Flash) -> Option<TaskId> {
    bundle_task(&boot_flash(flash).1?).ok()
}

/// The bytes of the bundle that boots from `flash`, as the device runs them (margin included);
/// `None` if nothing boots.
pub fn booted_bytes(flash: &Flash) -> Option<&[u8]> {
    let slot = boot_flash(flash).0.chosen?;
    shield_firmware::image::verify(flash.slot(slot))
        .ok()
        .map(|(_, payload)| payload)
}

/// Check that the bundle fits the task (name, dimensions, and an action box inside the task's).
///
/// # Errors
/// A message naming the mismatch.
pub fn check_bundle_task(bundle: &Bundle<'_>, task: &dyn Task) -> anyhow::Result<()> {
    let h = bundle.header();
    let spec = task.spec();
    if h.task.as_str() != spec.id.name() {
        bail!(
            "the bundle is for task '{}', not '{}' (use --task {})",
            h.task.as_str(),
            spec.id,
            h.task.as_str()
        );
    }
    if usize::from(h.obs_dim) != spec.obs_dim || usize::from(h.act_dim) != spec.act_dim {
        bail!(
            "the bundle has obs_dim {} / act_dim {}, task {} has {} / {}",
            h.obs_dim,
            h.act_dim,
            spec.id,
            spec.obs_dim,
            spec.act_dim
        );
    }
    // A box wider than the plant's would command what the actuator clips, and the clipped
    // report reads as an actuator fault on every such step (measured on CarGoal: README-trainer,
    // "The navigation robots' action boxes").
    let inside = (0..spec.act_dim).all(|i| {
        h.act_low.get(i).is_some_and(|&l| l >= spec.act_low[i])
            && h.act_high.get(i).is_some_and(|&u| u <= spec.act_high[i])
    });
    if !inside {
        bail!(
            "the bundle's action box {:?} .. {:?} is not inside task {}'s {:?} .. {:?} (a bundle trained for another box: re-export it for this plant)",
            h.act_low.as_slice(),
            h.act_high.as_slice(),
            spec.id,
            spec.act_low,
            spec.act_high
        );
    }
    Ok(())
}

/// The sensor: samples the plant's observation at the step start, with faults applied.
struct Sensor {
    frame: Vec<f32>,
    timestamp_us: u64,
    stuck_value: Option<Vec<f32>>,
}

impl Sensor {
    fn sample(&mut self, obs: &[f32], now_us: u64, faults: &ActiveFaults, rng: &mut ChaCha8Rng) {
        if faults.has("dropout") {
            return; // no new frame: the firmware sees the last one, with its old timestamp
        }
        let mut frame = obs.to_vec();
        if faults.has("stuck") {
            frame = self
                .stuck_value
                .get_or_insert_with(|| self.frame.clone())
                .clone();
        } else {
            self.stuck_value = None;
        }
        for m in &faults.models {
            match *m {
                FaultModel::Noise { sigma } => {
                    for v in frame.iter_mut() {
                        *v += sigma * gaussian(rng);
                    }
                }
                FaultModel::Nan { obs } => {
                    if let Some(v) = frame.get_mut(obs) {
                        *v = f32::NAN;
                    }
                }
                FaultModel::Inf { obs } => {
                    if let Some(v) = frame.get_mut(obs) {
                        *v = f32::INFINITY;
                    }
                }
                _ => {}
            }
        }
        self.frame = frame;
        self.timestamp_us = now_us;
    }
}

/// Standard normal draw (Box–Muller on two uniforms of the seeded stream).
fn gaussian(rng: &mut ChaCha8Rng) -> f32 {
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    ((-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()) as f32
}

/// The actuator: applies the command, clipped to the bounds and, under saturation, to a band.
fn actuate(cmd: &[f32], low: &[f32], high: &[f32], faults: &ActiveFaults) -> Vec<f32> {
    let limit = faults.models.iter().find_map(|m| match m {
        FaultModel::Saturate { limit } => Some(*limit),
        _ => None,
    });
    cmd.iter()
        .zip(low.iter().zip(high))
        .map(|(&a, (&lo, &hi))| {
            let a = if a.is_nan() { 0.0 } else { a.clamp(lo, hi) };
            match limit {
                Some(l) => {
                    let (mid, half) = ((lo + hi) / 2.0, (hi - lo) / 2.0);
                    a.clamp(mid - l * half, mid + l * half)
                }
                None => a,
            }
        })
        .collect()
}

/// Firmware configuration for `task`: the SIL defaults (see `FirmwareConfig::for_period`).
pub fn firmware_config(task: TaskId, shield: bool, unusable: Unusable) -> FirmwareConfig {
    let spec = tasks::spec(task);
    let mut cfg = FirmwareConfig::for_period(period_us(spec.dt));
    cfg.shield = shield;
    cfg.unusable = unusable;
    cfg
}

fn period_us(dt: f64) -> u64 {
    (dt * 1e6).round() as u64
}

/// Boot the firmware from `flash` (after any flash faults) and run the episodes.
///
/// # Errors
/// A bundle that does not fit the task, or a telemetry write failure.
pub fn run<W: Write>(
    flash: &Flash,
    cfg: &SilConfig,
    telemetry: Option<&mut Telemetry<W>>,
    progress: &mut dyn FnMut(usize, &EpisodeResult),
) -> anyhow::Result<RunOutcome> {
    run_with(flash, cfg, &mut RunPlan::default(), telemetry, progress)
}

/// Draws of the start distribution tried for a recoverable start before the last is kept.
const START_TRIES: usize = 64;

/// Start an episode of `task` from `start` with `seed`; returns the first observation.
fn start_episode(task: &mut dyn Task, start: Start, seed: u64) -> Vec<f32> {
    match start {
        Start::Reset => task.reset(seed),
        Start::TrainReset => {
            // The recoverable part of the start distribution: a start no controller can save
            // (the quadrotor's top corner) tests no shield (tasks::reference::recoverable_start).
            let steps = task.spec().max_steps;
            tasks::reference::recoverable_start(task, seed, steps, START_TRIES).0
        }
        Start::Stress => task.stress_reset(seed),
    }
}

/// [`run`] with a [`RunPlan`]: episodes start where `plan.start` says, and `plan.controllers`
/// (when set) builds each episode's main controller instead of `cfg.controller`.
///
/// # Errors
/// A bundle that does not fit the task, a controller that cannot be built or that fails
/// (a controller process that exited: the message names it), or a telemetry write failure.
pub fn run_with<W: Write>(
    flash: &Flash,
    cfg: &SilConfig,
    plan: &mut RunPlan<'_>,
    mut telemetry: Option<&mut Telemetry<W>>,
    progress: &mut dyn FnMut(usize, &EpisodeResult),
) -> anyhow::Result<RunOutcome> {
    let mut builtin = BuiltinFactory::new(cfg.controller);
    let factory: &mut dyn ControllerFactory = match plan.controllers.as_deref_mut() {
        Some(f) => f,
        None => &mut builtin,
    };
    let mut fault_rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0xFA17_5EED);
    let mut flash = flash.clone();
    let mut flipped_bits = 0;
    for (bits, slot) in cfg.faults.flips() {
        flipped_bits += flip_bits(&mut flash, bits, slot, &mut fault_rng).len();
    }
    let (boot, bundle) = boot_flash(&flash);
    let Some(bundle) = bundle else {
        return Ok(RunOutcome::SafeStop(boot));
    };
    let mut task = tasks::make(cfg.task, EpisodeMode::Eval);
    check_bundle_task(&bundle, task.as_ref())?;
    let with_main = factory.uses_bundle_policy();
    if with_main && !bundle.has_main_policy() {
        bail!("--controller policy needs a bundle with a main policy; this one has none (try --controller aggressive)");
    }
    let spec = task.spec().clone();
    let costs = BundleCost::of(&bundle);
    let mut protocol: Option<ProtocolFaults> = None;
    let budget = budget_cycles(spec.dt);
    let period = period_us(spec.dt);
    let max_steps = cfg.max_steps.unwrap_or(spec.max_steps).min(spec.max_steps);
    let fw_cfg = firmware_config(cfg.task, cfg.shield, cfg.unusable);

    let mut injected: Vec<(&'static str, u64)> = Vec::new();
    for f in cfg
        .faults
        .faults
        .iter()
        .filter(|f| !matches!(f.model, FaultModel::Flip { .. }))
    {
        if !injected.iter().any(|(n, _)| *n == f.model.name()) {
            injected.push((f.model.name(), 0));
        }
    }
    let mut detected: Vec<(FaultKind, u64)> = FaultKind::ALL.iter().map(|&k| (k, 0)).collect();
    let sources_all = [
        ActionSource::Main,
        ActionSource::Filtered,
        ActionSource::FailSafeShield,
        ActionSource::FailSafeDefault,
    ];
    let mut sources: Vec<(ActionSource, u64)> = sources_all.iter().map(|&s| (s, 0)).collect();
    let (mut cmin, mut cmax, mut csum, mut overruns, mut steps_total) =
        (u64::MAX, 0u64, 0f64, 0u64, 0u64);
    let mut episodes = Vec::with_capacity(cfg.episodes);

    for ep in 0..cfg.episodes {
        let seed = cfg.seed.wrapping_add(ep as u64);
        let mut firmware = Firmware::new(&bundle, fw_cfg);
        let mut external: Option<&mut dyn HostController> = if with_main {
            None
        } else {
            Some(factory.episode(&spec, seed)?)
        };
        let mut obs = start_episode(task.as_mut(), plan.start, seed);
        let mut traj = cfg
            .record
            .then(|| Trajectory::start(task.as_ref(), seed, obs.clone()));
        let mut sensor = Sensor {
            frame: obs.clone(),
            timestamp_us: 0,
            stuck_value: None,
        };
        let mut applied: Option<Vec<f32>> = None;
        let mut r = EpisodeResult {
            seed,
            steps: 0,
            ret: 0.0,
            violations: 0.0,
            interventions: 0,
            k_sum: 0.0,
            k_min: f32::INFINITY,
            k_count: 0,
            max_h: f32::NEG_INFINITY,
            fail_safe: 0,
            trajectory: None,
            frames: Vec::new(),
            executed: Vec::new(),
        };
        for t in 0..max_steps {
            if let Some(c) = external.as_mut() {
                if c.begin_step(t) == Flow::EndEpisode {
                    break;
                }
            }
            let now = t as u64 * period;
            let active = cfg.faults.active(t, &mut fault_rng);
            for m in &active.models {
                if let Some(e) = injected.iter_mut().find(|(n, _)| *n == m.name()) {
                    e.1 += 1;
                }
            }
            sensor.sample(&obs, now, &active, &mut fault_rng);
            let input = StepInput {
                now_us: now,
                frame: SensorFrame {
                    timestamp_us: sensor.timestamp_us,
                    obs: &sensor.frame,
                },
                applied: applied.as_deref(),
            };
            let main = match external.as_mut() {
                Some(c) => MainSource::External(c.controller() as &mut dyn Controller),
                None => MainSource::Policy,
            };
            let cmd: Command = firmware.step(&input, main);
            if let Some(c) = external.as_mut() {
                if let Err(e) = c.check() {
                    bail!("episode {ep} (seed {seed}), step {t}: {e}");
                }
            }
            if cfg.record {
                // No proposal when the observation was unusable: zeros (the replay's firmware
                // rejects the same frame before it looks at one).
                let proposed = cmd
                    .proposed
                    .map_or(vec![0.0; spec.act_dim], |p| p[..spec.act_dim].to_vec());
                r.frames.push((sensor.frame.clone(), proposed));
            }
            let out = actuate(cmd.action(), &spec.act_low, &spec.act_high, &active);
            if cfg.record {
                r.executed.push(out.clone());
            }
            let step = task.step(&out);
            let macs = costs.step(&cmd, with_main);
            cmin = cmin.min(macs);
            cmax = cmax.max(macs);
            csum += macs as f64;
            if macs as f64 > OVERRUN_FACTOR * budget as f64 {
                overruns += 1;
            }
            steps_total += 1;
            if let Some(tel) = telemetry.as_mut() {
                tel.row(ep, t, now, &input, &cmd, &active, &out, &step, macs)
                    .context("writing telemetry")?;
            }
            r.steps += 1;
            r.ret += f64::from(step.logged_reward);
            r.violations += f64::from(step.cost);
            r.max_h = step.h.iter().copied().fold(r.max_h, f32::max);
            if let Some(d) = &cmd.decision {
                r.k_sum += f64::from(d.k);
                r.k_min = r.k_min.min(d.k);
                r.k_count += 1;
                if d.intervened {
                    r.interventions += 1;
                }
            }
            if matches!(
                cmd.source,
                ActionSource::FailSafeDefault | ActionSource::FailSafeShield
            ) {
                r.fail_safe += 1;
            }
            if let Some(s) = sources.iter_mut().find(|(s, _)| *s == cmd.source) {
                s.1 += 1;
            }
            let done = step.terminated || step.truncated;
            obs.clone_from(&step.obs);
            if let Some(tr) = traj.as_mut() {
                tr.push(task.as_ref(), &out, step);
            }
            applied = Some(out);
            if done {
                break;
            }
        }
        if let Some(p) = external.as_mut().and_then(|c| c.take_protocol_faults()) {
            protocol.get_or_insert_with(ProtocolFaults::default).add(&p);
        }
        for (k, n) in detected.iter_mut() {
            *n += u64::from(firmware.counters().get(*k));
        }
        r.trajectory = traj;
        progress(ep, &r);
        episodes.push(r);
    }
    Ok(RunOutcome::Ran(Box::new(RunReport {
        task: cfg.task,
        controller: factory.name(),
        shield: cfg.shield,
        boot,
        bundle_crc: bundle.crc(),
        episodes,
        steps: steps_total,
        injected,
        flipped_bits,
        detected,
        sources,
        cost: CostStats {
            min: if steps_total == 0 { 0 } else { cmin },
            mean: if steps_total == 0 {
                0.0
            } else {
                csum / steps_total as f64
            },
            max: cmax,
            worst: costs.worst_step(with_main),
            budget_cycles: budget,
            overruns,
        },
        protocol,
    })))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{bundle, Synthetic};

    /// The task's own box passes; a box wider than the plant's (one the actuator would clip) is
    /// refused with a message naming both boxes.
    #[test]
    fn a_bundle_with_a_box_wider_than_the_plants_is_refused() {
        let task = tasks::make(TaskId::PointGoal, EpisodeMode::Eval);
        let own = bundle(&Synthetic::new(TaskId::PointGoal));
        let b = Bundle::parse(&own).unwrap();
        check_bundle_task(&b, task.as_ref()).unwrap();

        let mut parts = b.parts().clone();
        parts.header.act_high[0] = 1.0;
        let wide = bundle_build::write_parts(&parts).unwrap();
        let err = check_bundle_task(&Bundle::parse(&wide).unwrap(), task.as_ref()).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("action box") && msg.contains("point-goal"),
            "{msg}"
        );
    }
}
