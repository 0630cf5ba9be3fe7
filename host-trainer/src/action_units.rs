//! The action as the critics see it: each component mapped from the task's box `[low, high]`
//! to `[-1, 1]`, `a_n = (a − mid) / half`, the units the policies' `tanh` squash works in.
//!
//! Why: the point robot's forward command acts over `±0.05` (its motor's force clamp) while its
//! yaw command spans `±1` and the observation's components are of order 1. Fed raw, the forward
//! command moved the critics' first layer 20× less than any other input: to learn how much
//! braking or accelerating changes the future, a critic had to grow 20× larger weights on that
//! column against its weight decay, and the certificate stayed flat in it
//! (`z_beta(s, brake)` and `z_beta(s, full forward)` within 0.02 of each other at 1.2 m/s in
//! front of a hazard). In box units every input starts on the same footing.
//!
//! On a `[-1, 1]` box (Cartpole-Move, the quadrotor, the car) the map is the identity and
//! [`ActionUnits::is_identity`] skips it, so those tasks' runs and bundles are bit-for-bit what
//! they were. The exported DRC keeps taking raw actions: [`ActionUnits::fold_into`] moves the map
//! into its first layer, so bundles and every reader of them are unchanged.

use crate::nn::{Linear, Matrix};

/// The affine map from the task's action box to `[-1, 1]`, per component.
#[derive(Clone, Debug, PartialEq)]
pub struct ActionUnits {
    mid: Vec<f32>,
    inv_half: Vec<f32>,
}

impl ActionUnits {
    /// The map of the box `[low, high]` (`mid = (low + high) / 2`, `half = (high − low) / 2`).
    pub fn of_box(low: &[f32], high: &[f32]) -> ActionUnits {
        let (mid, inv_half) = low
            .iter()
            .zip(high)
            .map(|(&l, &h)| ((l + h) * 0.5, 1.0 / ((h - l) * 0.5)))
            .unzip();
        ActionUnits { mid, inv_half }
    }

    /// Whether the box is `[-1, 1]` in every component (the map changes no bit).
    pub fn is_identity(&self) -> bool {
        self.mid.iter().all(|&m| m == 0.0) && self.inv_half.iter().all(|&s| s == 1.0)
    }

    /// `batch × act_dim` actions in box units.
    pub fn to_units(&self, act: &Matrix) -> Matrix {
        let mut out = act.clone();
        if self.is_identity() {
            return out;
        }
        let dim = self.mid.len();
        for (k, v) in out.as_mut_slice().iter_mut().enumerate() {
            let j = k % dim;
            *v = (*v - self.mid[j]) * self.inv_half[j];
        }
        out
    }

    /// Chain rule back to raw actions: `∂/∂a = ∂/∂a_n · (1 / half)`, in place on a
    /// `batch × act_dim` gradient.
    pub fn chain(&self, d_units: &mut Matrix) {
        if self.is_identity() {
            return;
        }
        let dim = self.inv_half.len();
        for (k, v) in d_units.as_mut_slice().iter_mut().enumerate() {
            *v *= self.inv_half[k % dim];
        }
    }

    /// Fold the map into a first layer whose inputs are `[s, a_n]` (the action's columns from
    /// `obs_dim` on), so that it takes `[s, a]` raw: `W_a ← W_a / half`,
    /// `b ← b − W_a · mid / half`.
    pub fn fold_into(&self, layer: &mut Linear, obs_dim: usize) {
        if self.is_identity() {
            return;
        }
        for r in 0..layer.w.rows() {
            let mut shift = 0.0f32;
            for (j, (&m, &s)) in self.mid.iter().zip(&self.inv_half).enumerate() {
                let w = layer.w.get(r, obs_dim + j) * s;
                layer.w.set(r, obs_dim + j, w);
                shift += w * m;
            }
            layer.b[r] -= shift;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::seeds::{Seeds, Stream};
    use rand::Rng as _;

    #[test]
    fn a_unit_box_changes_nothing_and_the_point_box_maps_its_ends_to_minus_and_plus_one() {
        let unit = ActionUnits::of_box(&[-1.0, -1.0], &[1.0, 1.0]);
        assert!(unit.is_identity());
        let a = Matrix::from_vec(1, 2, vec![-0.0, 0.7]);
        assert_eq!(
            unit.to_units(&a)
                .as_slice()
                .iter()
                .map(|v| v.to_bits())
                .collect::<Vec<_>>(),
            a.as_slice().iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
        let point = ActionUnits::of_box(&[-0.05, -1.0], &[0.05, 1.0]);
        assert!(!point.is_identity());
        let ends = Matrix::from_vec(2, 2, vec![-0.05, -1.0, 0.05, 0.5]);
        let u = point.to_units(&ends);
        for (got, want) in u.as_slice().iter().zip([-1.0, -1.0, 1.0, 0.5]) {
            assert!((got - want).abs() < 1e-6, "{got} vs {want}");
        }
        let mut d = Matrix::from_vec(1, 2, vec![1.0, 1.0]);
        point.chain(&mut d);
        assert!((d.get(0, 0) - 20.0).abs() < 1e-4 && d.get(0, 1) == 1.0);
    }

    /// The folded layer on raw `[s, a]` computes what the layer computes on `[s, a_n]`, for an
    /// off-centre box (a non-zero `mid` exercises the bias shift).
    #[test]
    fn the_folded_layer_takes_raw_actions() {
        let mut rng = Seeds::new(3).rng(Stream::Init);
        let (obs_dim, act_dim, out) = (3, 2, 4);
        let units = ActionUnits::of_box(&[0.0, -0.05], &[2.0, 0.15]);
        let layer = Linear::new(obs_dim + act_dim, out, &mut rng);
        let mut folded = layer.clone();
        units.fold_into(&mut folded, obs_dim);
        for _ in 0..5 {
            let s: Vec<f32> = (0..obs_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
            let a = Matrix::from_vec(
                1,
                act_dim,
                vec![rng.random_range(0.0..2.0), rng.random_range(-0.05..0.15)],
            );
            let a_n = units.to_units(&a);
            let x_n: Vec<f32> = s.iter().chain(a_n.as_slice()).copied().collect();
            let x: Vec<f32> = s.iter().chain(a.as_slice()).copied().collect();
            for r in 0..out {
                let y = |l: &Linear, x: &[f32]| {
                    l.b[r] + (0..x.len()).map(|c| l.w.get(r, c) * x[c]).sum::<f32>()
                };
                let (want, got) = (y(&layer, &x_n), y(&folded, &x));
                assert!((want - got).abs() < 1e-5, "row {r}: {want} vs {got}");
            }
        }
    }
}
