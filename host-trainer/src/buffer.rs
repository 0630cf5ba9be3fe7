//! Replay buffers: the real buffer (environment transitions) and the virtual buffer (model
//! rollouts), and the mixed batches (`real_ratio` real, the rest virtual) every update draws.
//!
//! Storage is flat row-major `f32` (one row per transition), a ring that overwrites the oldest
//! transition when full. `h` is the constraint vector of the NEXT state `s'` (what the
//! reachability target needs), stored raw; scaling happens in the agent.

use crate::seeds::Rng;
use rand::Rng as _;
use serde::{Deserialize, Serialize};

/// A ring buffer of transitions `(s, a, r, h(s'), s', terminal)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReplayBuffer {
    obs_dim: usize,
    act_dim: usize,
    rows: usize,
    capacity: usize,
    len: usize,
    next: usize,
    obs: Vec<f32>,
    act: Vec<f32>,
    reward: Vec<f32>,
    h: Vec<f32>,
    next_obs: Vec<f32>,
    terminal: Vec<f32>,
}

/// What the real buffer holds, as ranges ([`ReplayBuffer::bounds`]).
#[derive(Clone, Debug, PartialEq)]
pub struct DataBounds {
    /// Least and greatest reward.
    pub reward: (f32, f32),
    /// Per observation component, the least value.
    pub obs_lo: Vec<f32>,
    /// Per observation component, the greatest value.
    pub obs_hi: Vec<f32>,
}

impl DataBounds {
    /// `r` clamped into the reward range.
    pub fn reward(&self, r: f32) -> f32 {
        r.clamp(self.reward.0, self.reward.1)
    }

    /// Every component of `obs` clamped into its range.
    pub fn clamp_obs(&self, obs: &mut [f32]) {
        for ((v, &l), &h) in obs.iter_mut().zip(&self.obs_lo).zip(&self.obs_hi) {
            *v = v.clamp(l, h);
        }
    }
}

/// A batch of transitions, flat row-major; `terminal` is 1.0 or 0.0.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Batch {
    /// Number of transitions.
    pub n: usize,
    /// `n × obs_dim`.
    pub obs: Vec<f32>,
    /// `n × act_dim`.
    pub act: Vec<f32>,
    /// `n`.
    pub reward: Vec<f32>,
    /// `n × rows`: constraint of the next state.
    pub h: Vec<f32>,
    /// `n × obs_dim`.
    pub next_obs: Vec<f32>,
    /// `n`: 1.0 where `s'` is terminal.
    pub terminal: Vec<f32>,
}

impl Batch {
    fn with_capacity(n: usize, o: usize, a: usize, r: usize) -> Batch {
        Batch {
            n: 0,
            obs: Vec::with_capacity(n * o),
            act: Vec::with_capacity(n * a),
            reward: Vec::with_capacity(n),
            h: Vec::with_capacity(n * r),
            next_obs: Vec::with_capacity(n * o),
            terminal: Vec::with_capacity(n),
        }
    }
}

impl Batch {
    /// `self`'s rows followed by `other`'s.
    pub fn concat(&self, other: &Batch) -> Batch {
        let join = |a: &[f32], b: &[f32]| [a, b].concat();
        Batch {
            n: self.n + other.n,
            obs: join(&self.obs, &other.obs),
            act: join(&self.act, &other.act),
            reward: join(&self.reward, &other.reward),
            h: join(&self.h, &other.h),
            next_obs: join(&self.next_obs, &other.next_obs),
            terminal: join(&self.terminal, &other.terminal),
        }
    }
}

impl ReplayBuffer {
    /// An empty buffer for the given dimensions.
    pub fn new(obs_dim: usize, act_dim: usize, rows: usize, capacity: usize) -> ReplayBuffer {
        assert!(capacity > 0, "replay capacity must be at least 1");
        ReplayBuffer {
            obs_dim,
            act_dim,
            rows,
            capacity,
            len: 0,
            next: 0,
            obs: Vec::new(),
            act: Vec::new(),
            reward: Vec::new(),
            h: Vec::new(),
            next_obs: Vec::new(),
            terminal: Vec::new(),
        }
    }

    /// Transitions stored.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Store one transition (overwrites the oldest when full).
    ///
    /// # Panics
    /// On a slice of the wrong length (a programming error, not input).
    pub fn push(
        &mut self,
        obs: &[f32],
        act: &[f32],
        reward: f32,
        h: &[f32],
        next_obs: &[f32],
        terminal: bool,
    ) {
        assert_eq!(obs.len(), self.obs_dim, "obs length");
        assert_eq!(act.len(), self.act_dim, "action length");
        assert_eq!(h.len(), self.rows, "constraint rows");
        assert_eq!(next_obs.len(), self.obs_dim, "next obs length");
        let t = if terminal { 1.0 } else { 0.0 };
        if self.len < self.capacity {
            self.obs.extend_from_slice(obs);
            self.act.extend_from_slice(act);
            self.reward.push(reward);
            self.h.extend_from_slice(h);
            self.next_obs.extend_from_slice(next_obs);
            self.terminal.push(t);
            self.len += 1;
        } else {
            let i = self.next;
            let (o, a, r) = (self.obs_dim, self.act_dim, self.rows);
            self.obs[i * o..(i + 1) * o].copy_from_slice(obs);
            self.act[i * a..(i + 1) * a].copy_from_slice(act);
            self.reward[i] = reward;
            self.h[i * r..(i + 1) * r].copy_from_slice(h);
            self.next_obs[i * o..(i + 1) * o].copy_from_slice(next_obs);
            self.terminal[i] = t;
        }
        self.next = (self.next + 1) % self.capacity;
    }

    /// The least and the greatest stored reward (`(0, 0)` when empty; SMBPO's penalty).
    pub fn reward_range(&self) -> (f32, f32) {
        let r = &self.reward[..self.len];
        if r.is_empty() {
            return (0.0, 0.0);
        }
        r.iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| {
                (lo.min(v), hi.max(v))
            })
    }

    /// The range of what the plant produced: the least and greatest stored reward and, per
    /// observation component, over both `s` and `s'` (`None` when empty). Model rollouts clamp
    /// their predictions into it (`TrainConfig::model_clip`).
    pub fn bounds(&self) -> Option<DataBounds> {
        if self.len == 0 {
            return None;
        }
        let (lo, hi) = self.reward_range();
        let o = self.obs_dim;
        let mut obs_lo = vec![f32::INFINITY; o];
        let mut obs_hi = vec![f32::NEG_INFINITY; o];
        for row in self.obs[..self.len * o]
            .chunks_exact(o)
            .chain(self.next_obs[..self.len * o].chunks_exact(o))
        {
            for ((l, h), &v) in obs_lo.iter_mut().zip(obs_hi.iter_mut()).zip(row) {
                *l = l.min(v);
                *h = h.max(v);
            }
        }
        Some(DataBounds {
            reward: (lo, hi),
            obs_lo,
            obs_hi,
        })
    }

    /// Observation `i` (insertion order is not kept once the ring wraps).
    pub fn obs_at(&self, i: usize) -> &[f32] {
        &self.obs[i * self.obs_dim..(i + 1) * self.obs_dim]
    }

    fn append_to(&self, i: usize, b: &mut Batch) {
        let (o, a, r) = (self.obs_dim, self.act_dim, self.rows);
        b.obs.extend_from_slice(&self.obs[i * o..(i + 1) * o]);
        b.act.extend_from_slice(&self.act[i * a..(i + 1) * a]);
        b.reward.push(self.reward[i]);
        b.h.extend_from_slice(&self.h[i * r..(i + 1) * r]);
        b.next_obs
            .extend_from_slice(&self.next_obs[i * o..(i + 1) * o]);
        b.terminal.push(self.terminal[i]);
        b.n += 1;
    }

    /// `n` transitions drawn uniformly with replacement.
    pub fn sample(&self, n: usize, rng: &mut Rng) -> Batch {
        let mut b = Batch::with_capacity(n, self.obs_dim, self.act_dim, self.rows);
        if self.len == 0 {
            return b;
        }
        for _ in 0..n {
            let i = rng.random_range(0..self.len);
            self.append_to(i, &mut b);
        }
        b
    }

    /// The whole buffer as one batch (model fitting).
    pub fn all(&self) -> Batch {
        let mut b = Batch::with_capacity(self.len, self.obs_dim, self.act_dim, self.rows);
        for i in 0..self.len {
            self.append_to(i, &mut b);
        }
        b
    }
}

/// A batch of `n`: `round(n · real_ratio)` from `real`, the rest from `virtual_`; all real while
/// the virtual buffer is empty.
pub fn sample_mixed(
    real: &ReplayBuffer,
    virtual_: &ReplayBuffer,
    n: usize,
    real_ratio: f32,
    rng: &mut Rng,
) -> Batch {
    let n_real = if virtual_.is_empty() {
        n
    } else {
        ((n as f32) * real_ratio).round() as usize
    };
    let mut b = real.sample(n_real, rng);
    if n_real < n {
        let v = virtual_.sample(n - n_real, rng);
        b.obs.extend_from_slice(&v.obs);
        b.act.extend_from_slice(&v.act);
        b.reward.extend_from_slice(&v.reward);
        b.h.extend_from_slice(&v.h);
        b.next_obs.extend_from_slice(&v.next_obs);
        b.terminal.extend_from_slice(&v.terminal);
        b.n += v.n;
    }
    b
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::seeds::{Seeds, Stream};

    fn buf(cap: usize, n: usize) -> ReplayBuffer {
        let mut b = ReplayBuffer::new(2, 1, 1, cap);
        for i in 0..n {
            let x = i as f32;
            b.push(&[x, -x], &[x], x, &[x], &[x + 1.0, 0.0], i % 2 == 1);
        }
        b
    }

    #[test]
    fn ring_overwrites_oldest() {
        let b = buf(3, 5);
        assert_eq!(b.len(), 3);
        // slots: 0 <- 3, 1 <- 4, 2 <- 2
        assert_eq!(b.obs_at(0), &[3.0, -3.0]);
        assert_eq!(b.obs_at(1), &[4.0, -4.0]);
        assert_eq!(b.obs_at(2), &[2.0, -2.0]);
        let all = b.all();
        assert_eq!(all.terminal, vec![1.0, 0.0, 0.0]);
        assert_eq!(all.next_obs, vec![4.0, 0.0, 5.0, 0.0, 3.0, 0.0]);
    }

    #[test]
    fn mixed_batch_splits_by_ratio() {
        let real = buf(10, 10);
        let mut virt = ReplayBuffer::new(2, 1, 1, 10);
        for _ in 0..5 {
            virt.push(&[100.0, 0.0], &[0.0], -1.0, &[0.0], &[0.0, 0.0], false);
        }
        let mut rng = Seeds::new(0).rng(Stream::Update);
        let b = sample_mixed(&real, &virt, 20, 0.1, &mut rng);
        assert_eq!(b.n, 20);
        assert_eq!(b.reward.iter().filter(|&&r| r == -1.0).count(), 18);
        let b = sample_mixed(&real, &ReplayBuffer::new(2, 1, 1, 4), 20, 0.1, &mut rng);
        assert_eq!(b.reward.iter().filter(|&&r| r >= 0.0).count(), 20);
    }
}
