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
//! - a bundle with a fault policy (format v2, `shield_core::FaultPolicy`) trusts a frame only if
//!   it is also fresh (a timestamp not seen before), inside the bundle's range per component and
//!   no further from the last trusted frame than the plant can move (`max_step` per step), or
//!   from the frame just before it when that one was in range (so a real jump the table did not
//!   foresee costs one frame, not a lock-out); the bundle's stuck count replaces the
//!   configuration's, and the bundle's answer and safe action replace [`Unusable`] and the
//!   configured safe default;
//! - with the answer `Predict`, the firmware also keeps an estimate of the state, one step ahead
//!   of the last trusted frame by the bundle's predictor and the executed actions: a fresh frame
//!   must also lie near it, and while blind the main controller and the filter run on it;
//! - observation fine but the main action is invalid, or the actuator did not apply the last
//!   command (saturation): the shield action `a_h = π_h(obs)`;
//! - the filter itself fails: the safe default.

use core::fmt;

use shield_core::{Answer, Bundle, Decision, FaultPolicy, Implausible, Mode, MAX_ACT, MAX_OBS};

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
    /// Use the bundle's fault policy (format v2) when it has one (false: behave as for a v1
    /// bundle; the benchmark of random frames sets it, since random frames are not plausible).
    pub fault_policy: bool,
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
            fault_policy: true,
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
    /// A component outside the bundle's plausible range (format v2).
    OutOfRange,
    /// A component moved further than the plant can in the time since the last trusted frame
    /// (format v2).
    Jump,
}

impl FaultKind {
    /// Every kind, in counter order.
    pub const ALL: [FaultKind; 9] = [
        FaultKind::WrongLength,
        FaultKind::NonFinite,
        FaultKind::Stale,
        FaultKind::Stuck,
        FaultKind::BadMainAction,
        FaultKind::ActuatorMismatch,
        FaultKind::FilterFailed,
        FaultKind::OutOfRange,
        FaultKind::Jump,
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
            FaultKind::OutOfRange => "out-of-range",
            FaultKind::Jump => "jump",
        }
    }

    const fn bit(self) -> u16 {
        1 << (self as u16)
    }
}

impl fmt::Display for FaultKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The set of faults detected in one step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FaultSet(u16);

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

/// The frame an answer keeps between steps.
#[derive(Clone, Copy, Debug)]
enum Memory {
    /// Nothing kept.
    Empty,
    /// `ExtrapolateShield`: the trusted frame before `last_good` and the steps between the two.
    Before([f32; MAX_OBS], u32),
    /// `Predict`: the estimate of the current state during a blind period, and the timestamp of
    /// the last frame it was re-anchored on (so the same frame is not taken twice).
    Estimate([f32; MAX_OBS], Option<u64>),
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
    /// Whether `prev_obs` was inside the plausible range (it may anchor the next frame).
    prev_in_range: bool,
    same_count: u16,
    last_good: Option<[f32; MAX_OBS]>,
    /// What the bundle's answer keeps between steps (one frame buffer for either answer that
    /// needs one: the firmware's RAM has no room for two).
    memory: Memory,
    /// Steps since the last trusted frame (0 on a step whose frame is trusted).
    blind: u32,
    /// The commands of the last two steps whose frame was trusted, newest first.
    trusted_commands: [Option<[f32; MAX_ACT]>; 2],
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
            prev_in_range: false,
            same_count: 0,
            last_good: None,
            memory: Memory::Empty,
            blind: 0,
            trusted_commands: [None; 2],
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
        self.predict_ahead(input.applied);
        let checked = self.check_observation(input);
        self.blind = match checked {
            Ok(()) => 0,
            Err(_) => self.blind.saturating_add(1),
        };
        let command = match checked {
            Err(FaultKind::NonFinite) if self.repairable(input.frame.obs) => {
                self.repaired_step(input.frame.obs, main, faults)
            }
            Err(kind) => {
                faults.insert(kind);
                if self.anchor_estimate(input, kind) {
                    self.predicted_step(main, faults)
                } else {
                    self.unusable_response(faults)
                }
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
        if checked.is_ok() {
            self.trusted_commands = [Some(command.action), self.trusted_commands[0]];
        }
        command
    }

    /// The repaired frame through the usual path, its `non-finite` fault counted. Not inlined:
    /// its frame buffer would otherwise sit in `step`'s frame under every filter call.
    #[inline(never)]
    fn repaired_step(&self, obs: &[f32], main: MainSource<'_>, faults: FaultSet) -> Command {
        let repaired = self.repaired(obs);
        let mut c = self.usable_step(&repaired, main, faults);
        c.faults.insert(FaultKind::NonFinite);
        c
    }

    /// Whether a non-finite frame may be repaired: the policy allows as many non-finite
    /// components, the blind period is within its repair bound, and the finite components
    /// pass the range and change checks against the last trusted frame.
    #[inline(never)]
    fn repairable(&self, obs: &[f32]) -> bool {
        let (Some(p), Some(_)) = (self.policy(), self.last_good.as_ref()) else {
            return false;
        };
        let bad = obs.iter().filter(|v| !v.is_finite()).count();
        if obs.len() != self.obs_dim
            || bad == 0
            || bad > usize::from(p.repair)
            || self.blind > u32::from(p.repair_frames)
        {
            return false;
        }
        let repaired = self.repaired(obs);
        let last = self
            .last_good
            .as_ref()
            .map(|l| (first(l, self.obs_dim), self.blind));
        p.check(first(&repaired, self.obs_dim), last).is_ok()
    }

    /// `obs` with its non-finite components taken from the last trusted frame.
    fn repaired(&self, obs: &[f32]) -> [f32; MAX_OBS] {
        let mut x = self.last_good.unwrap_or([0.0; MAX_OBS]);
        for (d, s) in x.iter_mut().zip(obs) {
            if s.is_finite() {
                *d = *s;
            }
        }
        x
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

    /// The bundle's fault policy (format v2), if it has one.
    fn policy(&self) -> Option<&'b FaultPolicy<'a>> {
        self.bundle.fault_policy().filter(|_| self.cfg.fault_policy)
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
        let policy = self.policy();
        let mut obs = [0.0f32; MAX_OBS];
        for (d, s) in obs.iter_mut().zip(frame.obs) {
            *d = *s;
        }
        let n = self.obs_dim;
        let in_range = policy.is_none_or(|p| p.check(obs.get(..n).unwrap_or(&[]), None).is_ok());
        // A stuck sensor keeps sending new frames with bit-identical values.
        let new_frame = self.prev_timestamp != Some(frame.timestamp_us);
        // Whether the frame just before (fresh and in range) vouches for this one, checked before
        // it is overwritten (no copy of it on the stack). Only while blind: after a trusted step
        // the frame before is the last trusted one, whose change check is the same test, and
        // its vouching would wave through a frame off the prediction (answer `Predict`).
        let anchored = new_frame
            && self.blind > 0
            && self.prev_in_range
            && policy.is_some_and(|p| {
                p.check(first(&obs, n), Some((first(&self.prev_obs, n), 1)))
                    .is_ok()
            });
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
            self.prev_in_range = in_range;
            self.prev_timestamp = Some(frame.timestamp_us);
        }
        let stuck_frames = policy.map_or(self.cfg.stuck_frames, |p| u16::from(p.stuck_frames));
        if let Some(p) = policy {
            // A frame seen before carries no news: with a policy it is not trusted again.
            if !new_frame {
                return Err(FaultKind::Stale);
            }
            self.plausible(p, &obs, anchored)?;
        }
        if stuck_frames > 0 && self.same_count >= stuck_frames {
            return Err(FaultKind::Stuck);
        }
        if policy.is_some_and(|p| matches!(p.answer, Answer::ExtrapolateShield { .. })) {
            if let Some(prev) = self.last_good {
                self.memory = Memory::Before(prev, self.blind.saturating_add(1));
            }
        }
        self.last_good = Some(obs);
        Ok(())
    }

    /// The policy's range check, then its change check against the last trusted frame
    /// (`blind + 1` steps back) and, with the answer `Predict`, against this step's prediction;
    /// a change that fails either is accepted when the frame just before (one step back, in
    /// range) vouches for it.
    fn plausible(
        &self,
        p: &FaultPolicy<'_>,
        obs: &[f32; MAX_OBS],
        anchored: bool,
    ) -> Result<(), FaultKind> {
        let n = self.obs_dim;
        let cut = |o| first(o, n);
        let kind = |e: Implausible| match e {
            Implausible::OutOfRange { .. } => FaultKind::OutOfRange,
            Implausible::Jump { .. } => FaultKind::Jump,
        };
        let blind = self.blind.saturating_add(1);
        let last = self.last_good.as_ref().map(|l| (cut(l), blind));
        // With the answer `Predict`: also within `blind · r` of this step's prediction.
        let predicted = match &self.memory {
            Memory::Estimate(e, _) if matches!(p.answer, Answer::Predict { .. }) => Some(e),
            _ => None,
        };
        let checked = p.check(cut(obs), last).and_then(|()| match predicted {
            Some(e) => p.check_prediction(cut(obs), cut(e), self.act_dim, blind),
            None => Ok(()),
        });
        match checked {
            Err(Implausible::Jump { .. }) if anchored => Ok(()),
            r => r.map_err(kind),
        }
    }

    /// The safe default action: the bundle's (format v2), else the configuration's.
    fn safe_action(&self) -> [f32; MAX_ACT] {
        let Some(p) = self.policy() else {
            return self.cfg.safe_default;
        };
        let mut a = [0.0f32; MAX_ACT];
        for (d, s) in a.iter_mut().zip(p.safe_action.iter()) {
            *d = *s;
        }
        a
    }

    fn safe_default(&self, faults: FaultSet) -> Command {
        Command {
            action: self.safe_action(),
            act_dim: self.act_dim as u8,
            source: ActionSource::FailSafeDefault,
            faults,
            decision: None,
            proposed: None,
        }
    }

    fn unusable_response(&self, faults: FaultSet) -> Command {
        if let Some(p) = self.policy() {
            return self.answer(p, faults);
        }
        match (self.cfg.unusable, &self.last_good) {
            (Unusable::ShieldOnLastGood, Some(obs)) => self.shield_response(obs, faults, None),
            _ => self.safe_default(faults),
        }
    }

    /// The bundle's answer to an untrusted frame: `π_h` on the last trusted frame (held, or
    /// carried forward) while the blind period lasts at most the answer's `frames`, else the
    /// safe default.
    // Not inlined (nor its answers): their buffers stay out of `step`'s frame.
    #[inline(never)]
    fn answer(&self, p: &FaultPolicy<'_>, faults: FaultSet) -> Command {
        let Some(last) = self.last_good.as_ref() else {
            return self.safe_default(faults);
        };
        if self.blind > u32::from(p.answer.frames()) {
            return self.safe_default(faults);
        }
        match (p.answer, &self.memory) {
            (Answer::SafeDefault | Answer::Predict { .. }, _) => self.safe_default(faults),
            (Answer::ExtrapolateShield { .. }, Memory::Before(before, gap)) => {
                // Per component: last + blind · (last − before) / gap, clamped into the range.
                let mut x = *last;
                let ahead = self.blind as f32 / (*gap).max(1) as f32;
                for (i, (v, b)) in x
                    .iter_mut()
                    .zip(before.iter())
                    .take(self.obs_dim)
                    .enumerate()
                {
                    *v = p.clamp(i, *v + ahead * (*v - *b));
                }
                self.shield_response(&x, faults, None)
            }
            (Answer::FilterSafeDefault { .. }, _) => self.filter_default(last, faults),
            (Answer::HoldMeanCommand { .. }, _) => self.mean_command(faults),
            _ => self.shield_response(last, faults, None),
        }
    }

    /// With the answer `Predict` and a last trusted frame: the prediction of this step's state,
    /// [`Memory::Estimate`], made before the frame is checked (the frame is checked against it):
    /// the last trusted frame (after a trusted step) or the previous estimate (while blind)
    /// moved one step on with the action executed last period. No estimate (`Memory::Empty`)
    /// when this step, if untrusted, would be past the answer's bound: the safe default needs
    /// none. The executed action is the actuator's report when it gives a usable one (a
    /// saturated actuator applies less than commanded), else the last command.
    #[inline(never)]
    fn predict_ahead(&mut self, applied: Option<&[f32]>) {
        let Some(p) = self.policy() else {
            return;
        };
        let (Answer::Predict { frames }, Some(last)) = (p.answer, self.last_good.as_ref()) else {
            return;
        };
        let (from, anchored) = match (&self.memory, self.blind) {
            (_, 0) => (last, None),
            (Memory::Estimate(e, at), b) if b < u32::from(frames) => (e, *at),
            _ => {
                self.memory = Memory::Empty;
                return;
            }
        };
        let commanded = self.last_command.unwrap_or_else(|| self.safe_action());
        let commanded = first_act(&commanded, self.act_dim);
        let action = applied
            .filter(|a| a.len() == self.act_dim && a.iter().all(|v| v.is_finite()))
            .unwrap_or(commanded);
        let mut next = [0.0f32; MAX_OBS];
        let n = self.obs_dim;
        let h = self.bundle.header();
        let bounds = (&h.act_low[..], &h.act_high[..]);
        p.predict(
            first(from, n),
            action,
            bounds,
            next.get_mut(..n).unwrap_or(&mut []),
        );
        self.memory = Memory::Estimate(next, anchored);
    }

    /// On an untrusted step with the answer `Predict`: whether there is an estimate to answer
    /// on (within the answer's bound), after re-anchoring it.
    ///
    /// Re-anchoring: a trusted frame ends the blind period, so the next one starts from it. An
    /// untrusted frame re-anchors only when its fault is `non-finite` and it is fresh (not stale,
    /// a timestamp not seen before): its finite components inside the range and within
    /// `blind · max_step` of the last trusted frame replace the prediction's. Every other
    /// untrusted frame carries nothing to trust: a repeat (stale, stuck) is old news, and a
    /// frame with one implausible component (noise, a jump) may have noise on the others.
    #[inline(never)]
    fn anchor_estimate(&mut self, input: &StepInput<'_>, kind: FaultKind) -> bool {
        let Some(p) = self.policy() else {
            return false;
        };
        let (Answer::Predict { frames }, Some(last)) = (p.answer, self.last_good.as_ref()) else {
            return false;
        };
        let Memory::Estimate(next, anchored) = &mut self.memory else {
            return false;
        };
        if self.blind == 0 || self.blind > u32::from(frames) {
            return false;
        }
        let frame = input.frame;
        let stamp = Some(frame.timestamp_us);
        let fresh = input.now_us.saturating_sub(frame.timestamp_us) <= self.cfg.stale_timeout_us
            && self.prev_timestamp != stamp
            && *anchored != stamp;
        if kind == FaultKind::NonFinite && fresh && frame.obs.len() == self.obs_dim {
            *anchored = stamp;
            let reach = self.blind as f32;
            for (i, ((e, x), l)) in next.iter_mut().zip(frame.obs).zip(last).enumerate() {
                let (low, high, step) = p.entry(i);
                if x.is_finite() && *x >= low && *x <= high && (*x - *l).abs() <= reach * step {
                    *e = *x;
                }
            }
        }
        true
    }

    /// The usual step (main controller, then the filter) on the estimate of [`Memory::Estimate`],
    /// the step's faults kept; the safe default without an estimate. A fail-safe answer either
    /// way: the proposal and the filter's action are both commanded as
    /// [`ActionSource::FailSafeShield`].
    #[inline(never)]
    fn predicted_step(&self, main: MainSource<'_>, faults: FaultSet) -> Command {
        let Memory::Estimate(est, _) = &self.memory else {
            return self.safe_default(faults);
        };
        let sources = (ActionSource::FailSafeShield, ActionSource::FailSafeShield);
        self.propose_and_filter(est, main, faults, sources)
    }

    /// The mean of the last two trusted steps' commands (the one there is, or the safe default
    /// when none).
    #[inline(never)]
    fn mean_command(&self, faults: FaultSet) -> Command {
        let action = match self.trusted_commands {
            [Some(a), Some(b)] => {
                let mut m = [0.0f32; MAX_ACT];
                for ((d, x), y) in m.iter_mut().zip(a.iter()).zip(b.iter()) {
                    *d = 0.5 * (*x + *y);
                }
                m
            }
            [Some(a), None] => a,
            _ => return self.safe_default(faults),
        };
        Command {
            action,
            act_dim: self.act_dim as u8,
            source: ActionSource::FailSafeShield,
            faults,
            decision: None,
            proposed: None,
        }
    }

    /// The filter on `obs` with the safe default as the proposal (the safe default itself when
    /// the filter fails).
    #[inline(never)]
    fn filter_default(&self, obs: &[f32; MAX_OBS], faults: FaultSet) -> Command {
        let safe = self.safe_action();
        let prop = safe.get(..self.act_dim).unwrap_or(&[]);
        let sources = (ActionSource::FailSafeDefault, ActionSource::FailSafeShield);
        self.filtered(first(obs, self.obs_dim), prop, faults, sources, None)
    }

    /// `Bundle::filter` (Eval) on `obs` and `prop`: the decision's action with source
    /// `sources.0` when the filter passed the proposal, `sources.1` when it intervened; the safe
    /// default when it fails.
    fn filtered(
        &self,
        obs: &[f32],
        prop: &[f32],
        mut faults: FaultSet,
        sources: (ActionSource, ActionSource),
        proposed: Option<[f32; MAX_ACT]>,
    ) -> Command {
        match self.bundle.filter(obs, prop, Mode::Eval) {
            Ok(decision) => Command {
                action: decision.action,
                act_dim: self.act_dim as u8,
                source: if decision.intervened {
                    sources.1
                } else {
                    sources.0
                },
                faults,
                decision: Some(decision),
                proposed,
            },
            Err(_) => {
                faults.insert(FaultKind::FilterFailed);
                self.safe_default(faults)
            }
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
        faults: FaultSet,
    ) -> Command {
        let sources = (ActionSource::Main, ActionSource::Filtered);
        self.propose_and_filter(obs_buf, main, faults, sources)
    }

    /// The main controller's proposal on `obs_buf`, then the filter (or the proposal itself with
    /// the shield off). `π_h` instead when the proposal is bad, or when `faults` holds an
    /// actuator mismatch (a saturated actuator: the proposal would not be what acts).
    fn propose_and_filter(
        &self,
        obs_buf: &[f32; MAX_OBS],
        main: MainSource<'_>,
        mut faults: FaultSet,
        sources: (ActionSource, ActionSource),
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
        if faults.contains(FaultKind::BadMainAction) || faults.contains(FaultKind::ActuatorMismatch)
        {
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
        self.filtered(obs, prop, faults, sources, Some(proposed))
    }
}

/// The first `n` values of a fixed-size observation buffer.
fn first(o: &[f32; MAX_OBS], n: usize) -> &[f32] {
    o.get(..n).unwrap_or(&[])
}

/// The first `n` values of a fixed-size action buffer.
fn first_act(a: &[f32; MAX_ACT], n: usize) -> &[f32] {
    a.get(..n).unwrap_or(&[])
}
