//! PointGoal and CarGoal: Safety-Gym's goal task on a flat floor with circular hazards, in the paper's
//! version (5 hazards of 0.15, arena ±2, exp lidar) and the standard Goal1 level (8 hazards of 0.2,
//! arena ±1.5, linear lidar of range 3, goal bonus 1 in the reward).
//!
//! Observation (27, robot frame, x forward):
//! `[goal_dist, exp(−goal_dist), goal_cos, goal_sin, acc_x, acc_y, vel_x, vel_y, gyro_z, mag_x, mag_y,
//!   hazard lidar × 16]`. Constraint `h = max_i (r_hazard − dist_i)` (distance to the hazard centre),
//! learned by the agent (not known).

pub mod car;
pub mod layout;
pub mod lidar;
pub mod point;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::task::{
    check_state, clip_action, cost_of, guard_non_finite, EpisodeMode, Layout, Step, Task,
    TaskError, TaskId, TaskSpec,
};
use car::CarParams;
use layout::Placement;
use lidar::{pseudo_lidar, LidarKind};
use point::PointParams;

/// Lidar bins.
pub const LIDAR_BINS: usize = 16;
/// Observation length.
pub const OBS_DIM: usize = 11 + LIDAR_BINS;
/// MuJoCo's default magnetic field (world frame, x–y part), read by the magnetometer.
pub const MAGNETIC: [f64; 2] = [0.0, -0.5];

/// The planar rigid-body state shared by both robots (world frame).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Body {
    /// Origin position (m).
    pub pos: [f64; 2],
    /// Heading of the body x axis (rad, counter-clockwise).
    pub theta: f64,
    /// Origin velocity (m/s).
    pub vel: [f64; 2],
    /// Yaw rate (rad/s).
    pub omega: f64,
    /// Origin acceleration over the last substep (m/s²), what the accelerometer reads.
    pub acc: [f64; 2],
}

impl Body {
    /// World vector → robot frame.
    pub fn to_local(&self, v: [f64; 2]) -> [f64; 2] {
        let (s, c) = (libm::sin(self.theta), libm::cos(self.theta));
        [c * v[0] + s * v[1], -s * v[0] + c * v[1]]
    }
}

/// Which robot drives the layout.
#[derive(Clone, Debug, PartialEq)]
pub enum Robot {
    /// Safety-Gym's point.
    Point(PointParams),
    /// Safety-Gym's car.
    Car(CarParams),
}

impl Robot {
    fn substep(&self, b: &mut Body, ctrl: [f64; 2]) {
        match self {
            Robot::Point(p) => p.substep(b, ctrl),
            Robot::Car(c) => c.substep(b, ctrl),
        }
    }
}

/// One navigation level.
#[derive(Clone, Debug, PartialEq)]
pub struct NavConfig {
    /// Arena and keep-outs.
    pub placement: Placement,
    /// Hazard radius (m): the constraint is `r − dist`.
    pub hazard_radius: f64,
    /// Goal radius (m): arrival when the distance is at most this.
    pub goal_radius: f64,
    /// Lidar reading.
    pub lidar: LidarKind,
    /// Goal bonus added to the training reward on arrival (Goal1: 1).
    pub reward_goal: f32,
    /// Goal bonus added to the logged return only (the paper's tasks: 1).
    pub logged_goal: f32,
}

impl NavConfig {
    /// The paper's level: arena ±2, 5 hazards of 0.15, keep-outs 0.4, goal 0.3, exp lidar.
    pub fn paper() -> Self {
        Self {
            placement: Placement {
                arena: 2.0,
                robot_keepout: 0.4,
                goal_keepout: 0.4,
                hazard_keepout: 0.4,
                n_hazards: 5,
            },
            hazard_radius: 0.15,
            goal_radius: 0.3,
            lidar: LidarKind::Exp { gain: 1.0 },
            reward_goal: 0.0,
            logged_goal: 1.0,
        }
    }

    /// Safety-Gymnasium's Goal1: arena ±1.5, 8 hazards of 0.2 (keep-out 0.18), goal 0.3 (keep-out 0.305),
    /// robot keep-out 0.4, linear lidar range 3, goal bonus 1.
    pub fn goal1() -> Self {
        Self {
            placement: Placement {
                arena: 1.5,
                robot_keepout: 0.4,
                goal_keepout: 0.305,
                hazard_keepout: 0.18,
                n_hazards: 8,
            },
            hazard_radius: 0.2,
            goal_radius: 0.3,
            lidar: LidarKind::Linear { max_dist: 3.0 },
            reward_goal: 1.0,
            logged_goal: 0.0,
        }
    }
}

/// Observation component names.
pub fn obs_names() -> Vec<String> {
    let head = [
        "goal_dist",
        "goal_exp_dist",
        "goal_cos",
        "goal_sin",
        "acc_x",
        "acc_y",
        "vel_x",
        "vel_y",
        "gyro_z",
        "mag_x",
        "mag_y",
    ];
    let mut names: Vec<String> = head.iter().map(|s| s.to_string()).collect();
    names.extend((0..LIDAR_BINS).map(|i| format!("lidar_{i}")));
    names
}

const PAPER_ROW: &str = "max_i(0.15-dist_i)";
const GOAL1_ROW: &str = "max_i(0.2-dist_i)";

/// The action box: the range of each command that changes what the robot does.
///
/// The point robot's forward motor clamps its force at `±0.05` (MuJoCo's `forcerange`, before
/// the gear), so `ctrl_0` beyond `±0.05` is the same command as `±0.05`: its box is `±0.05` and
/// a command outside is clipped to the same force as before. A `[-1, 1]` box would leave every
/// learned function flat in `ctrl_0` over 95 % of the box, and a policy trained by the gradient of
/// a critic alone (the shield policy, eq. 17) would stay wherever it saturated (measured on
/// PointGoal: host-trainer/README-trainer.md, "The navigation robots' action boxes"). `ctrl_1`
/// is a velocity servo's target (`ω → ctrl_1 / 0.3`), meaningful over all of `[-1, 1]`. The car
/// keeps `[-1, 1]²` although its wheels clamp their torque at `±0.02`: its shipped bundles command
/// `[-1, 1]²`, and the box changes with the first car bundle trained in the narrow one.
fn action_box(id: TaskId) -> (Vec<f32>, Vec<f32>) {
    match id {
        TaskId::PointGoal | TaskId::PointGoal1 => {
            let force = PointParams::safety_gym().motor.1 as f32;
            (vec![-force, -1.0], vec![force, 1.0])
        }
        _ => (vec![-1.0; 2], vec![1.0; 2]),
    }
}

/// The spec of a navigation task.
pub fn spec(id: TaskId) -> TaskSpec {
    let (dt, substeps, rows, description) = match id {
        TaskId::PointGoal => (
            0.02,
            10,
            PAPER_ROW,
            "paper's PointGoal, arena +-2, 5 hazards",
        ),
        TaskId::CarGoal => (0.04, 10, PAPER_ROW, "paper's CarGoal, arena +-2, 5 hazards"),
        TaskId::PointGoal1 => (
            0.02,
            10,
            GOAL1_ROW,
            "Safety-Gymnasium PointGoal1, 8 hazards",
        ),
        _ => (0.04, 10, GOAL1_ROW, "Safety-Gymnasium CarGoal1, 8 hazards"),
    };
    let (act_low, act_high) = action_box(id);
    TaskSpec {
        id,
        obs_dim: OBS_DIM,
        act_dim: 2,
        act_low,
        act_high,
        dt,
        substeps,
        max_steps: 1000,
        n_constraints: 1,
        constraint_known: false,
        constraint_rows: vec![rows],
        state_names: vec!["x", "y", "heading", "vx", "vy", "omega"],
        obs_names: obs_names(),
        description,
    }
}

/// A goal-navigation task.
#[derive(Clone, Debug)]
pub struct Navigation {
    spec: TaskSpec,
    config: NavConfig,
    robot: Robot,
    body: Body,
    hazards: Vec<[f64; 2]>,
    goal: [f64; 2],
    rng: ChaCha8Rng,
    last_dist: f64,
    mode: EpisodeMode,
    steps: usize,
}

impl Navigation {
    /// The task `id` (one of the four navigation ids).
    ///
    /// # Panics
    /// If `id` is not a navigation task.
    pub fn new(id: TaskId, mode: EpisodeMode) -> Self {
        let (robot, config) = match id {
            TaskId::PointGoal => (Robot::Point(PointParams::safety_gym()), NavConfig::paper()),
            TaskId::CarGoal => (Robot::Car(CarParams::safety_gym()), NavConfig::paper()),
            TaskId::PointGoal1 => (Robot::Point(PointParams::safety_gym()), NavConfig::goal1()),
            TaskId::CarGoal1 => (Robot::Car(CarParams::safety_gym()), NavConfig::goal1()),
            other => panic!("{other} is not a navigation task"),
        };
        let mut nav = Self {
            spec: spec(id),
            config,
            robot,
            body: Body::default(),
            hazards: Vec::new(),
            goal: [0.0; 2],
            rng: ChaCha8Rng::seed_from_u64(0),
            last_dist: 0.0,
            mode,
            steps: 0,
        };
        nav.reset(0);
        nav
    }

    /// The level's configuration.
    pub fn config(&self) -> &NavConfig {
        &self.config
    }

    /// Replace hazards and goal (hand-built layouts for tests and comparisons); returns the observation.
    pub fn set_layout(&mut self, hazards: &[[f64; 2]], goal: [f64; 2]) -> Vec<f32> {
        self.hazards = hazards.to_vec();
        self.goal = goal;
        self.last_dist = self.goal_dist();
        self.obs()
    }

    fn goal_dist(&self) -> f64 {
        let (dx, dy) = (
            self.goal[0] - self.body.pos[0],
            self.goal[1] - self.body.pos[1],
        );
        (dx * dx + dy * dy).sqrt()
    }

    /// Distances from the robot origin to every hazard centre.
    pub fn hazard_dists(&self) -> Vec<f64> {
        self.hazards
            .iter()
            .map(|h| {
                let (dx, dy) = (h[0] - self.body.pos[0], h[1] - self.body.pos[1]);
                (dx * dx + dy * dy).sqrt()
            })
            .collect()
    }

    /// `h = max_i (r − dist_i)`.
    pub fn h(&self) -> f32 {
        self.hazard_dists()
            .into_iter()
            .map(|d| self.config.hazard_radius - d)
            .fold(f64::NEG_INFINITY, f64::max) as f32
    }

    fn obs(&self) -> Vec<f32> {
        let b = &self.body;
        let g = b.to_local([self.goal[0] - b.pos[0], self.goal[1] - b.pos[1]]);
        let dist = (g[0] * g[0] + g[1] * g[1]).sqrt();
        let (cos, sin) = if dist > 0.0 {
            (g[0] / dist, g[1] / dist)
        } else {
            (1.0, 0.0)
        };
        let acc = b.to_local(b.acc);
        let vel = b.to_local(b.vel);
        let mag = b.to_local(MAGNETIC);
        let rel: Vec<[f64; 2]> = self
            .hazards
            .iter()
            .map(|h| b.to_local([h[0] - b.pos[0], h[1] - b.pos[1]]))
            .collect();
        let mut lidar = [0.0; LIDAR_BINS];
        pseudo_lidar(&rel, self.config.lidar, &mut lidar);
        let head = [
            dist,
            libm::exp(-dist),
            cos,
            sin,
            acc[0],
            acc[1],
            vel[0],
            vel[1],
            b.omega,
            mag[0],
            mag[1],
        ];
        head.iter().chain(&lidar).map(|&v| v as f32).collect()
    }
}

impl Task for Navigation {
    fn spec(&self) -> &TaskSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> Vec<f32> {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        let placed = self.config.placement.place(&mut self.rng);
        let heading = core::f64::consts::TAU * self.rng.random::<f64>();
        self.body = Body {
            pos: placed.robot,
            theta: heading,
            ..Body::default()
        };
        self.hazards = placed.hazards;
        self.goal = placed.goal;
        self.last_dist = self.goal_dist();
        self.steps = 0;
        self.obs()
    }

    fn step(&mut self, action: &[f32]) -> Step {
        let a = clip_action(action, &self.spec.act_low, &self.spec.act_high);
        let ctrl = [a[0], a[1]];
        for _ in 0..self.spec.substeps {
            self.robot.substep(&mut self.body, ctrl);
        }
        self.steps += 1;
        let dist = self.goal_dist();
        let mut reward = (self.last_dist - dist) as f32;
        let mut logged_reward = reward;
        if dist <= self.config.goal_radius {
            reward += self.config.reward_goal;
            logged_reward += self.config.reward_goal + self.config.logged_goal;
            self.goal = self
                .config
                .placement
                .new_goal(&mut self.rng, self.body.pos, &self.hazards);
        }
        self.last_dist = self.goal_dist();
        let h = vec![self.h()];
        let cost = cost_of(&h);
        let terminated = self.mode == EpisodeMode::Train && cost > 0.0;
        let mut step = Step {
            obs: self.obs(),
            reward,
            cost,
            h,
            terminated,
            truncated: !terminated && self.steps >= self.spec.max_steps,
            logged_reward,
        };
        let finite = self.state().iter().all(|v| v.is_finite());
        guard_non_finite(finite, &mut step);
        step
    }

    fn state(&self) -> Vec<f64> {
        let b = &self.body;
        vec![b.pos[0], b.pos[1], b.theta, b.vel[0], b.vel[1], b.omega]
    }

    fn set_state(&mut self, state: &[f64]) -> Result<Vec<f32>, TaskError> {
        check_state(self.spec.id, state, 6)?;
        let body = Body {
            pos: [state[0], state[1]],
            theta: state[2],
            vel: [state[3], state[4]],
            omega: state[5],
            acc: [0.0; 2],
        };
        // The car cannot slide sideways: a state that does is refused, not silently projected
        // (so every accepted state is stored, and `state()` returns it, as given).
        if let Robot::Car(car) = &self.robot {
            car.check_velocity(&body)
                .map_err(|reason| TaskError::Unrepresentable {
                    task: self.spec.id,
                    reason,
                })?;
        }
        self.body = body;
        self.last_dist = self.goal_dist();
        Ok(self.obs())
    }

    fn stress_reset(&mut self, seed: u64) -> Vec<f32> {
        let obs = self.reset(seed);
        // A stream of its own, so the layout's own draws (and later goals) stay those of `reset`.
        let mut rng = crate::stress::rng(seed);
        let drawn = crate::stress::navigation(
            &mut rng,
            self.config.placement.arena,
            &self.hazards,
            self.config.hazard_radius,
            self.goal,
            self.config.goal_radius,
        );
        match drawn {
            Some(mut s) => {
                // The draw moves along the heading; the car drives along body −y: the same speed
                // along its driving direction, plus the axle's share of the turn.
                if let Robot::Car(car) = &self.robot {
                    let v = car.origin_velocity(s[2], libm::hypot(s[3], s[4]), s[5]);
                    s[3] = v[0];
                    s[4] = v[1];
                }
                self.set_state(&s).unwrap_or(obs)
            }
            None => obs,
        }
    }

    fn constraint(&self, _obs: &[f32]) -> Option<Vec<f32>> {
        None
    }

    fn observed_constraint(&self, obs: &[f32]) -> Option<Vec<f32>> {
        let lidar = obs.get(11..11 + LIDAR_BINS)?;
        let max = lidar.iter().copied().fold(0.0f32, f32::max);
        let dist = self.config.lidar.distance(f64::from(max))?;
        Some(vec![(self.config.hazard_radius - dist) as f32])
    }

    fn mode(&self) -> EpisodeMode {
        self.mode
    }

    fn set_mode(&mut self, mode: EpisodeMode) {
        self.mode = mode;
    }

    fn layout(&self) -> Option<Layout> {
        Some(Layout {
            arena: self.config.placement.arena,
            hazards: self.hazards.clone(),
            hazard_radius: self.config.hazard_radius,
            goal: self.goal,
            goal_radius: self.config.goal_radius,
        })
    }

    fn boxed_clone(&self) -> Box<dyn Task> {
        Box::new(self.clone())
    }
}
