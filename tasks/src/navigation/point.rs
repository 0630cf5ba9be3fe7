//! Safety-Gym's point robot (`point.xml`) as a planar rigid body with MuJoCo's actuator semantics.
//!
//! Model (from the XML): sphere radius 0.1 plus a 0.1 m box 0.1 m ahead, density 1, on slide joints x, y
//! (damping 0.01) and a hinge z (damping 0.005) at the body origin. Actuators: a motor along the body x
//! axis at the origin, force `clamp(ctrl_0, ±0.05)` times gear 0.3; a velocity servo on the hinge,
//! torque `0.3·clamp(ctrl_1 − 0.3·ω, ±0.05)` (kv 1). Timestep 0.002 s, 10 substeps per 0.02 s step.
//!
//! The box puts the centre of mass `c ≈ 0.019 m` ahead of the origin, so translation and yaw couple:
//! `M(θ) = [[m, 0, −m c sinθ], [0, m, m c cosθ], [−m c sinθ, m c cosθ, I_o]]`, with velocity-product
//! terms `−m c ω² (cosθ, sinθ)`. Integration as MuJoCo's Euler: joint damping implicit,
//! `(M + h·D) q̈ = f − D q̇`, then `q̇ += h q̈`, `q += h q̇` (semi-implicit).

use nalgebra::{Matrix3, Vector3};

use super::Body;

/// Physical parameters of the point robot.
#[derive(Clone, Debug, PartialEq)]
pub struct PointParams {
    /// Total mass (kg).
    pub mass: f64,
    /// Centre of mass ahead of the origin (m).
    pub com: f64,
    /// Yaw inertia about the origin (kg·m²).
    pub inertia: f64,
    /// Slide damping x, y and hinge damping.
    pub damping: [f64; 3],
    /// Motor gear and force clamp.
    pub motor: (f64, f64),
    /// Velocity servo: gear, kv, force clamp.
    pub servo: (f64, f64, f64),
    /// Physics timestep (s).
    pub timestep: f64,
}

impl PointParams {
    /// The values of Safety-Gymnasium's `point.xml`, inertia computed from the geoms.
    pub fn safety_gym() -> Self {
        let pi = core::f64::consts::PI;
        let (r, side, ahead) = (0.1, 0.1, 0.1);
        let sphere = 4.0 / 3.0 * pi * r * r * r;
        let cube = side * side * side;
        let mass = sphere + cube;
        let inertia =
            0.4 * sphere * r * r + cube * (2.0 * side * side) / 12.0 + cube * ahead * ahead;
        Self {
            mass,
            com: cube * ahead / mass,
            inertia,
            damping: [0.01, 0.01, 0.005],
            motor: (0.3, 0.05),
            servo: (0.3, 1.0, 0.05),
            timestep: 0.002,
        }
    }

    /// One physics substep under `ctrl` (already clipped to `[-1,1]²`).
    pub fn substep(&self, b: &mut Body, ctrl: [f64; 2]) {
        let h = self.timestep;
        let (m, c) = (self.mass, self.com);
        let (sin, cos) = (libm::sin(b.theta), libm::cos(b.theta));
        let v = Vector3::new(b.vel[0], b.vel[1], b.omega);
        let force = self.motor.0 * ctrl[0].clamp(-self.motor.1, self.motor.1);
        let (gear, kv, clamp) = self.servo;
        let torque = gear * (kv * (ctrl[1] - gear * b.omega)).clamp(-clamp, clamp);
        let w2 = b.omega * b.omega;
        let d = Vector3::from(self.damping);
        let f = Vector3::new(
            force * cos + m * c * cos * w2,
            force * sin + m * c * sin * w2,
            torque,
        ) - d.component_mul(&v);
        let mut mass = Matrix3::new(
            m,
            0.0,
            -m * c * sin,
            0.0,
            m,
            m * c * cos,
            -m * c * sin,
            m * c * cos,
            self.inertia,
        );
        for i in 0..3 {
            mass[(i, i)] += h * d[i];
        }
        // M + hD is symmetric positive definite (I_o > m c² by the parallel-axis theorem).
        let acc = mass
            .cholesky()
            .map(|ch| ch.solve(&f))
            .unwrap_or_else(Vector3::zeros);
        let v1 = v + acc * h;
        b.acc = [acc[0], acc[1]];
        b.vel = [v1[0], v1[1]];
        b.omega = v1[2];
        b.pos = [b.pos[0] + h * v1[0], b.pos[1] + h * v1[1]];
        b.theta += h * v1[2];
    }
}
