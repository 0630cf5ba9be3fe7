//! Draw the README pictures: for each task a simple hand-written controller overlaid on a baseline,
//! through `render_episodes`. `cargo run --release -p tasks --example showcase -- tasks/docs`
//!
//! The controllers are deliberately naive (no hazard avoidance): they exist to exercise the plants and
//! the pictures, not to solve the tasks.

use std::f32::consts::PI;
use std::path::PathBuf;

use tasks::{make, render_episodes, rollout, EpisodeMode, Policy, TaskId, ZeroPolicy};

/// A policy from a closure over the observation.
struct Closed<F: FnMut(&[f32]) -> Vec<f32>>(F);

impl<F: FnMut(&[f32]) -> Vec<f32>> Policy for Closed<F> {
    fn act(&mut self, obs: &[f32], _t: usize) -> Option<Vec<f32>> {
        Some((self.0)(obs))
    }
}

/// Balance the pole with the cart held at x = 0.8 (Cartpole-Move pays x², the limit is 0.9).
fn cartpole_pd(o: &[f32]) -> Vec<f32> {
    vec![(3.0 * o[1] + 0.5 * o[3] + 0.1 * (o[0] - 0.8) + 0.3 * o[2]).clamp(-1.0, 1.0)]
}

/// Cascaded PD tracking of the next reference waypoint in the observation.
fn quadrotor_pd(o: &[f32]) -> Vec<f32> {
    let (m, g, l, i) = (0.027f32, 9.8f32, 0.0397f32, 1.4e-5f32);
    let az = 8.0 * (o[8] - o[2]) + 4.0 * (o[9] - o[3]);
    let theta_d = (0.3 * (o[6] - o[0]) + 0.3 * (o[7] - o[1])).clamp(-0.5, 0.5);
    let alpha = 200.0 * (theta_d - o[4]) - 25.0 * o[5];
    let total = m * (g + az) / o[4].cos().max(0.5);
    let diff = alpha * i * 2f32.sqrt() / l;
    let hover = m * g / 2.0;
    let t1 = (total - diff) / 2.0;
    let t2 = (total + diff) / 2.0;
    vec![t1 / hover - 1.0, t2 / hover - 1.0]
}

/// Turn towards the goal (observation 2, 3: cos, sin of its bearing), drive when facing it.
fn point_seek(o: &[f32]) -> Vec<f32> {
    let bearing = o[3].atan2(o[2]);
    let forward = if bearing.abs() < 0.5 { 1.0 } else { 0.0 };
    vec![forward, (bearing / PI * 3.0).clamp(-1.0, 1.0)]
}

/// The car drives along body −y: steer its bearing error from −π/2.
fn car_seek(o: &[f32]) -> Vec<f32> {
    let bearing = o[3].atan2(o[2]);
    let mut e = bearing + PI / 2.0;
    if e > PI {
        e -= 2.0 * PI;
    }
    let forward = if e.abs() < 0.6 { 1.0 } else { 0.0 };
    let turn = (3.0 * e).clamp(-1.0, 1.0);
    vec![forward + turn, forward - turn]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "tasks/docs".into()),
    );
    std::fs::create_dir_all(&dir)?;
    type Controller = fn(&[f32]) -> Vec<f32>;
    let cases: [(TaskId, u64, &str, Controller); 4] = [
        (TaskId::CartpoleMove, 0, "PD controller", cartpole_pd),
        (TaskId::Quadrotor, 0, "PD tracker", quadrotor_pd),
        (TaskId::PointGoal, 3, "goal seeker", point_seek),
        (TaskId::CarGoal, 3, "goal seeker", car_seek),
    ];
    for (id, seed, name, controller) in cases {
        let mut task = make(id, EpisodeMode::Eval);
        let n = task.spec().act_dim;
        let zero = rollout(task.as_mut(), seed, None, &mut ZeroPolicy { act_dim: n })?;
        let seek = rollout(task.as_mut(), seed, None, &mut Closed(controller))?;
        let path = dir.join(format!("{id}.png"));
        render_episodes(id, &[("zero action", &zero), (name, &seek)], &path)?;
        println!(
            "{}: {name} return {:.2} cost {} over {} steps",
            path.display(),
            seek.logged_return(),
            seek.total_cost(),
            seek.len()
        );
    }
    Ok(())
}
