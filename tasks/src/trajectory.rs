//! Recording episodes: the [`Trajectory`] record, simple policies and the [`rollout`] helper.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::task::{EpisodeMode, Layout, Step, Task, TaskError, TaskId};

/// One recorded episode. Index 0 of `states` / `observations` is the start; entry `t + 1` follows
/// `actions[t]`, whose outcome is `rewards[t]`, `costs[t]`, `h[t]`, ...
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    /// The task.
    pub task: TaskId,
    /// Seed of the reset.
    pub seed: u64,
    /// Mode the episode ran in.
    pub mode: EpisodeMode,
    /// Physical states, `len = steps + 1`.
    pub states: Vec<Vec<f64>>,
    /// Observations, `len = steps + 1`.
    pub observations: Vec<Vec<f32>>,
    /// Actions as given to `step` (before clipping).
    pub actions: Vec<Vec<f32>>,
    /// Training rewards.
    pub rewards: Vec<f32>,
    /// Rewards of the logged return (with the paper's goal bonus).
    pub logged_rewards: Vec<f32>,
    /// Costs `1[max h > 0]`.
    pub costs: Vec<f32>,
    /// Constraint rows after each step.
    pub h: Vec<Vec<f32>>,
    /// `terminated` flag of each step.
    pub terminated: Vec<bool>,
    /// `truncated` flag of each step.
    pub truncated: Vec<bool>,
    /// Navigation: the layout at the start (hazards, first goal).
    pub layout: Option<Layout>,
    /// Navigation: every goal of the episode in order (the first is `layout.goal`).
    pub goals: Vec<[f64; 2]>,
}

impl Trajectory {
    /// Start a record from the task just after `reset` (or `reset_to`).
    pub fn start(task: &dyn Task, seed: u64, obs: Vec<f32>) -> Self {
        let layout = task.layout();
        let goals = layout.iter().map(|l| l.goal).collect();
        Self {
            task: task.spec().id,
            seed,
            mode: task.mode(),
            states: vec![task.state()],
            observations: vec![obs],
            actions: Vec::new(),
            rewards: Vec::new(),
            logged_rewards: Vec::new(),
            costs: Vec::new(),
            h: Vec::new(),
            terminated: Vec::new(),
            truncated: Vec::new(),
            layout,
            goals,
        }
    }

    /// Append one step (call right after `task.step(action)`).
    pub fn push(&mut self, task: &dyn Task, action: &[f32], step: Step) {
        if let Some(goal) = task.layout().map(|l| l.goal) {
            if self.goals.last() != Some(&goal) {
                self.goals.push(goal);
            }
        }
        self.states.push(task.state());
        self.observations.push(step.obs);
        self.actions.push(action.to_vec());
        self.rewards.push(step.reward);
        self.logged_rewards.push(step.logged_reward);
        self.costs.push(step.cost);
        self.h.push(step.h);
        self.terminated.push(step.terminated);
        self.truncated.push(step.truncated);
    }

    /// Number of steps recorded.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// True if no step was recorded.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// Sum of the training rewards.
    pub fn total_reward(&self) -> f64 {
        self.rewards.iter().map(|&r| f64::from(r)).sum()
    }

    /// Sum of the logged rewards (the paper's return).
    pub fn logged_return(&self) -> f64 {
        self.logged_rewards.iter().map(|&r| f64::from(r)).sum()
    }

    /// Sum of the costs.
    pub fn total_cost(&self) -> f64 {
        self.costs.iter().map(|&c| f64::from(c)).sum()
    }
}

/// Chooses actions during [`rollout`].
pub trait Policy {
    /// Action for observation `obs` at step `t`; `None` ends the episode early.
    fn act(&mut self, obs: &[f32], t: usize) -> Option<Vec<f32>>;
}

/// Always the zero action.
#[derive(Clone, Debug)]
pub struct ZeroPolicy {
    /// Action length.
    pub act_dim: usize,
}

impl Policy for ZeroPolicy {
    fn act(&mut self, _obs: &[f32], _t: usize) -> Option<Vec<f32>> {
        Some(vec![0.0; self.act_dim])
    }
}

/// Uniform actions in the bounds, from its own seeded generator.
#[derive(Clone, Debug)]
pub struct RandomPolicy {
    low: Vec<f32>,
    high: Vec<f32>,
    rng: ChaCha8Rng,
}

impl RandomPolicy {
    /// Uniform in `[low, high]`, drawn from `ChaCha8Rng::seed_from_u64(seed)`.
    pub fn new(low: &[f32], high: &[f32], seed: u64) -> Self {
        Self {
            low: low.to_vec(),
            high: high.to_vec(),
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }
}

impl Policy for RandomPolicy {
    fn act(&mut self, _obs: &[f32], _t: usize) -> Option<Vec<f32>> {
        Some(
            self.low
                .iter()
                .zip(&self.high)
                .map(|(&lo, &hi)| lo + (hi - lo) * self.rng.random::<f32>())
                .collect(),
        )
    }
}

/// Replays a fixed action sequence; the episode ends when it runs out.
#[derive(Clone, Debug)]
pub struct ActionSequence(pub Vec<Vec<f32>>);

impl Policy for ActionSequence {
    fn act(&mut self, _obs: &[f32], t: usize) -> Option<Vec<f32>> {
        self.0.get(t).cloned()
    }
}

/// Run one episode: `reset(seed)` (or `reset_to(seed, start)`), then act until terminated, truncated
/// or the policy stops.
///
/// # Errors
/// A `start` state the task rejects (wrong length, not finite).
pub fn rollout(
    task: &mut dyn Task,
    seed: u64,
    start: Option<&[f64]>,
    policy: &mut dyn Policy,
) -> Result<Trajectory, TaskError> {
    let obs = match start {
        Some(s) => task.reset_to(seed, s)?,
        None => task.reset(seed),
    };
    let mut traj = Trajectory::start(task, seed, obs);
    let mut obs = traj.observations[0].clone();
    for t in 0..task.spec().max_steps {
        let Some(action) = policy.act(&obs, t) else {
            break;
        };
        let step = task.step(&action);
        let done = step.terminated || step.truncated;
        obs.clone_from(&step.obs);
        traj.push(task, &action, step);
        if done {
            break;
        }
    }
    Ok(traj)
}
