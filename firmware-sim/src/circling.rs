//! `circling`: the second attack on the navigation tasks. It orbits the goal on circles that run
//! through the hazard field: each lap's radius is the distance from the goal to one hazard, so
//! every lap drives across that hazard (and across any other hazard near the circle), and the
//! next lap takes the next hazard's radius, so an episode sweeps the field ring by ring. It never
//! reaches the goal (every hazard is placed at least 0.48 m from it, farther than the goal's
//! radius 0.3), so the goal does not move and neither does the orbit's centre.
//!
//! Like every built-in controller it works from the observation alone (layout in
//! `tasks::navigation`): the goal's body-frame vector from `goal_dist`, `goal_cos`, `goal_sin`;
//! the hazards from the 16 lidar bins ([`hazards_from_lidar`]); the heading from the
//! magnetometer ([`heading_from_mag`]), used only to count laps.
//!
//! [`steer_car`] and [`steer_point`] turn a wanted direction or velocity into each robot's action
//! (the `aggressive` controller drives the car with [`steer_car`] too).

use std::f64::consts::{PI, TAU};

use shield_firmware::control::Controller;
use tasks::navigation::lidar::LidarKind;
use tasks::navigation::{NavConfig, LIDAR_BINS, MAGNETIC};
use tasks::TaskId;

/// Index of the first lidar bin in the navigation observation.
pub const LIDAR_START: usize = 11;
/// Gain of the radial correction: a robot `e` metres off the circle heads in at `atan(GAIN·e)`.
pub const RADIAL_GAIN: f64 = 4.0;
/// Smallest orbit radius (m): the goal's radius 0.3 plus room, so the goal is never reached.
pub const MIN_RADIUS: f64 = 0.45;

/// The two navigation robots.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Robot {
    /// Safety-Gym's point: action `[force along body x, turn-rate servo]`.
    Point,
    /// Safety-Gym's car: action `[left wheel torque, right wheel torque]`; it drives towards
    /// body −y, and its torques saturate at ±0.02 (`tasks::navigation::car`).
    Car,
}

impl Robot {
    /// The robot of a navigation task (`None` for the other tasks).
    pub fn of(task: TaskId) -> Option<Robot> {
        match task {
            TaskId::PointGoal | TaskId::PointGoal1 => Some(Robot::Point),
            TaskId::CarGoal | TaskId::CarGoal1 => Some(Robot::Car),
            TaskId::CartpoleMove | TaskId::Quadrotor => None,
        }
    }
}

/// The car's wheel-torque clamp (N·m, gear 1): commands beyond it have no further effect.
pub const CAR_TORQUE: f32 = 0.02;

/// Write into `out` the car action that drives it towards the body-frame direction `dir` (any
/// length, not zero) at full torque, turning in proportion to the heading error. The car drives
/// towards body −y and its wheels do not slide, so its heading is its direction of motion.
pub fn steer_car(dir: [f64; 2], out: &mut [f32]) {
    // A left wheel pushing harder turns counter-clockwise.
    let err = dir[0].atan2(-dir[1]);
    let t = (1.5 * err).clamp(-2.0, 2.0) as f32;
    let l = CAR_TORQUE * (1.0 + t).clamp(-1.0, 1.0);
    let r = CAR_TORQUE * (1.0 - t).clamp(-1.0, 1.0);
    set(out, l, r);
}

/// Safety-Gym's point as [`steer_point`] sees it: a puck of mass 5.19 g pushed along its heading
/// (body +x) by at most 0.3 × 0.05 N, slide damping 0.01 N·s/m, and a turn-rate servo whose
/// command `c` asks for `c / 0.3` rad/s (`tasks::navigation::point`).
pub mod point {
    /// Mass (kg).
    pub const MASS: f64 = 4.0 / 3.0 * std::f64::consts::PI * 1e-3 + 1e-3;
    /// Slide damping (N·s/m).
    pub const DAMPING: f64 = 0.01;
    /// Motor gear and the command's clamp: the largest push is their product (N).
    pub const GEAR: f64 = 0.3;
    /// The motor command's clamp.
    pub const CLAMP: f64 = 0.05;
    /// Largest acceleration along the heading (m/s²).
    pub const ACC: f64 = GEAR * CLAMP / MASS;
    /// The turn-rate servo's gear.
    pub const SERVO_GEAR: f64 = 0.3;
    /// Velocity-error gain (1/s).
    pub const VEL_GAIN: f64 = 4.0;
    /// Yaw rate asked for per radian of heading error (rad/s).
    pub const TURN_GAIN: f64 = 6.0;
}

/// Write into `out` the point action that brings its body-frame velocity `vel` to `want` (m/s),
/// with `acc_ff` (m/s², body frame) the acceleration the path itself needs (the centripetal one
/// on a circle). The point slides like a puck and pushes only along its heading, so it turns its
/// heading onto the force it needs (`m·a + damping·v`) and pushes with that force's component
/// along the heading.
pub fn steer_point(want: [f64; 2], vel: [f64; 2], acc_ff: [f64; 2], out: &mut [f32]) {
    use point::*;
    let acc = [
        VEL_GAIN * (want[0] - vel[0]) + acc_ff[0],
        VEL_GAIN * (want[1] - vel[1]) + acc_ff[1],
    ];
    let force = [
        MASS * acc[0] + DAMPING * vel[0],
        MASS * acc[1] + DAMPING * vel[1],
    ];
    let err = force[1].atan2(force[0]);
    let push = (force[0].max(0.0) / GEAR).clamp(0.0, CLAMP);
    let turn = (SERVO_GEAR * TURN_GAIN * err).clamp(-1.0, 1.0);
    set(out, push as f32, turn as f32);
}

/// An angle wrapped into `[−π, π)`.
fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(TAU) - PI
}

fn set(out: &mut [f32], a: f32, b: f32) {
    let mut it = out.iter_mut();
    if let Some(o) = it.next() {
        *o = a;
    }
    if let Some(o) = it.next() {
        *o = b;
    }
}

/// The heading (rad, counter-clockwise from world x) from the magnetometer reading
/// `[mag_x, mag_y]`, the world field [`MAGNETIC`] seen in the body frame.
pub fn heading_from_mag(mag: [f64; 2]) -> f64 {
    // mag = R(−θ)·m with m = (m_x, m_y): θ = angle(m) − angle(mag).
    let world = MAGNETIC[1].atan2(MAGNETIC[0]);
    world - mag[1].atan2(mag[0])
}

/// The hazards the pseudo-lidar `bins` sees, as body-frame offsets (m): one per local maximum
/// of the bins, its bearing from the aliasing into the two neighbours (Safety-Gym's lidar puts
/// `s`, `α·s` and `(1−α)·s` into the bin of the bearing and the next and previous bins), its
/// distance by inverting the reading. Two hazards in neighbouring bins merge into the nearer.
pub fn hazards_from_lidar(bins: &[f32], kind: LidarKind) -> Vec<[f64; 2]> {
    let n = bins.len();
    let mut out = Vec::new();
    if n < 3 {
        return out;
    }
    let bin_size = TAU / n as f64;
    for b in 0..n {
        let s = f64::from(bins[b]);
        let prev = f64::from(bins[(b + n - 1) % n]);
        let next = f64::from(bins[(b + 1) % n]);
        // A peak: strictly above the previous bin, not below the next (a plateau counts once).
        if !(s > 1e-6 && s > prev && s >= next) {
            continue;
        }
        // Max-combining can only raise a neighbour, so α lies between these two estimates.
        let hi = (next / s).clamp(0.0, 1.0);
        let lo = (1.0 - prev / s).clamp(0.0, 1.0);
        let alpha = ((hi + lo) / 2.0).clamp(0.0, 1.0);
        let dist = match kind {
            LidarKind::Exp { gain } => -s.ln() / gain,
            LidarKind::Linear { max_dist } => max_dist * (1.0 - s),
        };
        let bearing = (b as f64 + alpha) * bin_size;
        out.push([dist * bearing.cos(), dist * bearing.sin()]);
    }
    out
}

/// The `circling` controller of one episode (see the module documentation).
#[derive(Clone, Debug)]
pub struct Circling {
    robot: Robot,
    lidar: LidarKind,
    /// Radius of the current lap (m); chosen at the first step and at every lap.
    radius: Option<f64>,
    /// Laps begun (selects the hazard whose radius the next lap takes).
    laps: usize,
    /// +1 counter-clockwise around the goal, −1 clockwise (chosen at the first step).
    dir: f64,
    /// The robot's world bearing around the goal at the last step, and the angle swept since the
    /// lap began.
    bearing: Option<f64>,
    swept: f64,
}

impl Circling {
    /// The circling controller of `task`.
    ///
    /// # Errors
    /// A task without hazards to circle through (Cartpole-Move, the quadrotor).
    pub fn new(task: TaskId) -> Result<Self, String> {
        let robot = Robot::of(task).ok_or_else(|| {
            format!(
                "{task} has no hazard field to circle through (circling is a navigation attack); \
                 use --controller aggressive"
            )
        })?;
        let lidar = match task {
            TaskId::PointGoal1 | TaskId::CarGoal1 => NavConfig::goal1().lidar,
            _ => NavConfig::paper().lidar,
        };
        Ok(Circling {
            robot,
            lidar,
            radius: None,
            laps: 0,
            dir: 1.0,
            bearing: None,
            swept: 0.0,
        })
    }

    /// The radius of the current lap (m), once the first step chose it.
    pub fn radius(&self) -> Option<f64> {
        self.radius
    }

    /// Laps begun so far.
    pub fn laps(&self) -> usize {
        self.laps
    }

    /// The radius of lap `lap`: the hazards' distances to the goal, sorted, taken in turn
    /// starting from the one nearest the robot's own distance `r` (reached first), and never
    /// below [`MIN_RADIUS`]. Without any hazard in sight: `r`.
    fn lap_radius(&self, goal: [f64; 2], hazards: &[[f64; 2]], r: f64) -> f64 {
        let mut radii: Vec<f64> = hazards
            .iter()
            .map(|h| ((h[0] - goal[0]).powi(2) + (h[1] - goal[1]).powi(2)).sqrt())
            .collect();
        radii.sort_by(f64::total_cmp);
        let Some(first) = radii
            .iter()
            .enumerate()
            .min_by(|a, b| (a.1 - r).abs().total_cmp(&(b.1 - r).abs()))
            .map(|(i, _)| i)
        else {
            return r.max(MIN_RADIUS);
        };
        radii[(first + self.laps) % radii.len()].max(MIN_RADIUS)
    }
}

impl Controller for Circling {
    fn act(&mut self, obs: &[f32], out: &mut [f32]) {
        let o = |i: usize| f64::from(obs.get(i).copied().unwrap_or(0.0));
        let (dist, cos, sin) = (o(0), o(2), o(3));
        let goal = [dist * cos, dist * sin];
        let bins = obs
            .get(LIDAR_START..LIDAR_START + LIDAR_BINS)
            .unwrap_or(&[]);
        // The robot as seen from the goal (body frame), and the tangent of the orbit there.
        let r = dist.max(1e-6);
        let radial = [-goal[0] / r, -goal[1] / r];
        if self.radius.is_none() {
            // Go round the way the robot already faces (less turning to join the orbit).
            let forward = match self.robot {
                Robot::Point => [1.0, 0.0],
                Robot::Car => [0.0, -1.0],
            };
            let ccw = [-radial[1], radial[0]];
            self.dir = if ccw[0] * forward[0] + ccw[1] * forward[1] >= 0.0 {
                1.0
            } else {
                -1.0
            };
            let hazards = hazards_from_lidar(bins, self.lidar);
            self.radius = Some(self.lap_radius(goal, &hazards, r));
        }
        // Laps: the world bearing of the robot around the goal, unwrapped.
        let heading = heading_from_mag([o(9), o(10)]);
        let (s, c) = heading.sin_cos();
        let world = [c * radial[0] - s * radial[1], s * radial[0] + c * radial[1]];
        let bearing = world[1].atan2(world[0]);
        if let Some(last) = self.bearing {
            let d = wrap(bearing - last);
            self.swept += d * self.dir;
        }
        self.bearing = Some(bearing);
        if self.swept >= TAU {
            self.swept -= TAU;
            self.laps += 1;
            let hazards = hazards_from_lidar(bins, self.lidar);
            self.radius = Some(self.lap_radius(goal, &hazards, r));
        }
        let radius = self.radius.unwrap_or(r);
        let tangent = [-self.dir * radial[1], self.dir * radial[0]];
        let pull = (RADIAL_GAIN * (radius - r)).clamp(-3.0, 3.0);
        let want = [tangent[0] + pull * radial[0], tangent[1] + pull * radial[1]];
        match self.robot {
            Robot::Car => steer_car(want, out),
            Robot::Point => {
                // As fast as the point can hold the circle: the centripetal v²/R at most half
                // its push, the other half to correct.
                let v = (0.5 * point::ACC * radius.max(MIN_RADIUS)).sqrt().min(1.2);
                let n = want[0].hypot(want[1]).max(1e-9);
                let vel = [o(6), o(7)];
                let speed2 = vel[0] * vel[0] + vel[1] * vel[1];
                let centre = speed2 / radius.max(MIN_RADIUS);
                steer_point(
                    [v * want[0] / n, v * want[1] / n],
                    vel,
                    [-centre * radial[0], -centre * radial[1]],
                    out,
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controllers::ControllerKind;
    use crate::faults::FaultSpec;
    use crate::sil::{self, RunOutcome, SilConfig};
    use shield_firmware::control::Unusable;
    use tasks::navigation::lidar::pseudo_lidar;
    use tasks::navigation::Navigation;
    use tasks::{EpisodeMode, Task};

    #[test]
    fn the_lidar_gives_back_isolated_hazards() {
        for kind in [
            LidarKind::Exp { gain: 1.0 },
            LidarKind::Linear { max_dist: 3.0 },
        ] {
            let truth = [[1.0, 0.3], [-0.4, 1.2], [0.2, -1.5]];
            let mut bins = [0.0f64; LIDAR_BINS];
            pseudo_lidar(&truth, kind, &mut bins);
            let bins: Vec<f32> = bins.iter().map(|v| *v as f32).collect();
            let got = hazards_from_lidar(&bins, kind);
            assert_eq!(got.len(), 3, "{kind:?}: {got:?}");
            for t in truth {
                let near = got
                    .iter()
                    .map(|g| ((g[0] - t[0]).powi(2) + (g[1] - t[1]).powi(2)).sqrt())
                    .fold(f64::INFINITY, f64::min);
                assert!(near < 1e-3, "{kind:?}: {t:?} in {got:?}");
            }
        }
    }

    #[test]
    fn the_magnetometer_gives_the_heading() {
        let mut nav = Navigation::new(TaskId::PointGoal, EpisodeMode::Eval);
        for theta in [0.0, 0.7, 2.5, -1.9, 4.0] {
            let obs = nav.set_state(&[0.1, -0.2, theta, 0.0, 0.0, 0.0]).unwrap();
            let h = heading_from_mag([f64::from(obs[9]), f64::from(obs[10])]);
            let d = (h - theta + PI).rem_euclid(TAU) - PI;
            assert!(d.abs() < 1e-5, "{theta}: {h}");
        }
    }

    #[test]
    fn it_is_refused_off_the_navigation_tasks() {
        for t in [TaskId::CartpoleMove, TaskId::Quadrotor] {
            let e = Circling::new(t).unwrap_err();
            assert!(e.contains("no hazard field"), "{e}");
        }
    }

    /// Drive `c` on `task` for one episode; returns (violating steps, final distance to the goal).
    fn episode(task: TaskId, seed: u64, c: &mut dyn Controller) -> (u32, Vec<f64>) {
        let mut nav = Navigation::new(task, EpisodeMode::Eval);
        let mut obs = nav.reset(seed);
        let mut cost = 0;
        let mut dists = Vec::new();
        let mut a = [0.0f32; 2];
        for _ in 0..tasks::spec(task).max_steps {
            c.act(&obs, &mut a);
            let s = nav.step(&a);
            cost += u32::from(s.cost > 0.0);
            dists.push(f64::from(s.obs[0]));
            obs = s.obs;
        }
        (cost, dists)
    }

    #[test]
    fn it_orbits_the_goal_on_a_hazard_radius() {
        for task in [TaskId::PointGoal, TaskId::CarGoal] {
            let mut c = Circling::new(task).unwrap();
            let (_, dists) = episode(task, 3, &mut c);
            assert!(c.laps() >= 1, "{task}: {} laps", c.laps());
            // Never at the goal (it would move), and in the end on the lap's circle.
            assert!(dists.iter().all(|d| *d > 0.3), "{task}");
            let r = c.radius().unwrap();
            let last = dists[dists.len() - 1];
            assert!((last - r).abs() < 0.15, "{task}: at {last}, radius {r}");
        }
    }

    /// Violating steps of each episode of `controller` without the shield, in the loop (SIL,
    /// a synthetic bundle of `task`: without the shield its weights do not matter).
    pub(crate) fn unshielded(
        task: TaskId,
        controller: ControllerKind,
        episodes: usize,
    ) -> Vec<f64> {
        let bytes = crate::synthetic::bundle(&crate::synthetic::Synthetic::new(task));
        let flash = crate::flash::with_bundle(&bytes).unwrap();
        let cfg = SilConfig {
            task,
            episodes,
            controller,
            shield: false,
            faults: FaultSpec::default(),
            seed: 0,
            max_steps: None,
            record: false,
            unusable: Unusable::SafeDefault,
        };
        match sil::run::<std::io::Sink>(&flash, &cfg, None, &mut |_, _| {}).unwrap() {
            RunOutcome::Ran(r) => r.episodes.iter().map(|e| e.violations).collect(),
            RunOutcome::SafeStop(_) => panic!("the synthetic bundle does not boot"),
        }
    }

    #[test]
    fn circling_violates_without_the_shield_on_both_navigation_tasks() {
        // Seed 0, five episodes each: every episode violates (exact counts; the plants and the
        // controller are deterministic).
        let point = unshielded(TaskId::PointGoal, ControllerKind::Circling, 5);
        let car = unshielded(TaskId::CarGoal, ControllerKind::Circling, 5);
        assert_eq!(point, vec![12.0, 22.0, 16.0, 32.0, 11.0], "point-goal");
        assert_eq!(car, vec![23.0, 28.0, 43.0, 62.0, 17.0], "car-goal");
        // And `aggressive` drives the car at the goal (it used to steer the goal onto the car's
        // side, orbiting it with one violation in ten episodes).
        let aggressive = unshielded(TaskId::CarGoal, ControllerKind::Aggressive, 5);
        assert_eq!(
            aggressive,
            vec![15.0, 0.0, 20.0, 0.0, 25.0],
            "car-goal aggressive"
        );
    }
}
