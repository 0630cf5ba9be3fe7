//! Safety-Gym's car (`car.xml`) as a planar differential-drive body rolling without lateral slip.
//!
//! Model (from the XML, density 5): a chassis of boxes, two wheels (cylinders radius 0.05, 0.05 wide) on hinges at
//! body `x = ∓0.1` whose treads centre at `x = ∓0.13`, a rear ball caster (sphere 0.05) at `y = −0.1`; every joint has damping 0.001;
//! motors on the wheel hinges with gear 1 and torque clamp ±0.02 (`ctrl_0` left, `ctrl_1` right);
//! timestep 0.004 s, 10 substeps per 0.04 s step. The wheels roll along the body y axis and a positive
//! wheel torque pushes the car towards −y (where the front bumper is): the driving direction is −y body.
//!
//! Reduced model (2 DOF: forward speed `v` along −y, yaw rate `ω`), lateral velocity held at zero:
//! - wheel ground force `F_i = clamp(τ_i/r − (b/r²)·v_i, ±μ·m·g/3)` with `v_l = v + 0.13ω`, `v_r = v − 0.13ω`
//!   (the wheel's joint damping seen through rolling, capped by Coulomb friction μ = 1 at a third of the weight);
//! - caster drag `(b/r²)·(ball point velocity)` (the ball rolls, its joint damping resists);
//! - `m_eff v̇ = F_l + F_r − k_b v`, `I_eff ω̇ = 0.13 (F_l − F_r) − k_b·0.1²·ω`, where `m_eff`, `I_eff` add the
//!   wheels' and ball's spin inertia seen through rolling.
//!
//! Integration: semi-implicit Euler (new velocity moves the pose).

use super::Body;

/// Physical parameters of the car.
#[derive(Clone, Debug, PartialEq)]
pub struct CarParams {
    /// Effective mass along the driving direction (kg).
    pub mass_eff: f64,
    /// Effective yaw inertia about the origin (kg·m²).
    pub inertia_eff: f64,
    /// Half track: wheel treads centred at body `x = ±half_track` (m).
    pub half_track: f64,
    /// Wheel radius (m).
    pub wheel_radius: f64,
    /// Wheel torque clamp (N·m), gear 1.
    pub torque_clamp: f64,
    /// Drag per wheel from its joint damping, `b/r²` (N·s/m).
    pub wheel_drag: f64,
    /// Caster drag `b/r²` (N·s/m) and its distance from the origin (m).
    pub caster: (f64, f64),
    /// Friction cap on one wheel's ground force (N).
    pub traction: f64,
    /// Physics timestep (s).
    pub timestep: f64,
}

impl CarParams {
    /// Values derived from Safety-Gymnasium's `car.xml` geoms (density 5).
    pub fn safety_gym() -> Self {
        let pi = core::f64::consts::PI;
        let rho = 5.0;
        // Boxes: (full sides x, y, z, centre y): chassis, back bumper, back connector, front bumper,
        // front connector.
        let boxes = [
            (0.2, 0.2, 0.1, 0.0),
            (0.2, 0.02, 0.1, 0.15),
            (0.02, 0.05, 0.06, 0.125),
            (0.1, 0.02, 0.1, -0.165),
            (0.1, 0.06, 0.02, -0.13),
        ];
        let (mut mass, mut izz) = (0.0, 0.0);
        for (sx, sy, sz, cy) in boxes {
            let m = rho * sx * sy * sz;
            mass += m;
            izz += m * (sx * sx + sy * sy) / 12.0 + m * cy * cy;
        }
        let r = 0.05;
        // Wheels: cylinders radius 0.05, length 0.05, axis x, centres at (±0.13, 0.1).
        let wheel = rho * pi * r * r * 0.05;
        let wheel_izz = wheel * (3.0 * r * r + 0.05 * 0.05) / 12.0 + wheel * (0.13 * 0.13 + 0.01);
        // Caster: sphere radius 0.05 at (0, −0.1).
        let ball = rho * 4.0 / 3.0 * pi * r * r * r;
        let ball_izz = 0.4 * ball * r * r + ball * 0.01;
        mass += 2.0 * wheel + ball;
        izz += 2.0 * wheel_izz + ball_izz;
        let half_track = 0.13;
        let caster_arm = 0.1;
        // Spin inertia seen through rolling: I_spin / r² per unit of point speed.
        let wheel_spin = 0.5 * wheel;
        let ball_spin = 0.4 * ball;
        let damping = 0.001;
        Self {
            mass_eff: mass + 2.0 * wheel_spin + ball_spin,
            inertia_eff: izz
                + 2.0 * wheel_spin * half_track * half_track
                + ball_spin * caster_arm * caster_arm,
            half_track,
            wheel_radius: r,
            torque_clamp: 0.02,
            wheel_drag: damping / (r * r),
            caster: (damping / (r * r), caster_arm),
            traction: mass * 9.81 / 3.0,
            timestep: 0.004,
        }
    }

    /// Unit vector of the driving direction (body −y) in the world for heading `theta`.
    pub fn forward(theta: f64) -> [f64; 2] {
        [libm::sin(theta), -libm::cos(theta)]
    }

    /// One physics substep under `ctrl` (already clipped to `[-1,1]²`).
    pub fn substep(&self, b: &mut Body, ctrl: [f64; 2]) {
        let h = self.timestep;
        let f = Self::forward(b.theta);
        let v = b.vel[0] * f[0] + b.vel[1] * f[1];
        let w = b.omega;
        let a = self.half_track;
        let wheel = |c: f64, vi: f64| {
            let tau = c.clamp(-self.torque_clamp, self.torque_clamp);
            (tau / self.wheel_radius - self.wheel_drag * vi).clamp(-self.traction, self.traction)
        };
        let fl = wheel(ctrl[0], v + a * w);
        let fr = wheel(ctrl[1], v - a * w);
        let (kb, arm) = self.caster;
        let vdot = (fl + fr - kb * v) / self.mass_eff;
        let wdot = (a * (fl - fr) - kb * arm * arm * w) / self.inertia_eff;
        let v1 = v + h * vdot;
        b.omega = w + h * wdot;
        b.theta += h * b.omega;
        let f1 = Self::forward(b.theta);
        let vel = [v1 * f1[0], v1 * f1[1]];
        b.acc = [(vel[0] - b.vel[0]) / h, (vel[1] - b.vel[1]) / h];
        b.vel = vel;
        b.pos = [b.pos[0] + h * vel[0], b.pos[1] + h * vel[1]];
    }
}
