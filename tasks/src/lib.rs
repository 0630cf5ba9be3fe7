//! The DRPO paper's plants as deterministic Rust simulators, one file per task, behind one [`Task`] trait
//! in the Gymnasium / Safety-Gymnasium style.
//!
//! ```
//! use tasks::{make, EpisodeMode, TaskId};
//! let mut task = make(TaskId::CartpoleMove, EpisodeMode::Train);
//! let obs = task.reset(0);
//! assert_eq!(obs.len(), task.spec().obs_dim);
//! let step = task.step(&[0.5]);
//! assert_eq!(step.h.len(), 4);
//! ```
//!
//! - [`cartpole`]: MuJoCo InvertedPendulum, reward `x²`, four rows `|x| <= 0.9`, `|θ| <= 0.2`.
//! - [`quadrotor`]: safe-control-gym 2-D quadrotor on a circle, band `0.5 <= z <= 1.5`.
//! - [`navigation`]: Safety-Gym point and car among hazards (the paper's level and Goal1).
//!
//! Physics in `f64` with `libm` for every transcendental function, so results are the same bits on every
//! machine; every random draw comes from a `ChaCha8Rng` seeded by `reset(seed)`. No global state.
//! Pictures of episodes ([`render_episodes`]) sit behind the default feature `render`.
#![forbid(unsafe_code)]
#![deny(missing_docs)]

pub mod cartpole;
pub mod csv;
#[cfg(feature = "render")]
pub mod font;
pub mod navigation;
pub mod quadrotor;
pub mod reference;
#[cfg(feature = "render")]
pub mod render;
pub mod stress;
mod task;
pub mod trajectory;

pub use cartpole::CartpoleMove;
pub use navigation::Navigation;
pub use quadrotor::Quadrotor;
#[cfg(feature = "render")]
pub use render::{render_episodes, RenderError};
pub use task::{EpisodeMode, Layout, Step, Task, TaskError, TaskId, TaskSpec};
pub use trajectory::{rollout, ActionSequence, Policy, RandomPolicy, Trajectory, ZeroPolicy};

/// A new task in `mode`, reset with seed 0.
pub fn make(id: TaskId, mode: EpisodeMode) -> Box<dyn Task> {
    let mut task: Box<dyn Task> = match id {
        TaskId::CartpoleMove => Box::new(CartpoleMove::new(mode)),
        TaskId::Quadrotor => Box::new(Quadrotor::new(mode)),
        TaskId::PointGoal | TaskId::CarGoal | TaskId::PointGoal1 | TaskId::CarGoal1 => {
            Box::new(Navigation::new(id, mode))
        }
    };
    task.reset(0);
    task
}

/// The spec of a task without building it.
pub fn spec(id: TaskId) -> TaskSpec {
    match id {
        TaskId::CartpoleMove => cartpole::spec(),
        TaskId::Quadrotor => quadrotor::spec(),
        _ => navigation::spec(id),
    }
}
