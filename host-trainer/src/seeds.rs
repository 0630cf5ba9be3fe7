//! One master seed, separate random streams (CleanRL's "seed once", made explicit).
//!
//! Every consumer of randomness gets its own ChaCha8 stream derived from the master seed and a
//! fixed stream id, so adding draws in one place never shifts another (e.g. evaluation draws do
//! not change training). Generators are serde-serialisable, so a checkpoint resumes every stream
//! exactly where it stopped.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The random generator used everywhere in the trainer.
pub type Rng = ChaCha8Rng;

/// Stream ids: one per consumer. Never renumber (it changes every run).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u64)]
pub enum Stream {
    /// Network initialisation.
    Init = 1,
    /// Real-environment reset seeds.
    Env = 2,
    /// Action sampling (policy noise, warm-up actions).
    Act = 3,
    /// Replay sampling and update noise (ε, reparameterisation, critic choice).
    Update = 4,
    /// Model fitting (minibatches, holdout split).
    Model = 5,
    /// Model rollouts (start states, elite choice, transition noise).
    Rollout = 6,
    /// Evaluation episode seeds.
    Eval = 7,
}

/// Hands out the independent streams of one run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Seeds {
    /// The master seed.
    pub seed: u64,
}

impl Seeds {
    /// Streams derived from `seed`.
    pub fn new(seed: u64) -> Seeds {
        Seeds { seed }
    }

    /// A fresh generator for `stream` (same seed and stream: same numbers).
    pub fn rng(&self, stream: Stream) -> Rng {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(stream as u64);
        rng
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng as _;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let s = Seeds::new(7);
        let a: u64 = s.rng(Stream::Env).random();
        let b: u64 = s.rng(Stream::Env).random();
        let c: u64 = s.rng(Stream::Act).random();
        let d: u64 = Seeds::new(8).rng(Stream::Env).random();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_ne!(a, d);
    }

    #[test]
    fn generator_state_survives_serde() {
        let mut r = Seeds::new(1).rng(Stream::Update);
        let _: u64 = r.random();
        let bytes = postcard::to_allocvec(&r).unwrap();
        let mut back: Rng = postcard::from_bytes(&bytes).unwrap();
        assert_eq!(r.random::<u64>(), back.random::<u64>());
    }
}
