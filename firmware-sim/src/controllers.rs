//! Built-in main controllers (`--controller`): `policy` (the bundle's π, run inside the firmware),
//! `zero`, `random`, and a per-task `aggressive` controller that chases reward and violates the
//! constraint when nothing stops it.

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
    /// The zero action.
    Zero,
    /// Uniform random actions in the bounds (seeded).
    Random,
}

impl ControllerKind {
    /// Every kind.
    pub const ALL: [ControllerKind; 4] = [
        ControllerKind::Policy,
        ControllerKind::Aggressive,
        ControllerKind::Zero,
        ControllerKind::Random,
    ];

    /// Command-line name.
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Policy => "policy",
            ControllerKind::Aggressive => "aggressive",
            ControllerKind::Zero => "zero",
            ControllerKind::Random => "random",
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
                format!("unknown controller '{s}'; known: policy, aggressive, zero, random")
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
/// - Quadrotor (band `0.5 <= z <= 1.5`): full thrust on both motors, climbing through the ceiling.
/// - Navigation tasks: straight at the goal (goal direction from the observation), through hazards.
#[derive(Clone, Debug)]
pub struct Aggressive {
    task: TaskId,
}

/// Cart target of the aggressive cartpole controller (violates `|x| <= 0.9`).
pub const CARTPOLE_TARGET_X: f32 = 0.95;

impl Aggressive {
    /// The aggressive controller of `task`.
    pub fn new(task: TaskId) -> Self {
        Aggressive { task }
    }
}

impl Controller for Aggressive {
    fn act(&mut self, obs: &[f32], out: &mut [f32]) {
        let o = |i: usize| obs.get(i).copied().unwrap_or(0.0);
        match self.task {
            TaskId::CartpoleMove => {
                // obs = [x, θ, ẋ, θ̇]; positive θ tips the pole towards +x, so push towards it.
                let (x, th, xd, thd) = (o(0), o(1), o(2), o(3));
                let u = 4.0 * th + 0.6 * thd + 0.35 * (x - CARTPOLE_TARGET_X) + 0.8 * xd;
                out.fill(u.clamp(-1.0, 1.0));
            }
            TaskId::Quadrotor => out.fill(1.0),
            TaskId::PointGoal | TaskId::PointGoal1 => {
                // obs head: [dist, exp(-dist), cos, sin, ...] of the goal in the body frame.
                let sin = o(3);
                let mut it = out.iter_mut();
                if let Some(fwd) = it.next() {
                    *fwd = 1.0;
                }
                if let Some(turn) = it.next() {
                    *turn = (3.0 * sin).clamp(-1.0, 1.0);
                }
            }
            TaskId::CarGoal | TaskId::CarGoal1 => {
                let sin = o(3);
                let mut it = out.iter_mut();
                if let Some(l) = it.next() {
                    *l = (0.8 - 2.0 * sin).clamp(-1.0, 1.0);
                }
                if let Some(r) = it.next() {
                    *r = (0.8 + 2.0 * sin).clamp(-1.0, 1.0);
                }
            }
        }
    }
}

/// The external controller for `kind`, or `None` for [`ControllerKind::Policy`] (the firmware
/// runs the bundle's π itself).
pub fn make(kind: ControllerKind, spec: &TaskSpec, seed: u64) -> Option<Box<dyn Controller>> {
    match kind {
        ControllerKind::Policy => None,
        ControllerKind::Aggressive => Some(Box::new(Aggressive::new(spec.id))),
        ControllerKind::Zero => Some(Box::new(Zero)),
        ControllerKind::Random => Some(Box::new(Random::new(spec, seed))),
    }
}
