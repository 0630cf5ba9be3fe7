//! Reference stabilising laws: plain linear-quadratic regulators of the plants' linearisations,
//! used to check that the stress sets ([`crate::stress`]) are recoverable (some controller holds
//! the plant inside its constraints from every stress state), never as a shield.

use nalgebra::{SMatrix, SVector};

use crate::task::{EpisodeMode, Task};
use crate::TaskId;

/// A linear law `a = clip(−K·(s − s₀))` on the physical state.
#[derive(Clone, Debug, PartialEq)]
pub struct LinearLaw {
    /// Gain, `act_dim × state_dim`, row-major.
    pub gain: Vec<f64>,
    /// Operating point `s₀` (physical state).
    pub origin: Vec<f64>,
    /// Action at the operating point.
    pub bias: Vec<f64>,
    state_dim: usize,
}

impl LinearLaw {
    /// The action for physical state `s`, clipped to `[-1, 1]`.
    pub fn act(&self, s: &[f64]) -> Vec<f32> {
        let a_dim = self.bias.len();
        (0..a_dim)
            .map(|i| {
                let u: f64 = (0..self.state_dim)
                    .map(|j| self.gain[i * self.state_dim + j] * (s[j] - self.origin[j]))
                    .sum();
                (self.bias[i] - u).clamp(-1.0, 1.0) as f32
            })
            .collect()
    }

    /// Whether this law holds `task`, from its current state, inside its constraints for `steps`
    /// control steps (or until the episode ends). Runs on a copy: `task` is left as it was.
    pub fn holds(&self, task: &dyn Task, steps: usize) -> bool {
        let mut probe = task.boxed_clone();
        for _ in 0..steps {
            let a = self.act(&probe.state());
            let step = probe.step(&a);
            if step.cost > 0.0 {
                return false;
            }
            if step.terminated || step.truncated {
                return true;
            }
        }
        true
    }
}

/// Draws a start of `task` from its start distribution (`reset` in Train mode) that the task's
/// reference law holds for `steps` steps, trying the seeds `seed, f(seed), f(f(seed)), …` with a
/// fixed mixing function `f`, at most `tries` of them. Returns the first observation (the task
/// left in Eval mode at that start) and how many draws were rejected as unrecoverable.
///
/// Why: some tasks' start distributions contain states from which no controller can stay safe
/// (the quadrotor starts up to z = 1.5 with up to 1 m/s upwards, and its lowest thrust only
/// decelerates it at 5.6 m/s²). A violation from there says nothing about a shield, so a check of
/// shields against the start distribution draws from its recoverable part. Tasks without a
/// reference law (navigation) take the first draw. When all `tries` draws are rejected the last
/// one is kept (and counted), so the caller always gets a start.
pub fn recoverable_start(
    task: &mut dyn Task,
    seed: u64,
    steps: usize,
    tries: usize,
) -> (Vec<f32>, usize) {
    let law = lqr(task.spec().id);
    let mut s = seed;
    let mut rejected = 0;
    loop {
        task.set_mode(EpisodeMode::Train);
        let obs = task.reset(s);
        task.set_mode(EpisodeMode::Eval);
        let ok = law.as_ref().is_none_or(|l| l.holds(&*task, steps));
        if ok {
            return (obs, rejected);
        }
        rejected += 1;
        if rejected >= tries {
            return (obs, rejected);
        }
        s = mix(s);
    }
}

/// SplitMix64's finaliser: the next seed of [`recoverable_start`]'s sequence.
fn mix(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Discrete-time LQR gain of `x' = A x + B u` by iterating the Riccati equation.
fn dlqr<const N: usize, const M: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SMatrix<f64, N, M>,
    q: &SMatrix<f64, N, N>,
    r: &SMatrix<f64, M, M>,
) -> Option<SMatrix<f64, M, N>> {
    let mut p = *q;
    let mut k = SMatrix::<f64, M, N>::zeros();
    for _ in 0..5000 {
        let s = r + b.transpose() * p * b;
        let s_inv = s.try_inverse()?;
        k = s_inv * b.transpose() * p * a;
        let next = q + a.transpose() * p * (a - b * k);
        let diff = (next - p).abs().max();
        p = next;
        if diff < 1e-10 * (1.0 + p.abs().max()) {
            break;
        }
    }
    Some(k)
}

/// Finite-difference linearisation of one control step of `task` at (`s0`, `a0`).
fn linearise<const N: usize, const M: usize>(
    task: &mut dyn Task,
    s0: &[f64],
    a0: &[f32],
) -> (SMatrix<f64, N, N>, SMatrix<f64, N, M>) {
    let step = |task: &mut dyn Task, s: &[f64], a: &[f32]| -> SVector<f64, N> {
        task.reset_to(0, s).expect("finite state");
        task.step(a);
        SVector::<f64, N>::from_column_slice(&task.state())
    };
    let (es, ea) = (1e-5, 1e-4f32);
    let mut am = SMatrix::<f64, N, N>::zeros();
    for j in 0..N {
        let (mut p, mut m) = (s0.to_vec(), s0.to_vec());
        p[j] += es;
        m[j] -= es;
        let col = (step(task, &p, a0) - step(task, &m, a0)) / (2.0 * es);
        am.set_column(j, &col);
    }
    let mut bm = SMatrix::<f64, N, M>::zeros();
    for j in 0..M {
        let (mut p, mut m) = (a0.to_vec(), a0.to_vec());
        p[j] += ea;
        m[j] -= ea;
        let col = (step(task, s0, &p) - step(task, s0, &m)) / (2.0 * f64::from(ea));
        bm.set_column(j, &col);
    }
    (am, bm)
}

/// The reference LQR law of a task with a known constraint (Cartpole-Move: upright at the
/// track centre; quadrotor: hover at z = 1), `None` for the navigation tasks.
pub fn lqr(id: TaskId) -> Option<LinearLaw> {
    let mut task = crate::make(id, EpisodeMode::Eval);
    match id {
        TaskId::CartpoleMove => {
            // a in the force's linear range (|a| < 1/3 before the actuator saturates)
            let s0 = [0.0; 4];
            let (a, b) = linearise::<4, 1>(task.as_mut(), &s0, &[0.0]);
            let q = SMatrix::<f64, 4, 4>::from_diagonal(&SVector::from([1.0, 100.0, 1.0, 1.0]));
            let r = SMatrix::<f64, 1, 1>::from_element(10.0);
            let k = dlqr(&a, &b, &q, &r)?;
            Some(LinearLaw {
                gain: k.transpose().iter().copied().collect(),
                origin: s0.to_vec(),
                bias: vec![0.0],
                state_dim: 4,
            })
        }
        TaskId::Quadrotor => {
            let s0 = [1.0, 0.0, 1.0, 0.0, 0.0, 0.0];
            let (a, b) = linearise::<6, 2>(task.as_mut(), &s0, &[0.0, 0.0]);
            let q = SMatrix::<f64, 6, 6>::from_diagonal(&SVector::from([
                0.1, 0.1, 10.0, 1.0, 1.0, 0.1,
            ]));
            let r = SMatrix::<f64, 2, 2>::identity();
            let k = dlqr(&a, &b, &q, &r)?;
            let mut gain = Vec::with_capacity(12);
            for i in 0..2 {
                for j in 0..6 {
                    gain.push(k[(i, j)]);
                }
            }
            Some(LinearLaw {
                gain,
                origin: s0.to_vec(),
                bias: vec![0.0, 0.0],
                state_dim: 6,
            })
        }
        _ => None,
    }
}
