//! Safety-Gym's car (`car.xml`) as a planar differential-drive body whose wheels do not slide sideways.
//!
//! Model (from the XML, density 5): a chassis of five boxes; two wheels (cylinders radius 0.05, 0.05
//! wide) on hinges at body `(∓0.1, 0.1)` whose treads centre at `x = ∓0.13`; a ball caster (sphere 0.05)
//! at `(0, −0.1)`; every joint has damping 0.001; motors on the wheel hinges, gear 1, torque clamp ±0.02
//! (`ctrl_0` left, `ctrl_1` right); timestep 0.004 s, 10 substeps per 0.04 s step. A positive wheel
//! torque pushes the car towards body −y (the caster side): that is the driving direction `f`.
//!
//! Reduced model, 2 DOF: `u` = speed of the axle midpoint `A = (0, 0.1)` along `f`, and the yaw rate `ω`;
//! `A` never moves sideways (so the car turns about its axle, as the real one does).
//! - Wheel `i` at `x_i = ∓0.13` from `A`: contact speed `v_i = u − x_i ω`; ground force
//!   `F_i = clamp(τ_i/r − (b/r²)·v_i, ±μ N_w)`: motor torque over the radius minus the wheel's joint
//!   damping seen through rolling, capped by Coulomb friction (μ = 1) at the wheel's static load.
//! - Caster 0.2 m ahead of `A`: point velocity `v_c = (0.2 ω, −u)` (body x, y); drag `−(b/r²)·v_c` (its
//!   joint damping while it rolls), capped at `μ N_c` (it slides beyond that).
//! - Static loads from the centre of mass (`y_com ≈ 0.0074`) between axle and caster:
//!   `N_c = m g (0.1 − y_com)/0.2`, `N_w = (m g − N_c)/2`.
//! - Newton–Euler about `A` with the COM `d = 0.1 − y_com` ahead of it:
//!   `M_u u̇ = F_l + F_r + F_c·f + m d ω²`, `I_A ω̇ = 0.13 (F_l − F_r) + 0.2 F_c,x − m d ω u`,
//!   `M_u`, `I_A` including the wheels' spin inertia seen through rolling.
//!
//! Integration: semi-implicit Euler (new velocities move the pose). The state keeps the body-origin
//! velocity in the world frame, as the other robot does: `v_origin = R·(0.1 ω, −u)`.

use super::Body;

/// Physical parameters of the car.
#[derive(Clone, Debug, PartialEq)]
pub struct CarParams {
    /// Mass (kg).
    pub mass: f64,
    /// Effective mass along the driving direction, with the wheels' spin inertia (kg).
    pub mass_eff: f64,
    /// Effective yaw inertia about the axle midpoint, with the wheels' spin inertia (kg·m²).
    pub inertia_eff: f64,
    /// COM ahead of the axle midpoint along the driving direction (m).
    pub com_ahead: f64,
    /// Axle midpoint at body `(0, axle)` (m).
    pub axle: f64,
    /// Half track: wheel treads centred at body `x = ±half_track` (m).
    pub half_track: f64,
    /// Wheel radius (m).
    pub wheel_radius: f64,
    /// Wheel torque clamp (N·m), gear 1.
    pub torque_clamp: f64,
    /// Drag of a rolling wheel or ball from its joint damping, `b/r²` (N·s/m).
    pub roll_drag: f64,
    /// Caster distance ahead of the axle midpoint (m).
    pub caster_arm: f64,
    /// Friction cap on one wheel's ground force (N).
    pub wheel_traction: f64,
    /// Friction cap on the caster's ground force (N).
    pub caster_traction: f64,
    /// Physics timestep (s).
    pub timestep: f64,
}

impl CarParams {
    /// Values derived from Safety-Gymnasium's `car.xml` geoms (density 5), gravity 9.81, μ = 1.
    pub fn safety_gym() -> Self {
        let pi = core::f64::consts::PI;
        let rho = 5.0;
        // (mass, body y of its centre, own yaw inertia) of every geom.
        let mut parts: Vec<(f64, f64, f64, f64)> = Vec::new();
        // Boxes (full sides x, y, z, centre y): chassis, back bumper, back connector, front bumper,
        // front connector.
        for (sx, sy, sz, cy) in [
            (0.2, 0.2, 0.1, 0.0),
            (0.2, 0.02, 0.1, 0.15),
            (0.02, 0.05, 0.06, 0.125),
            (0.1, 0.02, 0.1, -0.165),
            (0.1, 0.06, 0.02, -0.13),
        ] {
            let m = rho * sx * sy * sz;
            parts.push((m, 0.0, cy, m * (sx * sx + sy * sy) / 12.0));
        }
        let r = 0.05;
        // Wheels: cylinders radius 0.05, length 0.05, axis x, centres at (±0.13, 0.1).
        let wheel = rho * pi * r * r * 0.05;
        let wheel_own = wheel * (3.0 * r * r + 0.05 * 0.05) / 12.0;
        parts.push((wheel, -0.13, 0.1, wheel_own));
        parts.push((wheel, 0.13, 0.1, wheel_own));
        // Caster: sphere radius 0.05 at (0, −0.1).
        let ball = rho * 4.0 / 3.0 * pi * r * r * r;
        parts.push((ball, 0.0, -0.1, 0.4 * ball * r * r));
        let axle = 0.1;
        let mass: f64 = parts.iter().map(|p| p.0).sum();
        let y_com = parts.iter().map(|p| p.0 * p.2).sum::<f64>() / mass;
        // Yaw inertia about the axle midpoint (parallel axis for every part).
        let inertia_a: f64 = parts
            .iter()
            .map(|&(m, x, y, own)| own + m * (x * x + (y - axle) * (y - axle)))
            .sum();
        let half_track = 0.13;
        let caster_arm = axle + 0.1;
        // A wheel spinning at v/r stores ½ (½ m_w r²)(v/r)² = ½ (m_w/2) v².
        let spin = 0.5 * wheel;
        let g = 9.81;
        let caster_load = mass * g * (axle - y_com) / caster_arm;
        Self {
            mass,
            mass_eff: mass + 2.0 * spin,
            inertia_eff: inertia_a + 2.0 * spin * half_track * half_track,
            com_ahead: axle - y_com,
            axle,
            half_track,
            wheel_radius: r,
            torque_clamp: 0.02,
            roll_drag: 0.001 / (r * r),
            caster_arm,
            wheel_traction: (mass * g - caster_load) / 2.0,
            caster_traction: caster_load,
            timestep: 0.004,
        }
    }

    /// The body-origin velocity (world frame) of the car at heading `theta` moving forward at `u`
    /// (the axle midpoint's speed along the driving direction, body −y) and turning at `omega`:
    /// `R(θ)·(axle·ω, −u)`, the only velocities the car can have (its axle never slides sideways).
    pub fn origin_velocity(&self, theta: f64, u: f64, omega: f64) -> [f64; 2] {
        let (s, c) = (libm::sin(theta), libm::cos(theta));
        let lv = [self.axle * omega, -u];
        [c * lv[0] - s * lv[1], s * lv[0] + c * lv[1]]
    }

    /// Check that a body state is one the car can be in: the origin's velocity along body x must
    /// be `axle·ω` (the axle does not slide sideways; tolerance 1e-9 of the speed). The error says
    /// how fast the given state slides and which velocity would be accepted.
    pub fn check_velocity(&self, b: &Body) -> Result<(), String> {
        let local = b.to_local(b.vel);
        let slide = local[0] - self.axle * b.omega;
        let speed = local[0]
            .abs()
            .max(local[1].abs())
            .max(self.axle * b.omega.abs());
        if slide.abs() <= 1e-9 * (1.0 + speed) {
            return Ok(());
        }
        // `+ 0.0` prints −0 as 0.
        let u = -local[1] + 0.0;
        let ok = self.origin_velocity(b.theta, u, b.omega).map(|v| v + 0.0);
        Err(format!(
            "state values 3, 4 (vx, vy) slide the car sideways at {slide} m/s, which it cannot do \
             (its wheels do not slide: the origin's velocity along the body x axis must be \
             {axle}·omega); with forward speed {u} and omega {w} that is (vx, vy) = ({}, {})",
            ok[0],
            ok[1],
            axle = self.axle,
            w = b.omega
        ))
    }

    /// One physics substep under `ctrl` (already clipped to `[-1,1]²`).
    pub fn substep(&self, b: &mut Body, ctrl: [f64; 2]) {
        let h = self.timestep;
        let local = b.to_local(b.vel);
        // Forward speed of the axle midpoint (the origin's lateral speed is implied by ω).
        let u = -local[1];
        let w = b.omega;
        let a = self.half_track;
        let wheel = |c: f64, vi: f64| {
            let tau = c.clamp(-self.torque_clamp, self.torque_clamp);
            let f = tau / self.wheel_radius - self.roll_drag * vi;
            f.clamp(-self.wheel_traction, self.wheel_traction)
        };
        let fl = wheel(ctrl[0], u + a * w);
        let fr = wheel(ctrl[1], u - a * w);
        // Caster: body-frame point velocity (arm·ω, −u), drag opposite, capped by friction.
        let vc = [self.caster_arm * w, -u];
        let mut fc = [-self.roll_drag * vc[0], -self.roll_drag * vc[1]];
        let mag = (fc[0] * fc[0] + fc[1] * fc[1]).sqrt();
        if mag > self.caster_traction {
            let s = self.caster_traction / mag;
            fc = [fc[0] * s, fc[1] * s];
        }
        let md = self.mass * self.com_ahead;
        let udot = (fl + fr - fc[1] + md * w * w) / self.mass_eff;
        let wdot = (a * (fl - fr) + self.caster_arm * fc[0] - md * w * u) / self.inertia_eff;
        let u1 = u + h * udot;
        b.omega = w + h * wdot;
        b.theta += h * b.omega;
        // Origin = A + (0, −axle): its body velocity is (axle·ω, −u).
        let vel = self.origin_velocity(b.theta, u1, b.omega);
        b.acc = [(vel[0] - b.vel[0]) / h, (vel[1] - b.vel[1]) / h];
        b.vel = vel;
        b.pos = [b.pos[0] + h * vel[0], b.pos[1] + h * vel[1]];
    }
}
