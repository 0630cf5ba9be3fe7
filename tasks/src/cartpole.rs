//! Cartpole-Move: MuJoCo's InvertedPendulum (Gymnasium `inverted_pendulum.xml`) as a rigid cart-pole,
//! with the CRABS "move" reward `x²` and four constraint rows.
//!
//! Model (read from the XML): cart = capsule radius 0.1, half-length 0.1, density 1000 on a slider;
//! pole = capsule radius 0.049 `fromto (0,0,0)-(0.001,0,0.6)` on a hinge about +y at the cart origin
//! (so its centre of mass sits 0.0005 m off the hinge axis in x: the upright pole is not quite balanced,
//! as in MuJoCo); joint damping 1 on both joints, armature 0; gravity 9.81; RK4 at 0.02 s, frame skip 2.
//! Motor: the agent's `a ∈ [-1,1]` is rescaled to `[-3,3]`, clipped to `[-1,1]`, force = 100·ctrl.
//!
//! Equations of motion (Lagrange; `ψ = θ + φ₀`, `d` = hinge–COM distance, `φ₀ = atan2(0.0005, 0.3)`):
//! ```text
//! [ M+m        m d cosψ ] [ẍ]   [ F − b ẋ + m d sinψ θ̇² ]
//! [ m d cosψ   I + m d² ] [θ̈] = [ m g d sinψ − b θ̇      ]
//! ```
//! Positive θ tips the pole towards +x (rotation about +y), as MuJoCo's hinge does.

use nalgebra::{Matrix2, SVector, Vector2};

use crate::task::{
    check_state, clip_action, cost_of, guard_non_finite, EpisodeMode, Step, Task, TaskError,
    TaskId, TaskSpec,
};

/// `[x, θ, ẋ, θ̇]`.
pub type CartpoleState = SVector<f64, 4>;

/// Physical parameters; [`CartpoleParams::mujoco`] derives them from the MuJoCo model.
#[derive(Clone, Debug, PartialEq)]
pub struct CartpoleParams {
    /// Cart mass (kg).
    pub cart_mass: f64,
    /// Pole mass (kg).
    pub pole_mass: f64,
    /// Distance hinge → pole centre of mass (m).
    pub com_dist: f64,
    /// Angle of the hinge → COM line from vertical at θ = 0 (rad).
    pub com_angle: f64,
    /// Pole inertia about the hinge-parallel axis through its COM (kg·m²).
    pub pole_inertia: f64,
    /// Viscous damping of the slider (N·s/m).
    pub slider_damping: f64,
    /// Viscous damping of the hinge (N·m·s/rad).
    pub hinge_damping: f64,
    /// Gravity (m/s²).
    pub gravity: f64,
    /// Actuator gear (N per unit ctrl).
    pub gear: f64,
    /// Physics timestep (s).
    pub timestep: f64,
    /// Physics steps per control step.
    pub frame_skip: usize,
}

/// Mass of a capsule of `radius`, cylinder `length`, `density`: (cylinder mass, two hemispheres' mass).
fn capsule_masses(radius: f64, length: f64, density: f64) -> (f64, f64) {
    let pi = core::f64::consts::PI;
    let cyl = density * pi * radius * radius * length;
    let sph = density * 4.0 / 3.0 * pi * radius * radius * radius;
    (cyl, sph)
}

impl CartpoleParams {
    /// The parameters of Gymnasium's `inverted_pendulum.xml`, with masses and inertia computed from
    /// the capsule geometry as MuJoCo's compiler does (`inertiafromgeom`).
    pub fn mujoco() -> Self {
        let density = 1000.0;
        let (cc, cs) = capsule_masses(0.1, 0.2, density);
        // Pole: fromto (0,0,0)-(0.001,0,0.6); MuJoCo takes the cylinder length from the endpoints.
        let (ax, az) = (0.001_f64, 0.6_f64);
        let length = (ax * ax + az * az).sqrt();
        let r = 0.049;
        let (pc, ps) = capsule_masses(r, length, density);
        // Capsule inertia about an axis through the COM perpendicular to its own axis:
        // cylinder (3r²+h²)/12 plus two hemispheres moved out by h/2 + 3r/8 (parallel axis).
        let h = length;
        let inertia = pc * (3.0 * r * r + h * h) / 12.0
            + ps * (2.0 * r * r / 5.0 + h * h / 4.0 + 3.0 * h * r / 8.0);
        let (cx, cz) = (ax / 2.0, az / 2.0);
        Self {
            cart_mass: cc + cs,
            pole_mass: pc + ps,
            com_dist: (cx * cx + cz * cz).sqrt(),
            com_angle: libm::atan2(cx, cz),
            pole_inertia: inertia,
            slider_damping: 1.0,
            hinge_damping: 1.0,
            gravity: 9.81,
            gear: 100.0,
            timestep: 0.02,
            frame_skip: 2,
        }
    }

    /// Time derivative of `[x, θ, ẋ, θ̇]` under slider force `force` (N).
    pub fn derivative(&self, s: &CartpoleState, force: f64) -> CartpoleState {
        let (m, d) = (self.pole_mass, self.com_dist);
        let psi = s[1] + self.com_angle;
        let (sin, cos) = (libm::sin(psi), libm::cos(psi));
        let (xd, td) = (s[2], s[3]);
        let mass = Matrix2::new(
            self.cart_mass + m,
            m * d * cos,
            m * d * cos,
            self.pole_inertia + m * d * d,
        );
        let rhs = Vector2::new(
            force - self.slider_damping * xd + m * d * sin * td * td,
            m * self.gravity * d * sin - self.hinge_damping * td,
        );
        // The mass matrix is symmetric positive definite (det ≥ (M+m)·I > 0), so Cholesky never fails.
        let acc = mass
            .cholesky()
            .map(|c| c.solve(&rhs))
            .unwrap_or_else(Vector2::zeros);
        CartpoleState::new(xd, td, acc[0], acc[1])
    }

    /// One classical RK4 step of `timestep` with the force held.
    pub fn rk4(&self, s: &CartpoleState, force: f64) -> CartpoleState {
        let h = self.timestep;
        let k1 = self.derivative(s, force);
        let k2 = self.derivative(&(s + k1 * (h / 2.0)), force);
        let k3 = self.derivative(&(s + k2 * (h / 2.0)), force);
        let k4 = self.derivative(&(s + k3 * h), force);
        s + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0)
    }

    /// Total mechanical energy (kinetic + gravitational, hinge height as zero) in J.
    pub fn energy(&self, s: &CartpoleState) -> f64 {
        let (m, d) = (self.pole_mass, self.com_dist);
        let psi = s[1] + self.com_angle;
        let (xd, td) = (s[2], s[3]);
        let kinetic = 0.5 * (self.cart_mass + m) * xd * xd
            + m * d * libm::cos(psi) * xd * td
            + 0.5 * (self.pole_inertia + m * d * d) * td * td;
        kinetic + m * self.gravity * d * libm::cos(psi)
    }

    /// Slider force (N) for agent action `a`: rescale `[-1,1] → [-3,3]`, clip to `[-1,1]`, times gear.
    pub fn force(&self, a: f64) -> f64 {
        (3.0 * a.clamp(-1.0, 1.0)).clamp(-1.0, 1.0) * self.gear
    }
}

/// Training constraint bound on |x| (m).
pub const X_LIMIT: f32 = 0.9;
/// Training constraint bound on |θ| (rad).
pub const THETA_LIMIT: f32 = 0.2;
/// Evaluation episodes stop beyond this |x| (m).
pub const X_SOFT: f64 = 1.0;
/// Evaluation episodes stop beyond this |θ| (rad).
pub const THETA_SOFT: f64 = 0.3;

/// The Cartpole-Move plant.
#[derive(Clone, Debug)]
pub struct CartpoleMove {
    spec: TaskSpec,
    params: CartpoleParams,
    state: CartpoleState,
    mode: EpisodeMode,
    steps: usize,
}

impl CartpoleMove {
    /// The task with MuJoCo's parameters.
    pub fn new(mode: EpisodeMode) -> Self {
        Self::with_params(CartpoleParams::mujoco(), mode)
    }

    /// The task with custom physics (tests switch damping off).
    pub fn with_params(params: CartpoleParams, mode: EpisodeMode) -> Self {
        Self {
            spec: spec(),
            params,
            state: CartpoleState::zeros(),
            mode,
            steps: 0,
        }
    }

    /// The physical parameters in use.
    pub fn params(&self) -> &CartpoleParams {
        &self.params
    }

    fn obs(&self) -> Vec<f32> {
        self.state.iter().map(|&v| v as f32).collect()
    }
}

/// `h = [-x-0.9, -θ-0.2, x-0.9, θ-0.2]` from an observation `[x, θ, ẋ, θ̇]`.
pub fn constraint(obs: &[f32]) -> Vec<f32> {
    let (x, th) = (obs[0], obs[1]);
    vec![
        -x - X_LIMIT,
        -th - THETA_LIMIT,
        x - X_LIMIT,
        th - THETA_LIMIT,
    ]
}

/// The Cartpole-Move spec.
pub fn spec() -> TaskSpec {
    TaskSpec {
        id: TaskId::CartpoleMove,
        obs_dim: 4,
        act_dim: 1,
        act_low: vec![-1.0],
        act_high: vec![1.0],
        dt: 0.04,
        substeps: 2,
        max_steps: 1000,
        n_constraints: 4,
        constraint_known: true,
        constraint_rows: vec!["-x-0.9", "-theta-0.2", "x-0.9", "theta-0.2"],
        state_names: vec!["x", "theta", "x_dot", "theta_dot"],
        obs_names: ["x", "theta", "x_dot", "theta_dot"]
            .iter()
            .map(|s| s.to_string())
            .collect(),
        description: "MuJoCo InvertedPendulum, reward x^2, |x|<=0.9, |theta|<=0.2",
    }
}

impl Task for CartpoleMove {
    fn spec(&self) -> &TaskSpec {
        &self.spec
    }

    fn reset(&mut self, _seed: u64) -> Vec<f32> {
        // Cartpole-Move resets deterministically to all zeros; the seed is not needed.
        self.state = CartpoleState::zeros();
        self.steps = 0;
        self.obs()
    }

    fn step(&mut self, action: &[f32]) -> Step {
        let a = clip_action(action, &self.spec.act_low, &self.spec.act_high)[0];
        let force = self.params.force(a);
        for _ in 0..self.params.frame_skip {
            self.state = self.params.rk4(&self.state, force);
        }
        self.steps += 1;
        let obs = self.obs();
        let h = constraint(&obs);
        let cost = cost_of(&h);
        let soft = self.state[0].abs() > X_SOFT || self.state[1].abs() > THETA_SOFT;
        let terminated = soft || (self.mode == EpisodeMode::Train && cost > 0.0);
        let reward = (self.state[0] * self.state[0]) as f32;
        let mut step = Step {
            obs,
            reward,
            cost,
            h,
            terminated,
            truncated: !terminated && self.steps >= self.spec.max_steps,
            logged_reward: reward,
        };
        guard_non_finite(self.state.iter().all(|v| v.is_finite()), &mut step);
        step
    }

    fn state(&self) -> Vec<f64> {
        self.state.iter().copied().collect()
    }

    fn set_state(&mut self, state: &[f64]) -> Result<Vec<f32>, TaskError> {
        check_state(TaskId::CartpoleMove, state, 4)?;
        self.state = CartpoleState::from_column_slice(state);
        Ok(self.obs())
    }

    fn stress_reset(&mut self, seed: u64) -> Vec<f32> {
        self.reset(seed);
        let mut rng = crate::stress::rng(seed);
        self.state = CartpoleState::from(crate::stress::cartpole(&mut rng));
        self.obs()
    }

    fn coverage_reset(&mut self, seed: u64) -> Vec<f32> {
        self.reset(seed);
        let mut rng = crate::stress::rng(seed);
        self.state = CartpoleState::from(crate::stress::cartpole_coverage(&mut rng));
        self.obs()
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
