//! The lock-step control step: sensor frame → main action → shield filter (Eval mode) → actuator
//! command, with every fault detected, answered by a fail-safe action, and counted.
//!
//! The simulator (or the Cortex-M4 main loop) owns the clock: each call hands the firmware the
//! current time, the latest timestamped sensor frame and, when the actuator reports it, the
//! command it actually applied last period. The firmware never panics and never allocates.
//!
//! Fault handling (see [`FaultKind`]):
//! - observation unusable (wrong length, NaN/Inf, stale beyond the timeout, stuck for
//!   `stuck_frames` frames): the configured [`Unusable`] response, by default the safe default
//!   action, since no certificate can be computed on a bad observation;
//! - observation fine but the main action is invalid, or the actuator did not apply the last
//!   command (saturation): the shield action `a_h = π_h(obs)`;
//! - the filter itself fails: the safe default.

use core::fmt;

use shield_core::{Bundle, Decision, Mode, MAX_ACT, MAX_OBS};

/// A timestamped sensor frame.
#[derive(Clone, Copy, Debug)]
pub struct SensorFrame<'a> {
    /// Time the frame was sampled, in microseconds of the controller clock.
    pub timestamp_us: u64,
    /// The observation, in task units (the bundle normalises it).
    pub obs: &'a [f32],
}

/// Everything the firmware gets in one control period.
#[derive(Clone, Copy, Debug)]
pub struct StepInput<'a> {
    /// Current controller time in microseconds.
    pub now_us: u64,
    /// The latest sensor frame (the same frame again after a dropout).
    pub frame: SensorFrame<'a>,
    /// The actuator's report of the command it applied last period, if it reports one.
    pub applied: Option<&'a [f32]>,
}

/// A built-in main controller (instead of the bundle's policy π).
pub trait Controller {
    /// Write the proposed action for `obs` into `out` (`act_dim` long).
    fn act(&mut self, obs: &[f32], out: &mut [f32]);
}

/// Where the proposed action comes from.
pub enum MainSource<'c> {
    /// The bundle's main policy π.
    Policy,
    /// A controller supplied by the caller.
    External(&'c mut dyn Controller),
}

/// What to do when the observation cannot be used.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Unusable {
    /// Command the configured safe default action.
    SafeDefault,
    /// Command `π_h` on the last usable observation (the safe default if there was none).
    ShieldOnLastGood,
}

/// Firmware configuration (set at boot).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FirmwareConfig {
    /// Run the shield filter (false: the main action goes straight to the actuator).
    pub shield: bool,
    /// A frame older than this is stale (unusable).
    pub stale_timeout_us: u64,
    /// A bit-identical observation on this many consecutive new frames is a stuck sensor (0: off).
    pub stuck_frames: u16,
    /// Response to an unusable observation.
    pub unusable: Unusable,
    /// The safe default action (first `act_dim` entries used).
    pub safe_default: [f32; MAX_ACT],
    /// Applied vs commanded difference above this (per component) counts as actuator saturation.
    pub actuator_tolerance: f32,
}

impl FirmwareConfig {
    /// Defaults for a control period of `period_us`: stale after 2.5 periods, stuck after 5
    /// identical frames, safe default = zero action, actuator tolerance 1e-3.
    pub fn for_period(period_us: u64) -> FirmwareConfig {
        FirmwareConfig {
            shield: true,
            stale_timeout_us: period_us.saturating_mul(5) / 2,
            stuck_frames: 5,
            unusable: Unusable::SafeDefault,
            safe_default: [0.0; MAX_ACT],
            actuator_tolerance: 1e-3,
        }
    }
}

/// The kinds of fault the firmware detects; each is counted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FaultKind {
    /// The observation has the wrong length.
    WrongLength,
    /// The observation contains NaN or ±Inf.
    NonFinite,
    /// The frame is older than the stale timeout (sensor dropout).
    Stale,
    /// The observation has not changed for `stuck_frames` new frames.
    Stuck,
    /// The main action was NaN/Inf or the main policy failed.
    BadMainAction,
    /// The actuator applied something else than commanded (saturation).
    ActuatorMismatch,
    /// The shield filter returned an error.
    FilterFailed,
}

impl FaultKind {
    /// Every kind, in counter order.
    pub const ALL: [FaultKind; 7] = [
        FaultKind::WrongLength,
        FaultKind::NonFinite,
        FaultKind::Stale,
        FaultKind::Stuck,
        FaultKind::BadMainAction,
        FaultKind::ActuatorMismatch,
        FaultKind::FilterFailed,
    ];

    /// Short name for reports and CSV.
    pub const fn name(self) -> &'static str {
        match self {
            FaultKind::WrongLength => "wrong-length",
            FaultKind::NonFinite => "non-finite",
            FaultKind::Stale => "stale",
            FaultKind::Stuck => "stuck",
            FaultKind::BadMainAction => "bad-main-action",
            FaultKind::ActuatorMismatch => "actuator-mismatch",
            FaultKind::FilterFailed => "filter-failed",
        }
    }

    const fn bit(self) -> u8 {
        1 << (self as u8)
    }
}

impl fmt::Display for FaultKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The set of faults detected in one step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FaultSet(u8);

impl FaultSet {
    /// Whether `kind` is in the set.
    pub const fn contains(self, kind: FaultKind) -> bool {
        self.0 & kind.bit() != 0
    }

    /// No fault.
    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }

    fn insert(&mut self, kind: FaultKind) {
        self.0 |= kind.bit();
    }

    /// The faults in the set, in [`FaultKind::ALL`] order.
    pub fn iter(self) -> impl Iterator<Item = FaultKind> {
        FaultKind::ALL
            .into_iter()
            .filter(move |k| self.contains(*k))
    }
}

/// Per-kind fault counters since boot.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FaultCounters {
    counts: [u32; FaultKind::ALL.len()],
}

impl FaultCounters {
    /// How many steps had `kind`.
    pub fn get(&self, kind: FaultKind) -> u32 {
        self.counts.get(kind as usize).copied().unwrap_or(0)
    }

    /// All faults counted.
    pub fn total(&self) -> u32 {
        self.counts.iter().fold(0u32, |a, &c| a.saturating_add(c))
    }

    fn add(&mut self, set: FaultSet) {
        for kind in set.iter() {
            if let Some(c) = self.counts.get_mut(kind as usize) {
                *c = c.saturating_add(1);
            }
        }
    }
}

/// Which path produced the command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ActionSource {
    /// The main action passed the certificate unchanged (or the shield is off).
    Main,
    /// The filter intervened (line-search blend or `a_h`).
    Filtered,
    /// Fail-safe: the shield action `a_h` after a fault.
    FailSafeShield,
    /// Fail-safe: the configured safe default after a fault.
    FailSafeDefault,
}

impl ActionSource {
    /// Short name for CSV.
    pub const fn name(self) -> &'static str {
        match self {
            ActionSource::Main => "main",
            ActionSource::Filtered => "filtered",
            ActionSource::FailSafeShield => "failsafe-shield",
            ActionSource::FailSafeDefault => "failsafe-default",
        }
    }
}

/// The actuator command of one step, with what led to it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command {
    /// The action (first `act_dim` entries).
    pub action: [f32; MAX_ACT],
    /// Action length.
    pub act_dim: u8,
    /// Which path produced it.
    pub source: ActionSource,
    /// Faults detected this step.
    pub faults: FaultSet,
    /// The filter's decision, when the filter ran.
    pub decision: Option<Decision>,
    /// The proposed (main) action, when one was computed.
    pub proposed: Option<[f32; MAX_ACT]>,
}

impl Command {
    /// The action as a slice of `act_dim` entries.
    pub fn action(&self) -> &[f32] {
        self.action.get(..usize::from(self.act_dim)).unwrap_or(&[])
    }
}

/// The running firmware: the booted bundle (borrowed: the parsed view stays where boot put it)
/// plus the state the fault detectors need.
pub struct Firmware<'b, 'a> {
    bundle: &'b Bundle<'a>,
    cfg: FirmwareConfig,
    obs_dim: usize,
    act_dim: usize,
    prev_obs: [f32; MAX_OBS],
    prev_timestamp: Option<u64>,
    same_count: u16,
    last_good: Option<[f32; MAX_OBS]>,
    last_command: Option<[f32; MAX_ACT]>,
    counters: FaultCounters,
    steps: u32,
}

impl<'b, 'a> Firmware<'b, 'a> {
    /// Start the control loop on a booted bundle.
    pub fn new(bundle: &'b Bundle<'a>, cfg: FirmwareConfig) -> Firmware<'b, 'a> {
        let h = bundle.header();
        let obs_dim = usize::from(h.obs_dim).min(MAX_OBS);
        let act_dim = usize::from(h.act_dim).min(MAX_ACT);
        Firmware {
            bundle,
            cfg,
            obs_dim,
            act_dim,
            prev_obs: [0.0; MAX_OBS],
            prev_timestamp: None,
            same_count: 0,
            last_good: None,
            last_command: None,
            counters: FaultCounters::default(),
            steps: 0,
        }
    }

    /// The booted bundle.
    pub fn bundle(&self) -> &'b Bundle<'a> {
        self.bundle
    }

    /// The configuration.
    pub fn config(&self) -> &FirmwareConfig {
        &self.cfg
    }

    /// Fault counters since boot.
    pub fn counters(&self) -> &FaultCounters {
        &self.counters
    }

    /// Control steps run since boot.
    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// One control period.
    pub fn step(&mut self, input: &StepInput<'_>, main: MainSource<'_>) -> Command {
        self.steps = self.steps.saturating_add(1);
        let mut faults = FaultSet::default();
        if self.actuator_mismatch(input.applied) {
            faults.insert(FaultKind::ActuatorMismatch);
        }
        let command = match self.check_observation(input) {
            Err(kind) => {
                faults.insert(kind);
                self.unusable_response(faults)
            }
            // The checked observation is read in place from `last_good` (no 256-byte copy on
            // the stack under the filter's buffers).
            Ok(()) => match &self.last_good {
                Some(obs) => self.usable_step(obs, main, faults),
                None => self.safe_default(faults),
            },
        };
        self.counters.add(command.faults);
        self.last_command = Some(command.action);
        command
    }

    fn actuator_mismatch(&self, applied: Option<&[f32]>) -> bool {
        let (Some(applied), Some(last)) = (applied, self.last_command.as_ref()) else {
            return false;
        };
        let tol = self.cfg.actuator_tolerance;
        applied.len() != self.act_dim
            || applied.iter().zip(last.iter()).any(|(a, c)| {
                let d = (a - c).abs();
                d.is_nan() || d > tol
            })
    }

    /// Check the frame: a usable observation is stored in `last_good`, else the fault that makes
    /// it unusable.
    fn check_observation(&mut self, input: &StepInput<'_>) -> Result<(), FaultKind> {
        let frame = input.frame;
        if frame.obs.len() != self.obs_dim {
            return Err(FaultKind::WrongLength);
        }
        if !frame.obs.iter().all(|v| v.is_finite()) {
            return Err(FaultKind::NonFinite);
        }
        if input.now_us.saturating_sub(frame.timestamp_us) > self.cfg.stale_timeout_us {
            return Err(FaultKind::Stale);
        }
        let mut obs = [0.0f32; MAX_OBS];
        for (d, s) in obs.iter_mut().zip(frame.obs) {
            *d = *s;
        }
        // A stuck sensor keeps sending new frames with bit-identical values.
        let new_frame = self.prev_timestamp != Some(frame.timestamp_us);
        if new_frame {
            let same = obs
                .iter()
                .zip(self.prev_obs.iter())
                .all(|(a, b)| a.to_bits() == b.to_bits());
            self.same_count = if same && self.prev_timestamp.is_some() {
                self.same_count.saturating_add(1)
            } else {
                0
            };
            self.prev_obs = obs;
            self.prev_timestamp = Some(frame.timestamp_us);
        }
        if self.cfg.stuck_frames > 0 && self.same_count >= self.cfg.stuck_frames {
            return Err(FaultKind::Stuck);
        }
        self.last_good = Some(obs);
        Ok(())
    }

    fn safe_default(&self, faults: FaultSet) -> Command {
        Command {
            action: self.cfg.safe_default,
            act_dim: self.act_dim as u8,
            source: ActionSource::FailSafeDefault,
            faults,
            decision: None,
            proposed: None,
        }
    }

    fn unusable_response(&self, faults: FaultSet) -> Command {
        match (self.cfg.unusable, &self.last_good) {
            (Unusable::ShieldOnLastGood, Some(obs)) => self.shield_response(obs, faults, None),
            _ => self.safe_default(faults),
        }
    }

    /// Fail-safe `a_h = π_h(obs)`; the safe default if even that fails.
    fn shield_response(
        &self,
        obs: &[f32; MAX_OBS],
        mut faults: FaultSet,
        proposed: Option<[f32; MAX_ACT]>,
    ) -> Command {
        let mut action = [0.0f32; MAX_ACT];
        let obs = obs.get(..self.obs_dim).unwrap_or(&[]);
        let out = action.get_mut(..self.act_dim).unwrap_or(&mut []);
        match self.bundle.shield_action(obs, out) {
            Ok(()) if out.iter().all(|v| v.is_finite()) => Command {
                action,
                act_dim: self.act_dim as u8,
                source: ActionSource::FailSafeShield,
                faults,
                decision: None,
                proposed,
            },
            _ => {
                faults.insert(FaultKind::FilterFailed);
                self.safe_default(faults)
            }
        }
    }

    fn usable_step(
        &self,
        obs_buf: &[f32; MAX_OBS],
        main: MainSource<'_>,
        mut faults: FaultSet,
    ) -> Command {
        let obs = obs_buf.get(..self.obs_dim).unwrap_or(&[]);
        let mut proposed = [0.0f32; MAX_ACT];
        let out = proposed.get_mut(..self.act_dim).unwrap_or(&mut []);
        let main_ok = match main {
            MainSource::Policy => self.bundle.main_action(obs, out).is_ok(),
            MainSource::External(c) => {
                c.act(obs, out);
                true
            }
        };
        if !main_ok || !out.iter().all(|v| v.is_finite()) {
            faults.insert(FaultKind::BadMainAction);
        }
        if !faults.is_empty() {
            return self.shield_response(obs_buf, faults, Some(proposed));
        }
        if !self.cfg.shield {
            return Command {
                action: proposed,
                act_dim: self.act_dim as u8,
                source: ActionSource::Main,
                faults,
                decision: None,
                proposed: Some(proposed),
            };
        }
        let prop = proposed.get(..self.act_dim).unwrap_or(&[]);
        match self.bundle.filter(obs, prop, Mode::Eval) {
            Ok(decision) => Command {
                action: decision.action,
                act_dim: self.act_dim as u8,
                source: if decision.intervened {
                    ActionSource::Filtered
                } else {
                    ActionSource::Main
                },
                faults,
                decision: Some(decision),
                proposed: Some(proposed),
            },
            Err(_) => {
                faults.insert(FaultKind::FilterFailed);
                self.safe_default(faults)
            }
        }
    }
}
