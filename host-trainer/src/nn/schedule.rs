//! Learning-rate schedules.

use serde::{Deserialize, Serialize};

/// Cosine annealing from `lr0` at step 0 to `lr_min` at step `steps` (PyTorch `CosineAnnealingLR` with
/// `T_max = steps`, `eta_min = lr_min`, closed form), held at `lr_min` afterwards.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CosineSchedule {
    /// Rate at step 0.
    pub lr0: f32,
    /// Rate at and after `steps`.
    pub lr_min: f32,
    /// Annealing length in optimiser steps.
    pub steps: u64,
}

impl CosineSchedule {
    /// Learning rate for optimiser step `t` (0-based).
    pub fn lr(&self, t: u64) -> f32 {
        if self.steps == 0 || t >= self.steps {
            return self.lr_min;
        }
        let progress = t as f64 / self.steps as f64;
        let (lr0, lr_min) = (f64::from(self.lr0), f64::from(self.lr_min));
        (lr_min + 0.5 * (lr0 - lr_min) * (1.0 + (std::f64::consts::PI * progress).cos())) as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_and_midpoint() {
        let s = CosineSchedule {
            lr0: 3e-4,
            lr_min: 8e-5,
            steps: 1000,
        };
        assert_eq!(s.lr(0), 3e-4);
        assert_eq!(s.lr(1000), 8e-5);
        assert_eq!(s.lr(5000), 8e-5);
        assert!((s.lr(500) - 1.9e-4).abs() < 1e-9);
        assert!(s.lr(100) > s.lr(200), "monotone decreasing");
    }
}
