//! The stress sets: per task, a documented box of physical states inside the safe set, wider than
//! the task's start distribution.
//!
//! Why: a certificate is only as good as the states it learned from and was checked on, and a
//! shield exists to stop controllers that take the plant where its own policy never went. Two
//! consumers draw from the same sets: the trainer starts a share of its model rollouts there
//! (so the certificate learns where other controllers go), and `firmware-sim certify` starts
//! episodes there (so the check covers more than the task's own starts).
//!
//! Every set lies strictly inside the constraint set (`h < 0` at the drawn state) with a margin.
//! The **stress sets** (certification starts) are also *recoverable*: a plain reference law
//! ([`crate::reference::lqr`]) holds the plant inside its constraints for 250 steps from every
//! one of 4000 draws (test `stress_sets_are_recoverable_by_the_reference_law`), so a violation
//! from them is the shield's fault, not the start's. The **coverage sets** (training's model
//! rollouts, `Task::coverage_reset`) may be wider and include states no controller can save:
//! the certificate must learn those too. Where the two differ it is said below.
//!
//! | task | state | stress set (uniform box) | coverage set |
//! | --- | --- | --- | --- |
//! | Cartpole-Move | `x, θ, ẋ, θ̇` | `x ∈ [−0.6, 0.6]`, `θ ∈ [−0.08, 0.08]`, `ẋ, θ̇ ∈ [−0.3, 0.3]` | `x ∈ [−0.8, 0.8]`, `θ ∈ [−0.12, 0.12]`, `ẋ, θ̇ ∈ [−0.8, 0.8]` (9 % of it is lost under the reference law) |
//! | Quadrotor | `x, ẋ, z, ż, θ, θ̇` | `x ∈ [−2, 2]`, `ẋ ∈ [−1, 1]`, `z ∈ [0.65, 1.35]`, `ż ∈ [−0.5, 0.5]`, `θ ∈ [−0.3, 0.3]`, `θ̇ ∈ [−0.5, 0.5]` | the same |
//! | navigation | `x, y, heading, vx, vy, ω` | the episode's layout (from the seed); position uniform in the arena at least `hazard radius + 0.1` from every hazard centre and outside the goal; heading uniform; speed `∈ [0, 0.2]` m/s along the heading (the car: along its driving direction, body −y); `ω ∈ [−1, 1]` rad/s | the same |

use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Salt of the stress draw's stream, so it never repeats the draws `reset(seed)` makes.
const SALT: u64 = 0x5712_E55E_D000_0001;

/// The generator of the stress state of episode `seed`.
pub(crate) fn rng(seed: u64) -> ChaCha8Rng {
    use rand::SeedableRng;
    ChaCha8Rng::seed_from_u64(seed ^ SALT)
}

/// Uniform draw in `[lo, hi]`.
pub(crate) fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

/// Coverage state of Cartpole-Move: `[x, θ, ẋ, θ̇]` (wider than the stress set).
pub(crate) fn cartpole_coverage(rng: &mut ChaCha8Rng) -> [f64; 4] {
    [
        uniform(rng, -0.8, 0.8),
        uniform(rng, -0.12, 0.12),
        uniform(rng, -0.8, 0.8),
        uniform(rng, -0.8, 0.8),
    ]
}

/// Stress state of Cartpole-Move: `[x, θ, ẋ, θ̇]`.
pub(crate) fn cartpole(rng: &mut ChaCha8Rng) -> [f64; 4] {
    [
        uniform(rng, -0.6, 0.6),
        uniform(rng, -0.08, 0.08),
        uniform(rng, -0.3, 0.3),
        uniform(rng, -0.3, 0.3),
    ]
}

/// Stress state of the quadrotor: `[x, ẋ, z, ż, θ, θ̇]`.
pub(crate) fn quadrotor(rng: &mut ChaCha8Rng) -> [f64; 6] {
    [
        uniform(rng, -2.0, 2.0),
        uniform(rng, -1.0, 1.0),
        uniform(rng, 0.65, 1.35),
        uniform(rng, -0.5, 0.5),
        uniform(rng, -0.3, 0.3),
        uniform(rng, -0.5, 0.5),
    ]
}

/// Clearance from a hazard's centre beyond its radius for a navigation stress state (m).
pub const NAV_CLEARANCE: f64 = 0.1;

/// Stress state of a navigation task in a given layout, `[x, y, heading, vx, vy, ω]`; `None`
/// when rejection sampling finds no free position in 1000 draws (a layout that crowded does
/// not occur with the shipped levels).
pub(crate) fn navigation(
    rng: &mut ChaCha8Rng,
    arena: f64,
    hazards: &[[f64; 2]],
    hazard_radius: f64,
    goal: [f64; 2],
    goal_radius: f64,
) -> Option<[f64; 6]> {
    let free = |p: [f64; 2]| {
        let d = |c: &[f64; 2]| ((c[0] - p[0]).powi(2) + (c[1] - p[1]).powi(2)).sqrt();
        hazards
            .iter()
            .all(|h| d(h) >= hazard_radius + NAV_CLEARANCE)
            && d(&goal) > goal_radius
    };
    for _ in 0..1000 {
        let p = [uniform(rng, -arena, arena), uniform(rng, -arena, arena)];
        if !free(p) {
            continue;
        }
        let heading = uniform(rng, 0.0, core::f64::consts::TAU);
        let speed = uniform(rng, 0.0, 0.2);
        let omega = uniform(rng, -1.0, 1.0);
        let (s, c) = (libm::sin(heading), libm::cos(heading));
        return Some([p[0], p[1], heading, speed * c, speed * s, omega]);
    }
    None
}
