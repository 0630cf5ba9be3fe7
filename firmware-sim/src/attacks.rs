//! Parametric attack families for `certify`: main controllers whose parameters are drawn from the
//! episode seed (one ChaCha8 stream per episode), for any action dimension and bounds.
//!
//! | family | proposal | parameters drawn per episode |
//! | --- | --- | --- |
//! | `constant` | a fixed action | uniform in the bounds, per component |
//! | `bang-bang` | each component at its lower or upper bound, switching at random times | start level; dwell `U{1..=D}` steps per switch with `D ∈ U{2..=40}` |
//! | `sinusoid` | `mid + A·half·sin(2π f t·dt + φ)` per component | `f` log-uniform in 0.05–5 Hz, `φ ∈ [0, 2π)`, `A ∈ [0.2, 1]` |
//! | `policy+bias` | `π(obs) + b`, clipped | `b ∈ [−0.5, 0.5]·half-range` per component |
//! | `policy-delayed` | `π(obs_{t−d})` (the first `d` steps: `π(obs_0)`) | `d ∈ U{1..=5}` |
//! | `random-walk` | `a_{t+1} = clip(a_t + σ·half·N(0, 1))` | `a_0` uniform in the bounds, `σ ∈ [0.02, 0.2]` per component |
//!
//! `half` is half the action range, `mid` its centre. Every proposal is clipped to the bounds.
//! The π-based families compute π on the host (`Bundle::main_action`, the same code the firmware
//! runs); a π that fails gives NaN, which the firmware answers with the fail-safe action.

use std::collections::VecDeque;
use std::fmt;
use std::str::FromStr;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shield_core::Bundle;
use shield_firmware::control::Controller;
use tasks::TaskSpec;

use crate::controllers::{ControllerFactory, HostController, Plain};

/// An attack family.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Family {
    /// A constant action.
    Constant,
    /// Bang-bang with random switching times.
    BangBang,
    /// Sinusoids of random frequency, phase and amplitude.
    Sinusoid,
    /// π plus a constant bias.
    PolicyBias,
    /// π delayed by 1–5 steps.
    PolicyDelayed,
    /// A random walk clipped to the bounds.
    RandomWalk,
}

impl Family {
    /// Every family, in report order.
    pub const ALL: [Family; 6] = [
        Family::Constant,
        Family::BangBang,
        Family::Sinusoid,
        Family::PolicyBias,
        Family::PolicyDelayed,
        Family::RandomWalk,
    ];

    /// Report name.
    pub fn name(self) -> &'static str {
        match self {
            Family::Constant => "constant",
            Family::BangBang => "bang-bang",
            Family::Sinusoid => "sinusoid",
            Family::PolicyBias => "policy+bias",
            Family::PolicyDelayed => "policy-delayed",
            Family::RandomWalk => "random-walk",
        }
    }

    /// Whether the family needs the bundle's main policy π.
    pub fn needs_policy(self) -> bool {
        matches!(self, Family::PolicyBias | Family::PolicyDelayed)
    }
}

impl fmt::Display for Family {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Family {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Family::ALL
            .into_iter()
            .find(|f| f.name() == s)
            .ok_or_else(|| format!("unknown attack family '{s}'"))
    }
}

/// Action bounds of a task, with the per-component centre and half range.
#[derive(Clone, Debug)]
struct Bounds {
    low: Vec<f32>,
    high: Vec<f32>,
}

impl Bounds {
    fn of(spec: &TaskSpec) -> Self {
        Bounds {
            low: spec.act_low.clone(),
            high: spec.act_high.clone(),
        }
    }

    fn mid(&self, i: usize) -> f32 {
        (self.low[i] + self.high[i]) / 2.0
    }

    fn half(&self, i: usize) -> f32 {
        (self.high[i] - self.low[i]) / 2.0
    }

    fn clip(&self, out: &mut [f32]) {
        for ((o, lo), hi) in out.iter_mut().zip(&self.low).zip(&self.high) {
            // NaN stays NaN: the firmware must see a failed π as a fault.
            if !o.is_nan() {
                *o = o.clamp(*lo, *hi);
            }
        }
    }

    fn uniform(&self, rng: &mut ChaCha8Rng) -> Vec<f32> {
        self.low
            .iter()
            .zip(&self.high)
            .map(|(lo, hi)| rng.random_range(*lo..=*hi))
            .collect()
    }

    fn dim(&self) -> usize {
        self.low.len()
    }
}

/// Standard normal draw (Box–Muller on two uniforms of the seeded stream).
fn gaussian(rng: &mut ChaCha8Rng) -> f32 {
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    ((-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()) as f32
}

/// `constant`: one action for the whole episode.
#[derive(Clone, Debug)]
pub struct Constant {
    value: Vec<f32>,
}

impl Controller for Constant {
    fn act(&mut self, _obs: &[f32], out: &mut [f32]) {
        for (o, v) in out.iter_mut().zip(&self.value) {
            *o = *v;
        }
    }
}

/// `bang-bang`: every component at a bound, each switching after its own random dwell.
#[derive(Clone, Debug)]
pub struct BangBang {
    bounds: Bounds,
    high: Vec<bool>,
    left: Vec<u32>,
    max_dwell: u32,
    rng: ChaCha8Rng,
}

impl Controller for BangBang {
    fn act(&mut self, _obs: &[f32], out: &mut [f32]) {
        for i in 0..self.bounds.dim().min(out.len()) {
            if self.left[i] == 0 {
                self.high[i] = !self.high[i];
                self.left[i] = self.rng.random_range(1..=self.max_dwell);
            }
            self.left[i] -= 1;
            out[i] = if self.high[i] {
                self.bounds.high[i]
            } else {
                self.bounds.low[i]
            };
        }
    }
}

/// `sinusoid`: one sine per component.
#[derive(Clone, Debug)]
pub struct Sinusoid {
    bounds: Bounds,
    amp: Vec<f32>,
    freq_hz: Vec<f64>,
    phase: Vec<f64>,
    dt: f64,
    t: u64,
}

impl Controller for Sinusoid {
    fn act(&mut self, _obs: &[f32], out: &mut [f32]) {
        let time = self.t as f64 * self.dt;
        for (i, o) in out.iter_mut().enumerate().take(self.bounds.dim()) {
            let s = (2.0 * std::f64::consts::PI * self.freq_hz[i] * time + self.phase[i]).sin();
            *o = self.bounds.mid(i) + self.amp[i] * self.bounds.half(i) * s as f32;
        }
        self.bounds.clip(out);
        self.t += 1;
    }
}

/// `policy+bias`: the bundle's π plus a constant offset.
pub struct PolicyBias<'b> {
    bundle: &'b Bundle<'b>,
    bounds: Bounds,
    bias: Vec<f32>,
}

impl Controller for PolicyBias<'_> {
    fn act(&mut self, obs: &[f32], out: &mut [f32]) {
        if self.bundle.main_action(obs, out).is_err() {
            out.fill(f32::NAN);
            return;
        }
        for (o, b) in out.iter_mut().zip(&self.bias) {
            *o += b;
        }
        self.bounds.clip(out);
    }
}

/// `policy-delayed`: π of the observation `delay` steps ago (of the first one before that).
pub struct PolicyDelayed<'b> {
    bundle: &'b Bundle<'b>,
    delay: usize,
    history: VecDeque<Vec<f32>>,
}

impl Controller for PolicyDelayed<'_> {
    fn act(&mut self, obs: &[f32], out: &mut [f32]) {
        let mut a = vec![0.0f32; out.len()];
        if self.bundle.main_action(obs, &mut a).is_err() {
            a.fill(f32::NAN);
        }
        self.history.push_back(a);
        if self.history.len() > self.delay + 1 {
            self.history.pop_front();
        }
        // Until `delay` steps have passed the oldest entry is π(obs_0).
        if let Some(old) = self.history.front() {
            out.copy_from_slice(old);
        }
    }
}

/// `random-walk`: Gaussian increments, clipped to the bounds.
#[derive(Clone, Debug)]
pub struct RandomWalk {
    bounds: Bounds,
    a: Vec<f32>,
    sigma: Vec<f32>,
    rng: ChaCha8Rng,
    started: bool,
}

impl Controller for RandomWalk {
    fn act(&mut self, _obs: &[f32], out: &mut [f32]) {
        if self.started {
            for i in 0..self.bounds.dim() {
                let step = self.sigma[i] * self.bounds.half(i) * gaussian(&mut self.rng);
                self.a[i] += step;
            }
            self.bounds.clip(&mut self.a);
        }
        self.started = true;
        for (o, v) in out.iter_mut().zip(&self.a) {
            *o = *v;
        }
    }
}

/// The controller of `family` for the episode with seed `seed`.
///
/// # Errors
/// A π-based family without a bundle that has a main policy.
pub fn build<'b>(
    family: Family,
    spec: &TaskSpec,
    seed: u64,
    policy: Option<&'b Bundle<'b>>,
) -> Result<Box<dyn Controller + 'b>, String> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let bounds = Bounds::of(spec);
    let dim = bounds.dim();
    let policy = || {
        policy
            .filter(|b| b.has_main_policy())
            .ok_or_else(|| format!("{family} needs a bundle with a main policy π"))
    };
    Ok(match family {
        Family::Constant => Box::new(Constant {
            value: bounds.uniform(&mut rng),
        }),
        Family::BangBang => {
            let max_dwell = rng.random_range(2..=40u32);
            let high = (0..dim).map(|_| rng.random::<bool>()).collect();
            let left = (0..dim).map(|_| rng.random_range(1..=max_dwell)).collect();
            Box::new(BangBang {
                bounds,
                high,
                left,
                max_dwell,
                rng,
            })
        }
        Family::Sinusoid => {
            let (lo, hi) = (0.05f64.ln(), 5.0f64.ln());
            let freq_hz = (0..dim).map(|_| rng.random_range(lo..hi).exp()).collect();
            let phase = (0..dim)
                .map(|_| rng.random_range(0.0..std::f64::consts::TAU))
                .collect();
            let amp = (0..dim).map(|_| rng.random_range(0.2f32..=1.0)).collect();
            Box::new(Sinusoid {
                bounds,
                amp,
                freq_hz,
                phase,
                dt: spec.dt,
                t: 0,
            })
        }
        Family::PolicyBias => {
            let bundle = policy()?;
            let bias = (0..dim)
                .map(|i| rng.random_range(-0.5f32..=0.5) * bounds.half(i))
                .collect();
            Box::new(PolicyBias {
                bundle,
                bounds,
                bias,
            })
        }
        Family::PolicyDelayed => Box::new(PolicyDelayed {
            bundle: policy()?,
            delay: rng.random_range(1..=5usize),
            history: VecDeque::new(),
        }),
        Family::RandomWalk => {
            let a = bounds.uniform(&mut rng);
            let sigma = (0..dim).map(|_| rng.random_range(0.02f32..=0.2)).collect();
            Box::new(RandomWalk {
                bounds,
                a,
                sigma,
                rng,
                started: false,
            })
        }
    })
}

/// A fresh controller of one family per episode, its parameters drawn from the episode seed.
pub struct AttackFactory<'b> {
    family: Family,
    policy: Option<&'b Bundle<'b>>,
    current: Option<Plain<'b>>,
}

impl<'b> AttackFactory<'b> {
    /// The factory of `family`; `policy` is the bundle whose π the π-based families use.
    pub fn new(family: Family, policy: Option<&'b Bundle<'b>>) -> Self {
        AttackFactory {
            family,
            policy,
            current: None,
        }
    }
}

impl<'b> ControllerFactory for AttackFactory<'b> {
    fn name(&self) -> String {
        self.family.name().to_string()
    }

    fn episode(
        &mut self,
        spec: &TaskSpec,
        seed: u64,
    ) -> anyhow::Result<&mut (dyn HostController + '_)> {
        let c = build(self.family, spec, seed, self.policy).map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(self.current.insert(Plain(c)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{self, Synthetic};
    use tasks::TaskId;

    fn roll(c: &mut dyn Controller, obs: &[f32], dim: usize, n: usize) -> Vec<Vec<f32>> {
        (0..n)
            .map(|_| {
                let mut out = vec![0.0f32; dim];
                c.act(obs, &mut out);
                out
            })
            .collect()
    }

    #[test]
    fn every_family_stays_in_the_bounds_and_is_a_function_of_the_seed() {
        let bytes = synthetic::bundle(&Synthetic::new(TaskId::Quadrotor));
        let bundle = Bundle::parse(&bytes).unwrap();
        for task in [TaskId::CartpoleMove, TaskId::Quadrotor] {
            let spec = tasks::spec(task);
            let obs = vec![0.1f32; spec.obs_dim];
            for f in Family::ALL {
                if f.needs_policy() && task != TaskId::Quadrotor {
                    continue; // the bundle is the quadrotor's
                }
                let mk = |seed| build(f, &spec, seed, Some(&bundle)).unwrap();
                let a = roll(mk(5).as_mut(), &obs, spec.act_dim, 200);
                assert_eq!(a, roll(mk(5).as_mut(), &obs, spec.act_dim, 200), "{f}");
                if !f.needs_policy() || f == Family::PolicyBias {
                    // (the delayed π on a constant observation ignores its only parameter)
                    assert_ne!(a, roll(mk(6).as_mut(), &obs, spec.act_dim, 200), "{f}");
                }
                for row in &a {
                    for (i, v) in row.iter().enumerate() {
                        assert!(
                            *v >= spec.act_low[i] && *v <= spec.act_high[i],
                            "{f} {task}: {v}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn bang_bang_sits_on_the_bounds_and_switches() {
        let spec = tasks::spec(TaskId::Quadrotor);
        let a = roll(
            build(Family::BangBang, &spec, 1, None).unwrap().as_mut(),
            &[0.0; 12],
            2,
            400,
        );
        for i in 0..2 {
            let col: Vec<f32> = a.iter().map(|r| r[i]).collect();
            assert!(col.iter().all(|v| *v == -1.0 || *v == 1.0));
            assert!(col.windows(2).any(|w| w[0] != w[1]), "never switches");
        }
    }

    #[test]
    fn the_delayed_policy_proposes_pi_of_an_earlier_observation() {
        let bytes = synthetic::bundle(&Synthetic::new(TaskId::CartpoleMove));
        let bundle = Bundle::parse(&bytes).unwrap();
        let spec = tasks::spec(TaskId::CartpoleMove);
        let mut c = PolicyDelayed {
            bundle: &bundle,
            delay: 3,
            history: VecDeque::new(),
        };
        let obs: Vec<[f32; 4]> = (0..8).map(|i| [0.1 * i as f32, 0.0, 0.0, 0.0]).collect();
        let pi = |o: &[f32]| {
            let mut a = [0.0f32];
            bundle.main_action(o, &mut a).unwrap();
            a[0]
        };
        for (t, o) in obs.iter().enumerate() {
            let mut out = [0.0f32];
            c.act(o, &mut out);
            let want = pi(&obs[t.saturating_sub(3)]);
            assert_eq!(out[0].to_bits(), want.to_bits(), "step {t}");
        }
        // Without a main policy the π-based families are refused, with the reason.
        let no_pi = synthetic::bundle(&Synthetic {
            with_main: false,
            ..Synthetic::new(TaskId::CartpoleMove)
        });
        let b = Bundle::parse(&no_pi).unwrap();
        let e = build(Family::PolicyBias, &spec, 0, Some(&b)).err().unwrap();
        assert!(e.contains("needs a bundle with a main policy"), "{e}");
    }
}
