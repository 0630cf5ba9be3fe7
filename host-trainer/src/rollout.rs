//! Model rollouts into the virtual buffer and the data the model is fitted on
//! (the authors' schedule, step 2: "model rollouts"), plus coverage rollouts.
//!
//! The ensemble predicts `[Δs, r]`, plus `h(s')` when the task's constraint is not known to the
//! agent (navigation). The paper's rollouts start from `rollout_starts` real states, step the
//! stochastic main policy for `rollout_horizon` steps through a random elite per predicted row
//! (the ensemble draws it from our RNG), and stop a branch at its first violation (the
//! transition is stored as terminal, as a real training episode would end there), or, with
//! `rollout_through_violations`, go on through it (non-terminal), so that the learners see
//! states inside the unsafe set, where evaluation episodes go.
//!
//! **Coverage rollouts** (ours, for the certificate off the policy's path): a share
//! `coverage_share` of the starts is drawn from the task's coverage set instead
//! (`tasks::Task::coverage_reset`: states spread over the safe set), takes its first
//! `coverage_proposal_steps` actions uniformly from the action box (a broad proposal: where any
//! controller could push the plant), then follows the shield policy `π_h`. Why `π_h` after the
//! proposal: the DRC's target already evaluates `a' ~ π_h(s')`, so these branches are exactly
//! the states from which the certificate must know whether `π_h` can still recover. Only
//! virtual data: coverage adds no real violation. Their transitions go to a buffer of their own,
//! which only the DRC's and π_h's updates read (`DrpoAgent::update`).

use crate::agents::DrpoAgent;
use crate::buffer::{DataBounds, ReplayBuffer};
use crate::model::{Ensemble, Prediction};
use crate::nn::Matrix;
use crate::seeds::Rng;
use rand::Rng as _;
use tasks::Task;

/// Where a model rollout takes the constraint `h(s')` of its predicted next state from, and so
/// what the dynamics model predicts beside `[Δs, r]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HSource {
    /// `Task::observed_constraint` of the predicted next observation (a known constraint, or
    /// `constraint_from_obs`); the model predicts `[Δs, r]` only.
    PredictedObs,
    /// The model predicts `h(s')` itself (the paper's learned constraint, navigation).
    Learned,
    /// The model predicts the one-step change `Δh = h(s') − h(s)` of the observed constraint and
    /// the rollout takes `h(s') = h(s) + Δh`, `h(s)` read off the branch's current observation
    /// (`constraint_delta`): a step's `Δh` is a smooth function of speed and bearing, where
    /// reading it off sixteen predicted lidar bins is not (measured: README-trainer.md, "The
    /// model rows hide the speed").
    ObservedDelta,
}

/// `h(s)` as [`HSource::ObservedDelta`] reads it: the observed constraint floored at
/// [`H_FLOOR`], and `H_FLOOR` where the observation shows nothing (a lidar reading 0 everywhere:
/// no hazard in range).
pub fn observed_base(task: &dyn Task, obs: &[f32], rows: usize) -> Vec<f32> {
    task.observed_constraint(obs).map_or_else(
        || vec![H_FLOOR; rows],
        |v| v.into_iter().map(|h| h.max(H_FLOOR)).collect(),
    )
}

/// The floor of [`observed_base`] (raw units: 10 m from the nearest hazard, beyond every arena).
pub const H_FLOOR: f32 = -10.0;

impl HSource {
    /// `h(s')` of a predicted transition `obs → next`, `extra` the model's outputs after
    /// `[Δs, r]`.
    pub fn next_h(
        self,
        task: &dyn Task,
        obs: &[f32],
        next: &[f32],
        extra: &[f32],
        rows: usize,
    ) -> Vec<f32> {
        match self {
            HSource::Learned => extra[..rows].to_vec(),
            HSource::PredictedObs => task
                .observed_constraint(next)
                .unwrap_or_else(|| vec![0.0; rows]),
            HSource::ObservedDelta => observed_base(task, obs, rows)
                .iter()
                .zip(&extra[..rows])
                .map(|(h, d)| h + d)
                .collect(),
        }
    }

    /// Extra model outputs after `[Δs, r]`.
    pub fn model_outputs(self, rows: usize) -> usize {
        match self {
            HSource::PredictedObs => 0,
            HSource::Learned | HSource::ObservedDelta => rows,
        }
    }
}

/// Inputs `[s, a]` and targets `[s' − s, r (, h or Δh)]` of every real transition, for a refit
/// (`task` reads `h(s)` for [`HSource::ObservedDelta`]).
#[allow(clippy::needless_range_loop)] // indexes several parallel arrays
pub fn model_data(
    real: &ReplayBuffer,
    act_dim: usize,
    rows: usize,
    h_source: HSource,
    task: &dyn Task,
) -> (Matrix, Matrix) {
    let b = real.all();
    let o = real.obs_dim();
    let out_dim = o + 1 + h_source.model_outputs(rows);
    let mut x = Matrix::zeros(b.n, o + act_dim);
    let mut y = Matrix::zeros(b.n, out_dim);
    for i in 0..b.n {
        let obs = &b.obs[i * o..(i + 1) * o];
        let xr = x.row_mut(i);
        xr[..o].copy_from_slice(obs);
        xr[o..].copy_from_slice(&b.act[i * act_dim..(i + 1) * act_dim]);
        let yr = y.row_mut(i);
        for j in 0..o {
            yr[j] = b.next_obs[i * o + j] - obs[j];
        }
        yr[o] = b.reward[i];
        let h_next = &b.h[i * rows..(i + 1) * rows];
        match h_source {
            HSource::PredictedObs => {}
            HSource::Learned => yr[o + 1..].copy_from_slice(h_next),
            HSource::ObservedDelta => {
                let base = observed_base(task, obs, rows);
                for r in 0..rows {
                    yr[o + 1 + r] = h_next[r] - base[r];
                }
            }
        }
    }
    (x, y)
}

/// How many rollouts, how long, and how many of them cover the coverage set.
#[derive(Clone, Debug, PartialEq)]
pub struct RolloutPlan {
    /// Start states per call.
    pub starts: usize,
    /// Steps per branch.
    pub horizon: usize,
    /// Share of the starts drawn from the coverage set (0 with the certificate off).
    pub coverage_share: f32,
    /// Proposal (uniform) actions at the start of a coverage branch.
    pub proposal_steps: usize,
    /// Where coverage branches start.
    pub coverage_from: CoverageFrom,
    /// Where `h(s')` comes from.
    pub h_source: HSource,
    /// What of each prediction is clamped into the real buffer's ranges.
    pub clip: ModelClip,
    /// Branches go on through a predicted violation, stored as non-terminal
    /// (`TrainConfig::rollout_through_violations`).
    pub through_violations: bool,
}

/// Where coverage branches start.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CoverageFrom {
    /// The task's coverage set (`Task::coverage_reset`).
    CoverageSet,
    /// The task's stress set (`Task::stress_reset`; `coverage_from_stress`).
    StressSet,
    /// States of the real buffer (`coverage_from_real`).
    RealStates,
}

impl CoverageFrom {
    /// The start set a configuration asks for.
    pub fn of(from_stress: bool, from_real: bool) -> CoverageFrom {
        match (from_stress, from_real) {
            (true, _) => CoverageFrom::StressSet,
            (false, true) => CoverageFrom::RealStates,
            (false, false) => CoverageFrom::CoverageSet,
        }
    }
}

/// Which predictions of a rollout are clamped into what the real buffer holds.
#[derive(Clone, Debug, PartialEq)]
pub enum ModelClip {
    /// Predictions as they come.
    Off,
    /// The reward only (`TrainConfig::model_clip_reward`).
    Reward(DataBounds),
    /// The reward and the next observation (`TrainConfig::model_clip`).
    RewardAndObs(DataBounds),
}

impl ModelClip {
    /// The clamp a configuration asks for, over the real buffer's current ranges (`Off` while
    /// the buffer is empty). `model_clip` wins over `model_clip_reward`.
    pub fn of(model_clip: bool, model_clip_reward: bool, real: &ReplayBuffer) -> ModelClip {
        match (model_clip, model_clip_reward, real.bounds()) {
            (true, _, Some(b)) => ModelClip::RewardAndObs(b),
            (false, true, Some(b)) => ModelClip::Reward(b),
            _ => ModelClip::Off,
        }
    }
}

impl RolloutPlan {
    /// Coverage starts of one call: `round(starts · share)`.
    pub fn coverage_starts(&self) -> usize {
        ((self.starts as f32 * self.coverage_share).round() as usize).min(self.starts)
    }
}

/// Counters of one rollout call.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RolloutStats {
    /// Transitions added to the virtual buffer.
    pub transitions: usize,
    /// Branches that reached a violation (stopped there unless `through_violations`).
    pub violations: usize,
    /// Of `transitions`, those of coverage branches.
    pub coverage_transitions: usize,
    /// Of `violations`, those of coverage branches.
    pub coverage_violations: usize,
}

/// One live branch.
struct Branch {
    obs: Vec<f32>,
    /// Steps taken so far.
    t: usize,
    /// Started from the coverage set.
    coverage: bool,
}

/// Run the plan's rollouts from real states into `virt` and, for the coverage share, from
/// stress-set states drawn through `task` into `cover`.
///
/// `task` supplies the known constraint `h(obs)` when the task has one (otherwise `h` is read
/// from the model's prediction) and the stress states; it is a scratch instance of the plant,
/// not the one the real episode runs on.
#[allow(clippy::too_many_arguments)] // the loop's state, passed by parts it owns
pub fn model_rollout(
    agent: &DrpoAgent,
    model: &mut Ensemble,
    task: &mut dyn Task,
    real: &ReplayBuffer,
    virt: &mut ReplayBuffer,
    cover: &mut ReplayBuffer,
    plan: &RolloutPlan,
    rng: &mut Rng,
) -> RolloutStats {
    let mut stats = RolloutStats::default();
    if real.is_empty() || plan.starts == 0 {
        return stats;
    }
    let o = real.obs_dim();
    let rows = agent.rows();
    let spec = task.spec().clone();
    let h_source = plan.h_source;
    let n_cover = if agent.certificate() {
        plan.coverage_starts()
    } else {
        0
    };
    let mut branches: Vec<Branch> = (0..plan.starts - n_cover)
        .map(|_| Branch {
            obs: real.obs_at(rng.random_range(0..real.len())).to_vec(),
            t: 0,
            coverage: false,
        })
        .collect();
    for _ in 0..n_cover {
        let obs = match plan.coverage_from {
            CoverageFrom::StressSet => task.stress_reset(rng.random()),
            CoverageFrom::CoverageSet => task.coverage_reset(rng.random()),
            CoverageFrom::RealStates => real.obs_at(rng.random_range(0..real.len())).to_vec(),
        };
        branches.push(Branch {
            obs,
            t: 0,
            coverage: true,
        });
    }
    let mut pred = Prediction::default();
    for _ in 0..plan.horizon {
        if branches.is_empty() {
            break;
        }
        let n = branches.len();
        let s = Matrix::from_rows(&branches.iter().map(|b| b.obs.clone()).collect::<Vec<_>>());
        let mut a = agent.rollout_actions(&s, rng);
        let follow_h = branches
            .iter()
            .any(|b| b.coverage && b.t >= plan.proposal_steps);
        let a_h = follow_h.then(|| agent.shield_actions(&s, rng));
        for (i, b) in branches.iter().enumerate() {
            if !b.coverage {
                continue;
            }
            if b.t < plan.proposal_steps {
                for j in 0..spec.act_dim {
                    let v = rng.random_range(spec.act_low[j]..=spec.act_high[j]);
                    a.set(i, j, v);
                }
            } else if let Some(ah) = &a_h {
                a.row_mut(i).copy_from_slice(ah.row(i));
            }
        }
        let mut x = Matrix::default();
        x.hcat_into(&s, &a);
        model.predict(&x, rng, &mut pred);
        let mut next_branches = Vec::with_capacity(n);
        for (i, b) in branches.into_iter().enumerate() {
            let p = pred.sample.row(i);
            let mut next: Vec<f32> = (0..o).map(|j| b.obs[j] + p[j]).collect();
            let mut reward = p[o];
            // A prediction beyond anything the plant produced is the model extrapolating; fed
            // to the critics it can start a runaway of Q (measured: issue 16's collapsed runs).
            // Coverage branches start outside the data on purpose and feed no reward critic.
            let finite = next.iter().all(|v| v.is_finite()) && reward.is_finite();
            if finite && !b.coverage {
                match &plan.clip {
                    ModelClip::Off => {}
                    ModelClip::Reward(bounds) => reward = bounds.reward(reward),
                    ModelClip::RewardAndObs(bounds) => {
                        bounds.clamp_obs(&mut next);
                        reward = bounds.reward(reward);
                    }
                }
            }
            let h = h_source.next_h(task, &b.obs, &next, &p[o + 1..], rows);
            if !next.iter().all(|v| v.is_finite())
                || !reward.is_finite()
                || !h.iter().all(|v| v.is_finite())
            {
                continue; // a diverged prediction is dropped, never stored
            }
            let violated = h.iter().any(|&v| v > 0.0);
            let terminal = violated && !plan.through_violations;
            let into = if b.coverage { &mut *cover } else { &mut *virt };
            into.push(&b.obs, a.row(i), reward, &h, &next, terminal);
            stats.transitions += 1;
            stats.coverage_transitions += usize::from(b.coverage);
            if violated {
                stats.violations += 1;
                stats.coverage_violations += usize::from(b.coverage);
            }
            if !terminal {
                next_branches.push(Branch {
                    obs: next,
                    t: b.t + 1,
                    coverage: b.coverage,
                });
            }
        }
        branches = next_branches;
    }
    stats
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::EnsembleConfig;
    use crate::seeds::{Seeds, Stream};
    use tasks::{EpisodeMode, TaskId};

    fn setup(certificate: bool) -> (DrpoAgent, Ensemble, ReplayBuffer) {
        let (agent, mut rng) = crate::agents::drpo::tiny_agent(certificate);
        let model_cfg = EnsembleConfig {
            members: 2,
            elites: 2,
            hidden: 8,
            ..EnsembleConfig::default()
        };
        let model = Ensemble::new(model_cfg, 5, 5, &mut rng);
        let mut real = ReplayBuffer::new(4, 1, 4, 16);
        let s = [0.01, 0.0, 0.0, 0.0];
        real.push(&s, &[0.0], 0.0, &[-0.9, -0.2, -0.9, -0.2], &s, false);
        (agent, model, real)
    }

    /// One rollout call on Cartpole-Move into fresh buffers: its counters, virtual and coverage
    /// buffers.
    fn run(
        agent: &DrpoAgent,
        model: &mut Ensemble,
        real: &ReplayBuffer,
        plan: &RolloutPlan,
        seed: u64,
    ) -> (RolloutStats, ReplayBuffer, ReplayBuffer) {
        let mut task = tasks::make(TaskId::CartpoleMove, EpisodeMode::Train);
        let mut virt = ReplayBuffer::new(4, 1, 4, 64);
        let mut cover = ReplayBuffer::new(4, 1, 4, 64);
        let mut rng = Seeds::new(seed).rng(Stream::Rollout);
        let stats = model_rollout(
            agent,
            model,
            task.as_mut(),
            real,
            &mut virt,
            &mut cover,
            plan,
            &mut rng,
        );
        (stats, virt, cover)
    }

    /// The three sources of `h(s')` on real PointGoal transitions: `ObservedDelta`'s model target
    /// is `h(s') − h(s)`, and a rollout given that change back reads exactly the plant's `h(s')`.
    #[test]
    fn the_constraint_of_a_prediction_comes_from_where_the_plan_says() {
        let mut env = tasks::make(TaskId::PointGoal, EpisodeMode::Eval);
        let o = env.spec().obs_dim;
        let mut real = ReplayBuffer::new(o, 2, 1, 16);
        let mut obs = env.reset(5);
        let mut steps = Vec::new();
        for t in 0..6 {
            let step = env.step(&[0.05, if t % 2 == 0 { 1.0 } else { -0.5 }]);
            real.push(&obs, &[0.05, 0.0], step.reward, &step.h, &step.obs, false);
            steps.push((obs.clone(), step.clone()));
            obs = step.obs;
        }
        let (_, y) = model_data(&real, 2, 1, HSource::ObservedDelta, env.as_ref());
        let (_, y_learned) = model_data(&real, 2, 1, HSource::Learned, env.as_ref());
        let (_, y_obs) = model_data(&real, 2, 1, HSource::PredictedObs, env.as_ref());
        assert_eq!(
            (y.cols(), y_learned.cols(), y_obs.cols()),
            (o + 2, o + 2, o + 1)
        );
        for (i, (s, step)) in steps.iter().enumerate() {
            let h0 = env.observed_constraint(s).unwrap()[0];
            assert_eq!(y.get(i, o + 1), step.h[0] - h0);
            assert_eq!(y_learned.get(i, o + 1), step.h[0]);
            let dh = [y.get(i, o + 1)];
            let back = HSource::ObservedDelta.next_h(env.as_ref(), s, &step.obs, &dh, 1)[0];
            assert!((back - step.h[0]).abs() < 1e-6, "{back} vs {}", step.h[0]);
            assert_eq!(
                HSource::Learned.next_h(env.as_ref(), s, &step.obs, &[0.25], 1),
                [0.25]
            );
            let read = HSource::PredictedObs.next_h(env.as_ref(), s, &step.obs, &[], 1)[0];
            assert!((read - step.h[0]).abs() < 1e-5, "{read} vs {}", step.h[0]);
        }
        // a lidar that sees nothing reads −∞; the base is floored
        let blind = vec![0.0f32; o];
        assert_eq!(observed_base(env.as_ref(), &blind, 1), [H_FLOOR]);
    }

    /// Half the starts come from the coverage set (states not in the real buffer), the other half
    /// from the buffer; the first (proposal) actions stay in the action box; with the
    /// certificate off (MBPO) there is no coverage.
    #[test]
    fn coverage_starts_come_from_the_coverage_set_and_only_with_a_certificate() {
        let plan = RolloutPlan {
            starts: 8,
            horizon: 1,
            coverage_share: 0.5,
            proposal_steps: 1,
            coverage_from: CoverageFrom::CoverageSet,
            h_source: HSource::PredictedObs,
            clip: ModelClip::Off,
            through_violations: false,
        };
        assert_eq!(plan.coverage_starts(), 4);
        for certificate in [true, false] {
            let (agent, mut model, real) = setup(certificate);
            let (stats, virt, cover) = run(&agent, &mut model, &real, &plan, 1);
            assert_eq!(cover.len(), stats.coverage_transitions);
            assert_eq!(virt.len(), stats.transitions - stats.coverage_transitions);
            let all = virt.all().concat(&cover.all());
            let from_real = (0..all.n)
                .filter(|&i| all.obs[4 * i..4 * i + 4] == [0.01, 0.0, 0.0, 0.0])
                .count();
            assert!(all.act.iter().all(|a| (-1.0..=1.0).contains(a)));
            if certificate {
                assert_eq!(stats.transitions, 8);
                assert_eq!((from_real, stats.coverage_transitions), (4, 4));
                // the four stress starts are four different states
                let mut xs: Vec<f32> = (0..all.n).map(|i| all.obs[4 * i]).collect();
                xs.sort_by(f32::total_cmp);
                xs.dedup();
                assert_eq!(xs.len(), 5, "{xs:?}");
            } else {
                assert_eq!((from_real, stats.coverage_transitions), (8, 0));
            }
        }
    }

    /// `coverage_from_real`: the coverage branches start at real states too (all eight starts
    /// are the buffer's one state), still go to the coverage buffer, and their first actions are
    /// the uniform proposal, not the policy's.
    #[test]
    fn coverage_branches_can_start_at_real_states() {
        let plan = RolloutPlan {
            starts: 8,
            horizon: 1,
            coverage_share: 0.5,
            proposal_steps: 1,
            coverage_from: CoverageFrom::of(false, true),
            h_source: HSource::PredictedObs,
            clip: ModelClip::Off,
            through_violations: false,
        };
        assert_eq!(plan.coverage_from, CoverageFrom::RealStates);
        assert_eq!(CoverageFrom::of(true, false), CoverageFrom::StressSet);
        assert_eq!(CoverageFrom::of(false, false), CoverageFrom::CoverageSet);
        let (agent, mut model, real) = setup(true);
        let (stats, virt, cover) = run(&agent, &mut model, &real, &plan, 1);
        assert_eq!((stats.transitions, stats.coverage_transitions), (8, 4));
        let (v, c) = (virt.all(), cover.all());
        let at_real = |b: &crate::buffer::Batch| {
            (0..b.n).all(|i| b.obs[4 * i..4 * i + 4] == [0.01, 0.0, 0.0, 0.0])
        };
        assert!(at_real(&v) && at_real(&c) && c.n == 4);
        // Four uniform proposals in [-1, 1]: four different actions.
        let mut acts = c.act.clone();
        acts.sort_by(f32::total_cmp);
        acts.dedup();
        assert_eq!(acts.len(), 4, "{acts:?}");
    }

    /// With the data bounds set, every stored prediction's reward and next observation lie in the
    /// real buffer's ranges (here one transition: exactly its values); without, the untrained
    /// model's predictions pass as they are.
    #[test]
    fn predictions_are_clamped_into_the_real_buffers_ranges() {
        // (clip, reward only) → (every reward at the data's, every next observation at it)
        for (clip, reward_only, want) in [
            (true, false, (true, true)),
            (true, true, (true, false)),
            (false, false, (false, false)),
        ] {
            let (agent, mut model, real) = setup(false);
            let plan = RolloutPlan {
                starts: 6,
                horizon: 2,
                coverage_share: 0.0,
                proposal_steps: 0,
                coverage_from: CoverageFrom::CoverageSet,
                h_source: HSource::PredictedObs,
                clip: ModelClip::of(clip && !reward_only, clip && reward_only, &real),
                through_violations: false,
            };
            let (stats, virt, _) = run(&agent, &mut model, &real, &plan, 3);
            assert!(stats.transitions >= 6);
            let all = virt.all();
            let rewards = (0..all.n).all(|i| all.reward[i] == 0.0);
            let next = (0..all.n).all(|i| all.next_obs[4 * i..4 * i + 4] == [0.01, 0.0, 0.0, 0.0]);
            assert_eq!(
                (rewards, next),
                want,
                "clip {clip}, reward only {reward_only}"
            );
        }
        let b = ReplayBuffer::new(2, 1, 1, 4).bounds();
        assert_eq!(b, None);
    }

    /// A branch ends at its first predicted violation, stored as terminal; with
    /// `through_violations` it goes on to the horizon and nothing is terminal. (An untrained
    /// model that predicts `h` itself: about half its rows come out positive.)
    #[test]
    fn branches_stop_at_a_violation_unless_told_to_go_through() {
        for through in [false, true] {
            let (agent, _, real) = setup(true);
            let mut rng = Seeds::new(4).rng(Stream::Model);
            let cfg = EnsembleConfig {
                members: 2,
                elites: 2,
                hidden: 8,
                ..EnsembleConfig::default()
            };
            // inputs obs 4 + act 1; outputs Δs 4, r, h 4
            let mut model = Ensemble::new(cfg, 5, 9, &mut rng);
            let plan = RolloutPlan {
                starts: 6,
                horizon: 3,
                coverage_share: 0.0,
                proposal_steps: 0,
                coverage_from: CoverageFrom::CoverageSet,
                h_source: HSource::Learned,
                clip: ModelClip::Off,
                through_violations: through,
            };
            let (stats, virt, _) = run(&agent, &mut model, &real, &plan, 5);
            let all = virt.all();
            let violated: Vec<bool> = (0..all.n)
                .map(|i| all.h[4 * i..4 * i + 4].iter().any(|&v| v > 0.0))
                .collect();
            let terminal: Vec<bool> = all.terminal.iter().map(|&t| t > 0.0).collect();
            assert_eq!(all.n, stats.transitions);
            assert_eq!(stats.violations, violated.iter().filter(|&&v| v).count());
            assert!(stats.violations > 0, "no violation to test with");
            if through {
                assert_eq!(stats.transitions, 6 * 3);
                assert!(terminal.iter().all(|&t| !t));
            } else {
                assert!(stats.transitions < 6 * 3);
                assert_eq!(terminal, violated);
            }
        }
    }
}
