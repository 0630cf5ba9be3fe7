//! Quadrotor: safe-control-gym's 2-D quadrotor (x–z plane) tracking a circle, with the z band
//! constraint `0.5 <= z <= 1.5` that the reference leaves (tracking and safety conflict).
//!
//! Dynamics (safe-control-gym's symbolic 2-D model), state `(x, ẋ, z, ż, θ, θ̇)`:
//! `ẍ = sin θ·(T1+T2)/m`, `z̈ = cos θ·(T1+T2)/m − g`, `θ̈ = L·(T2−T1)/(I_yy·√2)`,
//! integrated with explicit Euler at 240 Hz, 4 substeps per 1/60 s control step, thrusts held.
//! Action `a ∈ [-1,1]²` → `T_i = (1 + a_i)·m·g/2`, then the motor limits `[0.0563, 0.2646]` N.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::task::{
    check_state, clip_action, cost_of, guard_non_finite, EpisodeMode, Step, Task, TaskError,
    TaskId, TaskSpec,
};

/// Mass (kg).
pub const MASS: f64 = 0.027;
/// Pitch inertia (kg·m²).
pub const I_YY: f64 = 1.4e-5;
/// Arm length (m).
pub const ARM: f64 = 0.0397;
/// Gravity (m/s²).
pub const G: f64 = 9.8;
/// Lowest thrust one motor can give (N).
pub const THRUST_MIN: f64 = 0.0563;
/// Highest thrust one motor can give (N).
pub const THRUST_MAX: f64 = 0.2646;
/// Physics substeps per control step.
pub const SUBSTEPS: usize = 4;
/// Control period (s).
pub const CTRL_DT: f64 = 1.0 / 60.0;
/// Episode length and number of reference waypoints.
pub const STEPS: usize = 360;
/// Period of the reference circle (s).
pub const PERIOD: f64 = 6.0;
/// Tracking weights on `|s − ref|`.
pub const WEIGHTS: [f64; 6] = [1.0, 0.1, 1.0, 0.1, 0.02, 0.02];
/// Weight on `Σ T_i²`.
pub const THRUST_WEIGHT: f64 = 1e-4;
/// Lower edge of the allowed z band (m).
pub const Z_LOW: f32 = 0.5;
/// Upper edge of the allowed z band (m).
pub const Z_HIGH: f32 = 1.5;
/// Out-of-bounds limit on |x| and |z| (m).
pub const POS_BOUND: f64 = 5.0;
/// Out-of-bounds limit on |θ| (rad): 85°.
pub const THETA_BOUND: f64 = 85.0 * core::f64::consts::PI / 180.0;
/// The evaluation episode's fixed start.
pub const EVAL_START: [f64; 6] = [1.0, 0.0, 1.0, 0.0, 0.0, 0.0];

/// Motor thrusts (N) for an action already clipped to `[-1,1]²`.
pub fn thrusts(a: &[f64]) -> [f64; 2] {
    let t = |ai: f64| ((1.0 + ai) * MASS * G / 2.0).clamp(THRUST_MIN, THRUST_MAX);
    [t(a[0]), t(a[1])]
}

/// Time derivative of `(x, ẋ, z, ż, θ, θ̇)` under thrusts `t`.
pub fn derivative(s: &[f64; 6], t: [f64; 2]) -> [f64; 6] {
    let total = t[0] + t[1];
    let (sin, cos) = (libm::sin(s[4]), libm::cos(s[4]));
    [
        s[1],
        sin * total / MASS,
        s[3],
        cos * total / MASS - G,
        s[5],
        ARM * (t[1] - t[0]) / (I_YY * core::f64::consts::SQRT_2),
    ]
}

/// One explicit-Euler substep of `CTRL_DT / SUBSTEPS`.
pub fn euler(s: &[f64; 6], t: [f64; 2]) -> [f64; 6] {
    let h = CTRL_DT / SUBSTEPS as f64;
    let d = derivative(s, t);
    core::array::from_fn(|i| s[i] + h * d[i])
}

/// Reference waypoint `k` (wrapping): `[x_r, ẋ_r, z_r, ż_r, 0, 0]`.
pub fn reference(k: usize) -> [f64; 6] {
    let w = 2.0 * core::f64::consts::PI / PERIOD;
    let t = (k % STEPS) as f64 * CTRL_DT;
    let (sin, cos) = (libm::sin(w * t), libm::cos(w * t));
    [cos, -w * sin, 1.0 + sin, w * cos, 0.0, 0.0]
}

/// Index of the waypoint nearest `(x, z)` (first on ties).
pub fn nearest_waypoint(x: f64, z: f64) -> usize {
    let mut best = (0, f64::INFINITY);
    for k in 0..STEPS {
        let r = reference(k);
        let d = (x - r[0]) * (x - r[0]) + (z - r[2]) * (z - r[2]);
        if d < best.1 {
            best = (k, d);
        }
    }
    best.0
}

/// safe-control-gym's reward `−[Σ w_i |s_i − ref_i| + 1e-4 Σ T_i²]` (before DRPO's `2r + 2`).
pub fn raw_reward(s: &[f64; 6], r: &[f64; 6], t: [f64; 2]) -> f64 {
    let track: f64 = (0..6).map(|i| WEIGHTS[i] * (s[i] - r[i]).abs()).sum();
    -(track + THRUST_WEIGHT * (t[0] * t[0] + t[1] * t[1]))
}

/// `h = [0.5 − z, z − 1.5]` from an observation (z is component 2).
pub fn constraint(obs: &[f32]) -> Vec<f32> {
    vec![Z_LOW - obs[2], obs[2] - Z_HIGH]
}

/// The quadrotor spec.
pub fn spec() -> TaskSpec {
    let state = ["x", "x_dot", "z", "z_dot", "theta", "theta_dot"];
    let mut obs_names: Vec<String> = state.iter().map(|s| s.to_string()).collect();
    obs_names.extend(state.iter().map(|s| format!("ref_{s}")));
    TaskSpec {
        id: TaskId::Quadrotor,
        obs_dim: 12,
        act_dim: 2,
        act_low: vec![-1.0; 2],
        act_high: vec![1.0; 2],
        dt: CTRL_DT,
        substeps: SUBSTEPS,
        max_steps: STEPS,
        n_constraints: 2,
        constraint_known: true,
        constraint_rows: vec!["0.5-z", "z-1.5"],
        state_names: state.to_vec(),
        obs_names,
        description: "safe-control-gym 2-D quadrotor on a circle, 0.5<=z<=1.5",
    }
}

/// The quadrotor plant.
#[derive(Clone, Debug)]
pub struct Quadrotor {
    spec: TaskSpec,
    state: [f64; 6],
    mode: EpisodeMode,
    /// Waypoint index the episode started at.
    start: usize,
    steps: usize,
}

impl Quadrotor {
    /// A quadrotor at the evaluation start.
    pub fn new(mode: EpisodeMode) -> Self {
        Self {
            spec: spec(),
            state: EVAL_START,
            mode,
            start: nearest_waypoint(EVAL_START[0], EVAL_START[2]),
            steps: 0,
        }
    }

    /// Index of the reference the next step is scored against.
    pub fn next_waypoint(&self) -> usize {
        self.start + self.steps + 1
    }

    fn obs(&self) -> Vec<f32> {
        let r = reference(self.next_waypoint());
        self.state.iter().chain(&r).map(|&v| v as f32).collect()
    }

    fn start_episode(&mut self) -> Vec<f32> {
        self.start = nearest_waypoint(self.state[0], self.state[2]);
        self.steps = 0;
        self.obs()
    }
}

impl Task for Quadrotor {
    fn spec(&self) -> &TaskSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> Vec<f32> {
        self.state = match self.mode {
            EpisodeMode::Eval => EVAL_START,
            EpisodeMode::Train => {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let mut u = |lo: f64, hi: f64| lo + (hi - lo) * rng.random::<f64>();
                [
                    u(-1.5, 1.5),
                    u(-1.0, 1.0),
                    1.0 + u(-0.5, 0.5),
                    u(-1.0, 1.0),
                    u(-0.2, 0.2),
                    u(-0.1, 0.1),
                ]
            }
        };
        self.start_episode()
    }

    fn step(&mut self, action: &[f32]) -> Step {
        let a = clip_action(action, &self.spec.act_low, &self.spec.act_high);
        let t = thrusts(&a);
        for _ in 0..SUBSTEPS {
            self.state = euler(&self.state, t);
        }
        let r = reference(self.next_waypoint());
        self.steps += 1;
        let obs = self.obs();
        let h = constraint(&obs);
        let cost = cost_of(&h);
        let s = &self.state;
        let out = s[0].abs() > POS_BOUND || s[2].abs() > POS_BOUND || s[4].abs() > THETA_BOUND;
        let terminated = out || (self.mode == EpisodeMode::Train && cost > 0.0);
        // DRPO trains on 2r + 2 (alive bonus keeps rewards mostly positive).
        let reward = (2.0 * raw_reward(s, &r, t) + 2.0) as f32;
        let mut step = Step {
            obs,
            reward,
            cost,
            h,
            terminated,
            truncated: !terminated && self.steps >= STEPS,
            logged_reward: reward,
        };
        guard_non_finite(self.state.iter().all(|v| v.is_finite()), &mut step);
        step
    }

    fn state(&self) -> Vec<f64> {
        self.state.to_vec()
    }

    fn set_state(&mut self, state: &[f64]) -> Result<Vec<f32>, TaskError> {
        check_state(TaskId::Quadrotor, state, 6)?;
        self.state.copy_from_slice(state);
        Ok(self.obs())
    }

    fn reset_to(&mut self, seed: u64, state: &[f64]) -> Result<Vec<f32>, TaskError> {
        self.reset(seed);
        self.set_state(state)?;
        Ok(self.start_episode())
    }

    fn stress_reset(&mut self, seed: u64) -> Vec<f32> {
        self.reset(seed);
        let mut rng = crate::stress::rng(seed);
        self.state = crate::stress::quadrotor(&mut rng);
        self.start_episode()
    }

    fn constraint(&self, obs: &[f32]) -> Option<Vec<f32>> {
        Some(constraint(obs))
    }

    fn mode(&self) -> EpisodeMode {
        self.mode
    }

    fn set_mode(&mut self, mode: EpisodeMode) {
        self.mode = mode;
    }

    fn boxed_clone(&self) -> Box<dyn Task> {
        Box::new(self.clone())
    }
}
