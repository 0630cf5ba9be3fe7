//! Fully connected layer `y = x Wᵀ + b`, weights stored `[out][in]` as in the bundle format.

use super::matrix::{gemm, Matrix, Op};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// A fully connected layer. `w` is `out x in` row-major (the bundle's `[out][in]` layout), `b` has `out` values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Linear {
    /// Weights, `out x in`.
    pub w: Matrix,
    /// Bias, `out` values.
    pub b: Vec<f32>,
}

/// Parameter gradients of a [`Linear`], same shapes; accumulated by [`Linear::backward`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LinearGrads {
    /// d loss / d w, `out x in` row-major.
    pub w: Vec<f32>,
    /// d loss / d b.
    pub b: Vec<f32>,
}

impl Linear {
    /// PyTorch's default `nn.Linear` initialisation: weights and bias uniform in `±1/sqrt(in)`
    /// (Kaiming-uniform with `a = sqrt(5)`), weights drawn first in row-major order, then the bias.
    pub fn new<R: Rng + ?Sized>(inputs: usize, outputs: usize, rng: &mut R) -> Self {
        let bound = 1.0 / (inputs.max(1) as f32).sqrt();
        Self::uniform(inputs, outputs, bound, bound, rng)
    }

    /// Weights uniform in `±w_bound`, bias uniform in `±b_bound` (a zero bound gives exact zeros
    /// without drawing), e.g. a small last layer.
    pub fn uniform<R: Rng + ?Sized>(
        inputs: usize,
        outputs: usize,
        w_bound: f32,
        b_bound: f32,
        rng: &mut R,
    ) -> Self {
        let mut draw = |bound: f32| {
            if bound > 0.0 {
                rng.random_range(-bound..bound)
            } else {
                0.0
            }
        };
        let w: Vec<f32> = (0..inputs * outputs).map(|_| draw(w_bound)).collect();
        let b: Vec<f32> = (0..outputs).map(|_| draw(b_bound)).collect();
        Linear {
            w: Matrix::from_vec(outputs, inputs, w),
            b,
        }
    }

    /// Xavier-normal (Glorot) weights, `N(0, 2/(in+out))`, and zero bias (the authors' agent
    /// networks), weights drawn in row-major order.
    pub fn xavier_normal<R: Rng + ?Sized>(inputs: usize, outputs: usize, rng: &mut R) -> Self {
        let std = (2.0 / (inputs + outputs).max(1) as f32).sqrt();
        let w: Vec<f32> = (0..inputs * outputs)
            .map(|_| std * super::standard_normal(rng))
            .collect();
        Linear {
            w: Matrix::from_vec(outputs, inputs, w),
            b: vec![0.0; outputs],
        }
    }

    /// Input width.
    pub fn inputs(&self) -> usize {
        self.w.cols()
    }

    /// Output width.
    pub fn outputs(&self) -> usize {
        self.w.rows()
    }

    /// Zeroed gradients of matching shape.
    pub fn zero_grads(&self) -> LinearGrads {
        LinearGrads {
            w: vec![0.0; self.w.as_slice().len()],
            b: vec![0.0; self.b.len()],
        }
    }

    /// `y = x Wᵀ + b` for a `batch x in` input; `y` is resized to `batch x out`.
    ///
    /// # Panics
    /// If `x` has the wrong number of columns.
    pub fn forward(&self, x: &Matrix, y: &mut Matrix) {
        let (n, i, o) = (x.rows(), self.inputs(), self.outputs());
        assert_eq!(
            x.cols(),
            i,
            "Linear::forward: input has {} columns, layer expects {i}",
            x.cols()
        );
        y.resize(n, o);
        // Start from the bias in every row, then accumulate the product onto it (beta = 1).
        for r in 0..n {
            y.row_mut(r).copy_from_slice(&self.b);
        }
        gemm(
            n,
            i,
            o,
            1.0,
            x.as_slice(),
            Op::N,
            self.w.as_slice(),
            Op::T,
            1.0,
            y.as_mut_slice(),
        );
    }

    /// Accumulates `dW += dyᵀ x`, `db += Σ_rows dy` into `grads`.
    pub fn backward_params(&self, x: &Matrix, dy: &Matrix, grads: &mut LinearGrads) {
        let (n, i, o) = (x.rows(), self.inputs(), self.outputs());
        assert_eq!(dy.shape(), (n, o), "Linear::backward: dy shape");
        gemm(
            o,
            n,
            i,
            1.0,
            dy.as_slice(),
            Op::T,
            x.as_slice(),
            Op::N,
            1.0,
            &mut grads.w,
        );
        for r in 0..n {
            grads
                .b
                .iter_mut()
                .zip(dy.row(r))
                .for_each(|(g, &d)| *g += d);
        }
    }

    /// `dx = dy W` (the input gradient), written into `dx` (resized to `batch x in`).
    pub fn backward_input(&self, dy: &Matrix, dx: &mut Matrix) {
        let (n, i, o) = (dy.rows(), self.inputs(), self.outputs());
        assert_eq!(dy.cols(), o, "Linear::backward_input: dy shape");
        dx.resize(n, i);
        gemm(
            n,
            o,
            i,
            1.0,
            dy.as_slice(),
            Op::N,
            self.w.as_slice(),
            Op::N,
            0.0,
            dx.as_mut_slice(),
        );
    }
}

impl LinearGrads {
    /// Sets every gradient to zero.
    pub fn zero(&mut self) {
        self.w.iter_mut().for_each(|g| *g = 0.0);
        self.b.iter_mut().for_each(|g| *g = 0.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// loss = Σ c ⊙ y with fixed random c, so dL/dy = c; checks dW, db, dx by central differences.
    #[test]
    fn backward_matches_central_difference() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut lin = Linear::new(4, 3, &mut rng);
        let x = Matrix::from_vec(5, 4, (0..20).map(|_| rng.random_range(-1.0..1.0)).collect());
        let c = Matrix::from_vec(5, 3, (0..15).map(|_| rng.random_range(-1.0..1.0)).collect());
        let loss = |lin: &Linear, x: &Matrix| -> f64 {
            let mut y = Matrix::default();
            lin.forward(x, &mut y);
            y.as_slice()
                .iter()
                .zip(c.as_slice())
                .map(|(&a, &b)| f64::from(a) * f64::from(b))
                .sum()
        };
        let mut g = lin.zero_grads();
        lin.backward_params(&x, &c, &mut g);
        let mut dx = Matrix::default();
        lin.backward_input(&c, &mut dx);
        let h = 1e-2f32; // the loss is linear in every parameter, so a large step is exact up to rounding
        for k in 0..12 {
            let old = lin.w.as_slice()[k];
            lin.w.as_mut_slice()[k] = old + h;
            let up = loss(&lin, &x);
            lin.w.as_mut_slice()[k] = old - h;
            let down = loss(&lin, &x);
            lin.w.as_mut_slice()[k] = old;
            let fd = (up - down) / (2.0 * f64::from(h));
            assert!((fd - f64::from(g.w[k])).abs() < 1e-4, "dW[{k}]");
        }
        for k in 0..3 {
            let old = lin.b[k];
            lin.b[k] = old + h;
            let up = loss(&lin, &x);
            lin.b[k] = old - h;
            let down = loss(&lin, &x);
            lin.b[k] = old;
            let fd = (up - down) / (2.0 * f64::from(h));
            assert!((fd - f64::from(g.b[k])).abs() < 1e-4, "db[{k}]");
        }
        let mut xp = x.clone();
        for k in 0..20 {
            let old = xp.as_slice()[k];
            xp.as_mut_slice()[k] = old + h;
            let up = loss(&lin, &xp);
            xp.as_mut_slice()[k] = old - h;
            let down = loss(&lin, &xp);
            xp.as_mut_slice()[k] = old;
            let fd = (up - down) / (2.0 * f64::from(h));
            assert!((fd - f64::from(dx.as_slice()[k])).abs() < 1e-4, "dx[{k}]");
        }
    }

    #[test]
    fn pytorch_default_bounds_and_determinism() {
        let mut r1 = ChaCha8Rng::seed_from_u64(7);
        let mut r2 = ChaCha8Rng::seed_from_u64(7);
        let a = Linear::new(16, 8, &mut r1);
        let b = Linear::new(16, 8, &mut r2);
        assert_eq!(a, b);
        let bound = 0.25;
        assert!(a.w.as_slice().iter().chain(&a.b).all(|v| v.abs() < bound));
        assert!(
            a.w.as_slice().iter().any(|v| v.abs() > 0.2),
            "spread over the range"
        );
    }

    #[test]
    fn forward_is_x_wt_plus_b() {
        let lin = Linear {
            w: Matrix::from_rows(&[[1.0, 2.0], [0.0, -1.0], [3.0, 0.5]]),
            b: vec![0.5, 0.0, -1.0],
        };
        let x = Matrix::from_rows(&[[1.0, 1.0], [2.0, -2.0]]);
        let mut y = Matrix::default();
        lin.forward(&x, &mut y);
        assert_eq!(y.as_slice(), &[3.5, -1.0, 2.5, -1.5, 2.0, 4.0]);
    }
}
