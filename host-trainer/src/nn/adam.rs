//! Adam, with PyTorch `torch.optim.Adam` semantics.
//!
//! Weight decay is **L2 added to the gradient** (`g ← g + wd·p`, then the Adam moments), exactly as
//! `torch.optim.Adam(weight_decay=...)` and therefore the authors' code; this is not AdamW's decoupled decay.

use serde::{Deserialize, Serialize};

/// Adam hyper-parameters. `lr` may be changed between steps (schedules).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdamConfig {
    /// Learning rate.
    pub lr: f32,
    /// First-moment decay.
    pub beta1: f32,
    /// Second-moment decay.
    pub beta2: f32,
    /// Added to the bias-corrected root of the second moment.
    pub eps: f32,
    /// L2 penalty coefficient added to the gradient.
    pub weight_decay: f32,
}

impl Default for AdamConfig {
    /// PyTorch's defaults: lr 1e-3, betas (0.9, 0.999), eps 1e-8, no weight decay.
    fn default() -> Self {
        AdamConfig {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
        }
    }
}

impl AdamConfig {
    /// Defaults with the given learning rate and weight decay.
    pub fn new(lr: f32, weight_decay: f32) -> Self {
        AdamConfig {
            lr,
            weight_decay,
            ..Self::default()
        }
    }
}

/// Adam state over one parameter set (a list of flat tensors, always passed in the same order).
/// Moments are allocated on the first step. Serialisable, so a resumed run continues bit-exactly.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Adam {
    /// Hyper-parameters; set `config.lr` before a step to follow a schedule.
    pub config: AdamConfig,
    step: u64,
    m: Vec<Vec<f32>>,
    v: Vec<Vec<f32>>,
}

impl Adam {
    /// A fresh optimiser (step 0).
    pub fn new(config: AdamConfig) -> Self {
        Adam {
            config,
            step: 0,
            m: Vec::new(),
            v: Vec::new(),
        }
    }

    /// Number of steps taken.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// The first- and second-moment tensors (diagnostics, e.g. counting subnormals).
    pub fn moments(&self) -> impl Iterator<Item = &[f32]> {
        self.m.iter().chain(&self.v).map(Vec::as_slice)
    }

    /// Sets the learning rate for the following steps.
    pub fn set_lr(&mut self, lr: f32) {
        self.config.lr = lr;
    }

    /// One update of `params` from `grads` (same tensor order and lengths as every previous step).
    ///
    /// Per element, as PyTorch's single-tensor Adam: `g += wd·p; m = β1·m + (1−β1)·g;
    /// v = β2·v + (1−β2)·g²; p −= (lr / (1−β1ᵗ)) · m / (√v / √(1−β2ᵗ) + eps)`, with the bias
    /// corrections computed in f64 as Python floats are.
    ///
    /// # Panics
    /// If the shapes differ from the previous steps or between `params` and `grads`.
    pub fn step(&mut self, params: &mut [&mut [f32]], grads: &[&[f32]]) {
        assert_eq!(
            params.len(),
            grads.len(),
            "Adam::step: {} parameter tensors but {} gradients",
            params.len(),
            grads.len()
        );
        if self.m.is_empty() {
            self.m = grads.iter().map(|g| vec![0.0; g.len()]).collect();
            self.v = self.m.clone();
        }
        assert_eq!(
            self.m.len(),
            params.len(),
            "Adam::step: parameter set changed"
        );
        self.step += 1;
        let c = self.config;
        let t = self.step as f64;
        let bc1 = 1.0 - f64::from(c.beta1).powf(t);
        let bc2_sqrt = (1.0 - f64::from(c.beta2).powf(t)).sqrt();
        let step_size = (f64::from(c.lr) / bc1) as f32;
        let bc2_sqrt = bc2_sqrt as f32;
        let (b1, b2, wd, eps) = (c.beta1, c.beta2, c.weight_decay, c.eps);
        for (i, (p, g)) in params.iter_mut().zip(grads).enumerate() {
            let (m, v) = (&mut self.m[i], &mut self.v[i]);
            assert!(
                p.len() == g.len() && m.len() == g.len(),
                "Adam::step: tensor {i} changed length"
            );
            for (((p, &g), m), v) in p.iter_mut().zip(*g).zip(m.iter_mut()).zip(v.iter_mut()) {
                let g = g + wd * *p;
                *m = b1 * *m + (1.0 - b1) * g;
                *v = b2 * *v + (1.0 - b2) * g * g;
                *p -= step_size * *m / (v.sqrt() / bc2_sqrt + eps);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two steps by hand (lr 0.1, wd 0.1, p = 1, g = 0.5 then −0.25):
    /// step 1: g' = 0.6, m = 0.06, v = 3.6e-4, bc1 = 0.1, bc2 = 1e-3 → p = 1 − 1.0·0.06/(0.6 + 1e-8) = 0.9000000017;
    /// step 2: g' = −0.25 + 0.09 = −0.16, m = 0.054 − 0.016 = 0.038, v = 3.5964e-4 + 2.56e-5 = 3.8524e-4,
    /// bc1 = 0.19, bc2 = 1.999e-3 → p = 0.9 − (0.1/0.19)·0.038/√(3.8524e-4/1.999e-3) = 0.8544414.
    #[test]
    fn two_steps_match_hand_computation() {
        let mut adam = Adam::new(AdamConfig::new(0.1, 0.1));
        let mut p = [1.0f32];
        adam.step(&mut [&mut p], &[&[0.5]]);
        assert!((p[0] - 0.9).abs() < 1e-7, "{}", p[0]);
        adam.step(&mut [&mut p], &[&[-0.25]]);
        assert!((p[0] - 0.854_441_4).abs() < 2e-7, "{}", p[0]);
        assert_eq!(adam.steps(), 2);
    }

    #[test]
    fn serde_resume_is_bit_exact() {
        let mut a = Adam::new(AdamConfig::new(1e-3, 1e-4));
        let mut p = [0.3f32, -0.7, 1.1];
        a.step(&mut [&mut p], &[&[0.1, 0.2, -0.3]]);
        let mut b: Adam = serde_json::from_str(&serde_json::to_string(&a).unwrap()).unwrap();
        let mut q = p;
        a.step(&mut [&mut p], &[&[0.05, -0.2, 0.3]]);
        b.step(&mut [&mut q], &[&[0.05, -0.2, 0.3]]);
        assert_eq!(p, q);
        assert_eq!(a, b);
    }

    #[test]
    #[should_panic(expected = "parameter set changed")]
    fn rejects_a_different_parameter_set() {
        let mut a = Adam::new(AdamConfig::default());
        let (mut p, mut q) = ([0.0f32], [0.0f32]);
        a.step(&mut [&mut p], &[&[1.0]]);
        a.step(&mut [&mut p, &mut q], &[&[1.0], &[1.0]]);
    }
}
