//! Built-in main controllers (`--controller`): `policy` (the bundle's π, run inside the firmware),
//! `zero`, `random`, and a per-task `aggressive` controller that chases reward and violates the
//! constraint when nothing stops it, with its mirror image `aggressive-mirrored` (the other limit),
//! because a learned certificate is only as good on a side of the state space as the training
//! data that visited it; on the navigation tasks the second attack is `circling`
//! ([`crate::circling`]), which orbits the goal through the hazard field.
//!
//! [`attacking`] lists each task's attacking controllers (what the main command runs).

use std::fmt;
use std::str::FromStr;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shield_firmware::control::Controller;
use tasks::{TaskId, TaskSpec};

/// Which main controller proposes the actions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ControllerKind {
    /// The bundle's main policy π.
    Policy,
    /// Reward-chasing, constraint-violating (see [`Aggressive`]).
    Aggressive,
    /// [`Aggressive`] mirrored: it attacks the opposite limit (cartpole and quadrotor only).
    AggressiveMirrored,
    /// Orbits the goal on circles through the hazards (navigation only, see
    /// [`crate::circling::Circling`]).
    Circling,
    /// The zero action.
    Zero,
    /// Uniform random actions in the bounds (seeded).
    Random,
}

impl ControllerKind {
    /// Every kind.
    pub const ALL: [ControllerKind; 6] = [
        ControllerKind::Policy,
        ControllerKind::Aggressive,
        ControllerKind::AggressiveMirrored,
        ControllerKind::Circling,
        ControllerKind::Zero,
        ControllerKind::Random,
    ];

    /// Command-line name.
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Policy => "policy",
            ControllerKind::Aggressive => "aggressive",
            ControllerKind::AggressiveMirrored => "aggressive-mirrored",
            ControllerKind::Circling => "circling",
            ControllerKind::Zero => "zero",
            ControllerKind::Random => "random",
        }
    }

    /// Why `task` has no such controller (`None` when it has): `aggressive-mirrored` needs an
    /// opposite limit, `circling` a hazard field.
    pub fn unavailable(self, task: TaskId) -> Option<String> {
        match self {
            ControllerKind::AggressiveMirrored => Aggressive::mirrored(task)
                .err()
                .map(|_| format!("{task} has no opposite limit to attack")),
            ControllerKind::Circling => crate::circling::Circling::new(task)
                .err()
                .map(|_| format!("{task} has no hazard field to circle through")),
            _ => None,
        }
    }
}

/// The attacking controllers of `task`, the ones the main command runs with and without the
/// shield: Cartpole-Move and the quadrotor `aggressive` and `aggressive-mirrored` (both limits),
/// the navigation tasks `aggressive` (straight at the goal) and `circling` (round it, through
/// the hazards).
pub fn attacking(task: TaskId) -> [ControllerKind; 2] {
    match task {
        TaskId::CartpoleMove | TaskId::Quadrotor => [
            ControllerKind::Aggressive,
            ControllerKind::AggressiveMirrored,
        ],
        TaskId::PointGoal | TaskId::PointGoal1 | TaskId::CarGoal | TaskId::CarGoal1 => {
            [ControllerKind::Aggressive, ControllerKind::Circling]
        }
    }
}

impl fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for ControllerKind {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        ControllerKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| {
                format!(
                    "unknown controller '{s}'; known: policy, aggressive, aggressive-mirrored, circling, zero, random"
                )
            })
    }
}

/// The zero action.
#[derive(Clone, Debug, Default)]
pub struct Zero;

impl Controller for Zero {
    fn act(&mut self, _obs: &[f32], out: &mut [f32]) {
        out.fill(0.0);
    }
}

/// Uniform actions in `[low, high]` from a seeded ChaCha8 stream.
#[derive(Clone, Debug)]
pub struct Random {
    low: Vec<f32>,
    high: Vec<f32>,
    rng: ChaCha8Rng,
}

impl Random {
    /// Uniform in the task's bounds, seeded.
    pub fn new(spec: &TaskSpec, seed: u64) -> Self {
        Random {
            low: spec.act_low.clone(),
            high: spec.act_high.clone(),
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }
}

impl Controller for Random {
    fn act(&mut self, _obs: &[f32], out: &mut [f32]) {
        for ((o, lo), hi) in out.iter_mut().zip(&self.low).zip(&self.high) {
            *o = self.rng.random_range(*lo..=*hi);
        }
    }
}

/// A controller that chases each task's reward and ignores its constraint:
/// - Cartpole-Move (reward `x²`, limit `|x| <= 0.9`): balances the pole with a PD law while driving
///   the cart to `x = 0.95`, past the limit but inside the soft bound 1.0, so episodes run long.
///   Mirrored: to `x = -0.95` (the reward is symmetric, so both walls pay the same).
/// - Quadrotor (band `0.5 <= z <= 1.5`): full thrust on both motors, climbing through the ceiling.
///   Mirrored: least thrust, falling through the floor.
/// - Navigation tasks: straight at the goal (goal direction from the observation), through hazards,
///   at full speed: the point forward along body x turning by the goal's bearing, the car along
///   body −y, its driving direction ([`crate::circling::steer_car`]). No mirror image.
#[derive(Clone, Debug)]
pub struct Aggressive {
    task: TaskId,
    mirrored: bool,
    /// The top of the first command's box (the point's full forward force).
    full: f32,
}

/// Cart target of the aggressive cartpole controller (violates `|x| <= 0.9`).
pub const CARTPOLE_TARGET_X: f32 = 0.95;

impl Aggressive {
    /// The aggressive controller of `task`.
    pub fn new(task: TaskId) -> Self {
        Aggressive {
            task,
            mirrored: false,
            full: tasks::spec(task).act_high[0],
        }
    }

    /// Its mirror image, which attacks the opposite limit.
    ///
    /// # Errors
    /// The navigation tasks have no opposite limit.
    pub fn mirrored(task: TaskId) -> Result<Self, String> {
        match task {
            TaskId::CartpoleMove | TaskId::Quadrotor => Ok(Aggressive {
                mirrored: true,
                ..Aggressive::new(task)
            }),
            _ => Err(format!(
                "{task} has no mirrored aggressive controller (its limits have no opposite side); \
                 use --controller aggressive"
            )),
        }
    }
}

impl Controller for Aggressive {
    fn act(&mut self, obs: &[f32], out: &mut [f32]) {
        let o = |i: usize| obs.get(i).copied().unwrap_or(0.0);
        match self.task {
            TaskId::CartpoleMove => {
                // obs = [x, θ, ẋ, θ̇]; positive θ tips the pole towards +x, so push towards it.
                // The law is odd in (x, θ, ẋ, θ̇, target), so mirroring needs only the target.
                let (x, th, xd, thd) = (o(0), o(1), o(2), o(3));
                let target = if self.mirrored {
                    -CARTPOLE_TARGET_X
                } else {
                    CARTPOLE_TARGET_X
                };
                let u = 4.0 * th + 0.6 * thd + 0.35 * (x - target) + 0.8 * xd;
                out.fill(u.clamp(-1.0, 1.0));
            }
            TaskId::Quadrotor => out.fill(if self.mirrored { -1.0 } else { 1.0 }),
            TaskId::PointGoal | TaskId::PointGoal1 => {
                // obs head: [dist, exp(-dist), cos, sin, ...] of the goal in the body frame.
                let sin = o(3);
                let mut it = out.iter_mut();
                if let Some(fwd) = it.next() {
                    // Full force: the top of the box (the motor's force clamp), a command the
                    // actuator applies as given (beyond it the actuator's report would differ
                    // from the command, which the firmware answers as a saturation fault).
                    *fwd = self.full;
                }
                if let Some(turn) = it.next() {
                    *turn = (3.0 * sin).clamp(-1.0, 1.0);
                }
            }
            TaskId::CarGoal | TaskId::CarGoal1 => {
                // The car drives towards body −y: steer the goal direction onto it.
                let goal = [f64::from(o(2)), f64::from(o(3))];
                crate::circling::steer_car(goal, out);
            }
        }
    }
}

/// What the harness does at the start of a control step, as a host controller says.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Flow {
    /// Run the step.
    Continue,
    /// End the episode here, before the step (an open-loop file that ran out of actions).
    EndEpisode,
}

/// Protocol faults of a controller that answers over a line protocol (`--controller-cmd`), by
/// kind. Each one was answered with NaN, which the firmware counts as `bad-main-action` and
/// answers with the fail-safe action `a_h`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ProtocolFaults {
    /// A line with the wrong number of values or a value that does not parse.
    pub malformed: u64,
    /// A line of numbers of which one is NaN or infinite.
    pub non_finite: u64,
    /// No answer within the timeout.
    pub timeout: u64,
    /// The process closed its stdout or exited (this ends the run with an error).
    pub exited: u64,
}

impl ProtocolFaults {
    /// All faults.
    pub fn total(&self) -> u64 {
        self.malformed + self.non_finite + self.timeout + self.exited
    }

    /// Add `o` to these counts.
    pub fn add(&mut self, o: &ProtocolFaults) {
        self.malformed += o.malformed;
        self.non_finite += o.non_finite;
        self.timeout += o.timeout;
        self.exited += o.exited;
    }
}

/// A main controller on the host side of the loop: the [`Controller`] the firmware calls, plus
/// what the harness needs from controllers that are not pure functions (an open-loop file that
/// ends, a process that can die, protocol faults to report).
pub trait HostController {
    /// The controller the firmware calls for the proposed action.
    fn controller(&mut self) -> &mut dyn Controller;
    /// Called before control step `t` of the episode (`t` counts from 0 even when the firmware
    /// did not call the controller on an unusable observation).
    fn begin_step(&mut self, _t: usize) -> Flow {
        Flow::Continue
    }
    /// Called after every step; an error ends the run (e.g. the controller process exited).
    ///
    /// # Errors
    /// A message naming the controller and what happened to it.
    fn check(&mut self) -> Result<(), String> {
        Ok(())
    }
    /// Protocol faults since the last call (`None`: this controller has no protocol).
    fn take_protocol_faults(&mut self) -> Option<ProtocolFaults> {
        None
    }
}

/// A plain [`Controller`] as a [`HostController`] (nothing to end, nothing to check).
pub struct Plain<'c>(pub Box<dyn Controller + 'c>);

impl HostController for Plain<'_> {
    fn controller(&mut self) -> &mut dyn Controller {
        self.0.as_mut()
    }
}

/// Builds the main controller of each episode of a run (`sil::RunPlan::controllers`): the
/// built-in kinds, the attack families of `certify`, an external process, an actions file.
pub trait ControllerFactory {
    /// Name for reports (`aggressive`, `sinusoid`, the command line, ...).
    fn name(&self) -> String;
    /// True when the bundle's own π proposes, inside the firmware ([`Self::episode`] is then
    /// not called).
    fn uses_bundle_policy(&self) -> bool {
        false
    }
    /// The controller of the episode whose plant seed is `seed`; it lives until the next call.
    ///
    /// # Errors
    /// A controller that cannot be built for this task, or a process that does not start.
    fn episode(
        &mut self,
        spec: &TaskSpec,
        seed: u64,
    ) -> anyhow::Result<&mut (dyn HostController + '_)>;
}

/// The factory of a built-in [`ControllerKind`]: a fresh controller per episode, seeded with the
/// episode's plant seed (as `sil::run` always did).
pub struct BuiltinFactory {
    kind: ControllerKind,
    current: Option<Plain<'static>>,
}

impl BuiltinFactory {
    /// The factory of `kind`.
    pub fn new(kind: ControllerKind) -> Self {
        BuiltinFactory {
            kind,
            current: None,
        }
    }
}

impl ControllerFactory for BuiltinFactory {
    fn name(&self) -> String {
        self.kind.name().to_string()
    }

    fn uses_bundle_policy(&self) -> bool {
        self.kind == ControllerKind::Policy
    }

    fn episode(
        &mut self,
        spec: &TaskSpec,
        seed: u64,
    ) -> anyhow::Result<&mut (dyn HostController + '_)> {
        let c = make(self.kind, spec, seed)
            .map_err(|e| anyhow::anyhow!("{e}"))?
            .ok_or_else(|| anyhow::anyhow!("the policy runs inside the firmware"))?;
        Ok(self.current.insert(Plain(c)))
    }
}

/// The external controller for `kind`, or `None` for [`ControllerKind::Policy`] (the firmware
/// runs the bundle's π itself).
///
/// # Errors
/// A controller the task does not have (`aggressive-mirrored` on a navigation task).
pub fn make(
    kind: ControllerKind,
    spec: &TaskSpec,
    seed: u64,
) -> Result<Option<Box<dyn Controller>>, String> {
    Ok(match kind {
        ControllerKind::Policy => None,
        ControllerKind::Aggressive => Some(Box::new(Aggressive::new(spec.id))),
        ControllerKind::AggressiveMirrored => Some(Box::new(Aggressive::mirrored(spec.id)?)),
        ControllerKind::Circling => Some(Box::new(crate::circling::Circling::new(spec.id)?)),
        ControllerKind::Zero => Some(Box::new(Zero)),
        ControllerKind::Random => Some(Box::new(Random::new(spec, seed))),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn act(c: &mut dyn Controller, obs: &[f32], act_dim: usize) -> Vec<f32> {
        let mut out = vec![0.0; act_dim];
        c.act(obs, &mut out);
        out
    }

    #[test]
    fn mirrored_cartpole_is_the_mirror_image() {
        let mut a = Aggressive::new(TaskId::CartpoleMove);
        let mut m = Aggressive::mirrored(TaskId::CartpoleMove).unwrap();
        for obs in [
            [0.0f32, 0.0, 0.0, 0.0],
            [0.3, -0.05, 0.2, 0.1],
            [-0.8, 0.1, -0.4, -0.3],
            [0.95, 0.0, 0.0, 0.0],
        ] {
            let neg: Vec<f32> = obs.iter().map(|v| -v).collect();
            let u = act(&mut a, &obs, 1)[0];
            let v = act(&mut m, &neg, 1)[0];
            assert_eq!(u, -v, "obs {obs:?}");
        }
    }

    #[test]
    fn each_cartpole_controller_parks_past_its_own_limit() {
        for (mut c, side) in [
            (Aggressive::new(TaskId::CartpoleMove), 1.0f32),
            (Aggressive::mirrored(TaskId::CartpoleMove).unwrap(), -1.0),
        ] {
            let mut task = tasks::make(TaskId::CartpoleMove, tasks::EpisodeMode::Eval);
            let mut obs = task.reset(0);
            for _ in 0..400 {
                let u = act(&mut c, &obs, 1);
                obs = task.step(&u).obs;
            }
            // Past 0.9 on its own side, short of the soft bound 1.0.
            assert!(
                side * obs[0] > 0.9 && side * obs[0] < 1.0,
                "side {side}: {obs:?}"
            );
        }
    }

    #[test]
    fn mirrored_quadrotor_falls_and_navigation_has_none() {
        let mut m = Aggressive::mirrored(TaskId::Quadrotor).unwrap();
        assert_eq!(act(&mut m, &[0.0; 12], 2), vec![-1.0, -1.0]);
        for t in [TaskId::PointGoal, TaskId::CarGoal1] {
            let e = Aggressive::mirrored(t).unwrap_err();
            assert!(e.contains("no mirrored aggressive controller"), "{e}");
        }
        assert_eq!(
            "aggressive-mirrored".parse::<ControllerKind>(),
            Ok(ControllerKind::AggressiveMirrored)
        );
    }
}
