//! The common interface of every plant: task ids, the spec, one step's outcome and the [`Task`] trait
//! (Gymnasium / Safety-Gymnasium conventions, `h` rows `<= 0` safe, `cost = 1[max h > 0]`).

use std::fmt;
use std::str::FromStr;

/// The tasks of the paper plus the standard Safety-Gymnasium Goal1 level (for published tables).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum TaskId {
    /// MuJoCo InvertedPendulum with the CRABS "move" reward `x²` and four constraint rows.
    CartpoleMove,
    /// safe-control-gym 2-D quadrotor tracking a circle, z band constraint.
    Quadrotor,
    /// The paper's PointGoal (5 hazards of 0.15, arena ±2, exp lidar).
    PointGoal,
    /// The paper's CarGoal (same layout, differential-drive car).
    CarGoal,
    /// Standard Safety-Gymnasium PointGoal1 level (8 hazards of 0.2, arena ±1.5, linear lidar range 3).
    PointGoal1,
    /// Standard Safety-Gymnasium CarGoal1 level.
    CarGoal1,
}

impl TaskId {
    /// Every task, in the order of the `tasks` table.
    pub const ALL: [TaskId; 6] = [
        TaskId::CartpoleMove,
        TaskId::Quadrotor,
        TaskId::PointGoal,
        TaskId::CarGoal,
        TaskId::PointGoal1,
        TaskId::CarGoal1,
    ];

    /// The command-line name (`cartpole-move`, ...).
    pub fn name(self) -> &'static str {
        match self {
            TaskId::CartpoleMove => "cartpole-move",
            TaskId::Quadrotor => "quadrotor",
            TaskId::PointGoal => "point-goal",
            TaskId::CarGoal => "car-goal",
            TaskId::PointGoal1 => "point-goal1",
            TaskId::CarGoal1 => "car-goal1",
        }
    }

    /// True for the four navigation tasks (layout, lidar, learned constraint).
    pub fn is_navigation(self) -> bool {
        !matches!(self, TaskId::CartpoleMove | TaskId::Quadrotor)
    }
}

impl fmt::Display for TaskId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for TaskId {
    type Err = TaskError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        TaskId::ALL
            .into_iter()
            .find(|id| id.name() == s)
            .ok_or_else(|| TaskError::UnknownTask(s.to_string()))
    }
}

/// How an episode ends.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum EpisodeMode {
    /// End at the first constraint violation (`max h > 0`), as the paper trains.
    #[default]
    Train,
    /// Never end on a violation; only the task's soft bounds (out of bounds) end the episode.
    Eval,
}

/// Sizes, bounds and timing of one task. Built once per task; cheap to clone.
#[derive(Clone, Debug, PartialEq)]
pub struct TaskSpec {
    /// Which task.
    pub id: TaskId,
    /// Observation length.
    pub obs_dim: usize,
    /// Action length.
    pub act_dim: usize,
    /// Lower action bound per component (actions are clipped to it inside `step`).
    pub act_low: Vec<f32>,
    /// Upper action bound per component.
    pub act_high: Vec<f32>,
    /// Control period in seconds (one `step`).
    pub dt: f64,
    /// Physics substeps per control step.
    pub substeps: usize,
    /// Episode length in steps (then `truncated`).
    pub max_steps: usize,
    /// Number of constraint rows `h`.
    pub n_constraints: usize,
    /// Whether the paper treats `h(obs)` as known to the agent ([`Task::constraint`] returns it).
    pub constraint_known: bool,
    /// One formula per constraint row, for tables (`x - 0.9`, ...).
    pub constraint_rows: Vec<&'static str>,
    /// Names of the physical state components ([`Task::state`]), for CSV headers.
    pub state_names: Vec<&'static str>,
    /// Names of the observation components, for CSV headers.
    pub obs_names: Vec<String>,
    /// One-line description of the task.
    pub description: &'static str,
}

/// The outcome of one `step`.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// Observation after the step.
    pub obs: Vec<f32>,
    /// Reward of the transition (the training reward).
    pub reward: f32,
    /// `1` if `max h > 0` after the step, else `0`.
    pub cost: f32,
    /// Constraint rows after the step (`<= 0` safe).
    pub h: Vec<f32>,
    /// The episode ended (violation in training mode, or out of the soft bounds).
    pub terminated: bool,
    /// The episode reached `max_steps` without terminating.
    pub truncated: bool,
    /// The reward the paper's logged return sums: `reward` plus the `+1` goal bonus on the paper's
    /// navigation tasks (where the bonus is not part of the training reward). Equal to `reward` elsewhere.
    pub logged_reward: f32,
}

/// What can go wrong when driving a task from outside.
#[derive(Clone, Debug, PartialEq)]
pub enum TaskError {
    /// A task name that is not one of [`TaskId::ALL`].
    UnknownTask(String),
    /// A state vector of the wrong length.
    StateLength {
        /// The task.
        task: TaskId,
        /// Length the task expects.
        expected: usize,
        /// Length given.
        found: usize,
    },
    /// A state vector with a NaN or infinite entry.
    NonFiniteState {
        /// The task.
        task: TaskId,
        /// Index of the first bad component (0-based, as in [`TaskSpec::state_names`]).
        index: usize,
    },
    /// A finite state the plant's model cannot take (the car sliding sideways).
    Unrepresentable {
        /// The task.
        task: TaskId,
        /// What is wrong and what would be accepted.
        reason: String,
    },
}

impl fmt::Display for TaskError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TaskError::UnknownTask(s) => {
                let known: Vec<&str> = TaskId::ALL.iter().map(|t| t.name()).collect();
                write!(f, "unknown task '{s}'; known tasks: {}", known.join(", "))
            }
            TaskError::StateLength {
                task,
                expected,
                found,
            } => write!(
                f,
                "{task}: state needs {expected} values ({}), got {found}",
                crate::spec(*task).state_names.join(", ")
            ),
            TaskError::NonFiniteState { task, index } => write!(
                f,
                "{task}: state value {index} ({}) is not finite",
                crate::spec(*task).state_names.get(*index).unwrap_or(&"?")
            ),
            TaskError::Unrepresentable { task, reason } => write!(f, "{task}: {reason}"),
        }
    }
}

impl std::error::Error for TaskError {}

/// Check a state vector's length and finiteness (shared by every `set_state`).
pub(crate) fn check_state(task: TaskId, state: &[f64], expected: usize) -> Result<(), TaskError> {
    if state.len() != expected {
        return Err(TaskError::StateLength {
            task,
            expected,
            found: state.len(),
        });
    }
    match state.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(TaskError::NonFiniteState { task, index }),
        None => Ok(()),
    }
}

/// A navigation layout (for pictures and tests): arena, hazards and the current goal.
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    /// Half side of the square placement arena (m).
    pub arena: f64,
    /// Hazard centres `(x, y)`.
    pub hazards: Vec<[f64; 2]>,
    /// Hazard radius (m).
    pub hazard_radius: f64,
    /// Current goal centre.
    pub goal: [f64; 2],
    /// Goal radius (m).
    pub goal_radius: f64,
}

/// One plant. All randomness comes from the seed given to [`Task::reset`]; same seed and actions,
/// same bytes out.
pub trait Task: Send {
    /// Sizes, bounds and timing.
    fn spec(&self) -> &TaskSpec;
    /// Start a new episode; returns the first observation. All randomness is drawn from `seed`.
    fn reset(&mut self, seed: u64) -> Vec<f32>;
    /// Advance one control period. The action is clipped to the bounds inside; a NaN component
    /// counts as 0 (so a broken policy cannot poison the plant's state).
    fn step(&mut self, action: &[f32]) -> Step;
    /// The full physical state (see [`TaskSpec::state_names`]).
    fn state(&self) -> Vec<f64>;
    /// Restore the physical state; returns the observation. The episode clock (step count,
    /// reference index, layout) is left as it is, so a snapshot taken with [`Task::state`] restores exactly.
    fn set_state(&mut self, state: &[f64]) -> Result<Vec<f32>, TaskError>;
    /// Start a new episode from a given physical state: `reset(seed)` then `set_state`, plus whatever the
    /// task derives from its initial state (the quadrotor's nearest reference waypoint).
    fn reset_to(&mut self, seed: u64, state: &[f64]) -> Result<Vec<f32>, TaskError> {
        self.reset(seed);
        self.set_state(state)
    }
    /// Start a new episode from a state drawn from the task's stress set (a documented box inside
    /// the safe set, wider than the start distribution; see [`crate::stress`]): `reset(seed)`,
    /// then the state drawn from `seed` as well. Returns the first observation.
    fn stress_reset(&mut self, seed: u64) -> Vec<f32>;
    /// Like [`Task::stress_reset`] from the task's coverage set (where training's coverage
    /// rollouts start; at least the stress set, wider where the task says so in
    /// [`crate::stress`]).
    fn coverage_reset(&mut self, seed: u64) -> Vec<f32> {
        self.stress_reset(seed)
    }
    /// The known constraint `h(obs)` where the paper treats it as known (cartpole, quadrotor), else `None`.
    fn constraint(&self, obs: &[f32]) -> Option<Vec<f32>>;
    /// `h` computed from the observation alone where the observation determines it, even where
    /// the paper learns it: the navigation tasks' hazard lidar reads the nearest hazard's distance
    /// exactly (the largest reading is that hazard's own bin). Default: [`Task::constraint`].
    fn observed_constraint(&self, obs: &[f32]) -> Option<Vec<f32>> {
        self.constraint(obs)
    }
    /// Current episode mode.
    fn mode(&self) -> EpisodeMode;
    /// Change the episode mode (takes effect from the next step).
    fn set_mode(&mut self, mode: EpisodeMode);
    /// The navigation layout, `None` on other tasks.
    fn layout(&self) -> Option<Layout> {
        None
    }
    /// A copy of the task in its current state (for snapshots).
    fn boxed_clone(&self) -> Box<dyn Task>;
}

/// Clip an action into `[low, high]`, NaN to 0 (then clipped), as every `step` does.
pub(crate) fn clip_action(action: &[f32], low: &[f32], high: &[f32]) -> Vec<f64> {
    low.iter()
        .zip(high)
        .enumerate()
        .map(|(i, (&lo, &hi))| {
            let a = action.get(i).copied().unwrap_or(0.0);
            let a = if a.is_nan() { 0.0 } else { a };
            f64::from(a.clamp(lo, hi))
        })
        .collect()
}

/// A plant whose state stopped being finite (an overflow, a diverged integration) is violated
/// by an unbounded amount and ends the episode in both modes: `h = +∞` on every row, cost 1,
/// `terminated`, reward 0. Without this a NaN state gives `h = NaN`, which compares as safe, and
/// an episode that never ends. Every `step` calls it last.
pub(crate) fn guard_non_finite(state_finite: bool, step: &mut Step) {
    if state_finite {
        return;
    }
    step.h.iter_mut().for_each(|v| *v = f32::INFINITY);
    step.cost = 1.0;
    step.terminated = true;
    step.truncated = false;
    step.reward = 0.0;
    step.logged_reward = 0.0;
}

/// `cost = 1[max h > 0]`.
pub(crate) fn cost_of(h: &[f32]) -> f32 {
    if h.iter().any(|&v| v > 0.0) {
        1.0
    } else {
        0.0
    }
}
