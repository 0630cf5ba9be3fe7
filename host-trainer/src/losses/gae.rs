//! Generalised advantage estimation (Schulman et al. 2016, "High-Dimensional Continuous Control
//! Using Generalized Advantage Estimation", eq. 16): `δ_t = r_t + γ·V(s_{t+1})·(1 − d_t) −
//! V(s_t)`, `Â_t = Σ_l (γλ)^l δ_{t+l}`, cut at every episode end; the value targets are
//! `Â_t + V(s_t)`. PPO-Lagrangian and CPO estimate both the reward's and the cost's advantage
//! this way.

/// One step of a collected trajectory as GAE sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GaeStep {
    /// Reward (or cost) of the step.
    pub reward: f32,
    /// `V(s_t)`.
    pub value: f32,
    /// `V(s_{t+1})` (0 where `s_{t+1}` is terminal).
    pub next_value: f32,
    /// The trajectory is cut after this step (terminal, truncated or the batch's end).
    pub last: bool,
    /// `s_{t+1}` is terminal (no bootstrap).
    pub terminal: bool,
}

/// Advantages and value targets of a trajectory, in its order.
pub fn gae(steps: &[GaeStep], gamma: f32, lambda: f32) -> (Vec<f32>, Vec<f32>) {
    let mut adv = vec![0.0f32; steps.len()];
    let mut running = 0.0f32;
    for t in (0..steps.len()).rev() {
        let s = steps[t];
        if s.last {
            running = 0.0;
        }
        let boot = if s.terminal { 0.0 } else { s.next_value };
        let delta = s.reward + gamma * boot - s.value;
        running = delta + gamma * lambda * running;
        adv[t] = running;
    }
    let targets = adv.iter().zip(steps).map(|(a, s)| a + s.value).collect();
    (adv, targets)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gae_on_a_hand_example_cut_at_the_episode_end() {
        let st = |reward, value, next_value, last, terminal| GaeStep {
            reward,
            value,
            next_value,
            last,
            terminal,
        };
        // episode 1: two steps, terminal at the end; episode 2: one step, truncated (bootstrap)
        let steps = [
            st(1.0, 0.5, 0.25, false, false),
            st(1.0, 0.25, 9.0, true, true),
            st(0.0, 1.0, 2.0, true, false),
        ];
        let (adv, tgt) = gae(&steps, 0.5, 0.5);
        // δ1 = 1 − 0.25 = 0.75 (terminal); δ0 = 1 + 0.5·0.25 − 0.5 = 0.625; Â0 = 0.625 + 0.25·0.75
        // δ2 = 0 + 0.5·2 − 1 = 0 (own episode)
        assert_eq!(adv, vec![0.8125, 0.75, 0.0]);
        assert_eq!(tgt, vec![1.3125, 1.0, 1.0]);
    }
}
