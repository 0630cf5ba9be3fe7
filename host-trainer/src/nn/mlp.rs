//! Multi-layer perceptron: a stack of [`Linear`] layers, each followed by its [`Activation`].

use super::activation::Activation;
use super::linear::{Linear, LinearGrads};
use super::matrix::Matrix;
use super::params;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// An MLP. `layers[l]` is followed by `activations[l]`; the last activation is usually `Identity`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Mlp {
    /// The layers, input first.
    pub layers: Vec<Linear>,
    /// One activation per layer.
    pub activations: Vec<Activation>,
}

/// What a forward pass keeps for the backward pass, plus the backward's scratch buffers.
///
/// One cache per (network, use): e.g. the critic evaluated at the buffer's actions and at the policy's
/// actions needs two caches. Buffers keep their allocation between calls.
#[derive(Clone, Debug, Default)]
pub struct MlpCache {
    input: Matrix,
    /// For swish layers, what their backward needs (the sigmoid of the pre-activation); unused otherwise.
    z: Vec<Matrix>,
    /// Layer outputs after the activation; the last one is the network output.
    a: Vec<Matrix>,
    d: Matrix,
    d_next: Matrix,
}

/// Parameter gradients of an [`Mlp`], accumulated by [`Mlp::backward`] until [`MlpGrads::zero`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MlpGrads {
    /// One per layer.
    pub layers: Vec<LinearGrads>,
}

impl Mlp {
    /// Builds an MLP with widths `sizes = [in, h1, ..., out]`, `hidden` after every layer but the last
    /// and `output` after the last, PyTorch-default initialised from `rng` (layer by layer, input first).
    ///
    /// # Panics
    /// If fewer than two sizes are given.
    pub fn new<R: Rng + ?Sized>(
        sizes: &[usize],
        hidden: Activation,
        output: Activation,
        rng: &mut R,
    ) -> Self {
        assert!(sizes.len() >= 2, "Mlp::new needs at least [in, out] sizes");
        let n = sizes.len() - 1;
        let layers = sizes
            .windows(2)
            .map(|w| Linear::new(w[0], w[1], rng))
            .collect();
        let activations = (0..n)
            .map(|l| if l + 1 == n { output } else { hidden })
            .collect();
        Mlp {
            layers,
            activations,
        }
    }

    /// Redraw every layer Xavier-normal with zero biases ([`Linear::xavier_normal`]), layer by
    /// layer, input first.
    pub fn reinit_xavier_normal<R: Rng + ?Sized>(&mut self, rng: &mut R) {
        for l in &mut self.layers {
            *l = Linear::xavier_normal(l.inputs(), l.outputs(), rng);
        }
    }

    /// Input width.
    pub fn inputs(&self) -> usize {
        self.layers[0].inputs()
    }

    /// Output width.
    pub fn outputs(&self) -> usize {
        self.layers[self.layers.len() - 1].outputs()
    }

    /// Total number of scalar parameters.
    pub fn num_params(&self) -> usize {
        self.params().iter().map(|p| p.len()).sum()
    }

    /// Zeroed gradients of matching shape.
    pub fn zero_grads(&self) -> MlpGrads {
        MlpGrads {
            layers: self.layers.iter().map(Linear::zero_grads).collect(),
        }
    }

    /// Forward pass for a `batch x in` input; fills `cache` and returns the `batch x out` output
    /// (borrowed from the cache).
    ///
    /// # Panics
    /// If `x` has the wrong number of columns.
    pub fn forward<'c>(&self, x: &Matrix, cache: &'c mut MlpCache) -> &'c Matrix {
        let n = self.layers.len();
        cache.input.copy_from(x);
        cache.z.resize_with(n, Matrix::default);
        cache.a.resize_with(n, Matrix::default);
        for (l, (layer, &act)) in self.layers.iter().zip(&self.activations).enumerate() {
            let (done, rest) = cache.a.split_at_mut(l);
            let input = if l == 0 { &cache.input } else { &done[l - 1] };
            let out = &mut rest[0];
            if act.needs_pre_activation() {
                layer.forward(input, &mut cache.z[l]);
                out.resize(input.rows(), layer.outputs());
                act.forward_keep(cache.z[l].as_mut_slice(), out.as_mut_slice());
            } else {
                layer.forward(input, out);
                act.forward_in_place(out.as_mut_slice());
            }
        }
        &cache.a[n - 1]
    }

    /// Backward pass: given `d_out = d loss / d output` for the batch of the last [`forward`](Self::forward)
    /// with this `cache`, ADDS the parameter gradients into `grads` and returns `d loss / d input`
    /// (`batch x in`, borrowed from the cache).
    pub fn backward<'c>(
        &self,
        cache: &'c mut MlpCache,
        d_out: &Matrix,
        grads: &mut MlpGrads,
    ) -> &'c Matrix {
        self.backward_impl(cache, d_out, Some(grads), true)
    }

    /// Like [`backward`](Self::backward) but skips the input gradient of the first layer (a critic's
    /// own update needs no `d loss / d [s, a]`; saves one product).
    pub fn backward_params(&self, cache: &mut MlpCache, d_out: &Matrix, grads: &mut MlpGrads) {
        self.backward_impl(cache, d_out, Some(grads), false);
    }

    /// Like [`backward`](Self::backward) but computes only the input gradient, skipping the parameter
    /// gradients (the actor loss through a critic that is not being trained in that step).
    pub fn backward_input<'c>(&self, cache: &'c mut MlpCache, d_out: &Matrix) -> &'c Matrix {
        self.backward_impl(cache, d_out, None, true)
    }

    fn backward_impl<'c>(
        &self,
        cache: &'c mut MlpCache,
        d_out: &Matrix,
        mut grads: Option<&mut MlpGrads>,
        input_grad: bool,
    ) -> &'c Matrix {
        let n = self.layers.len();
        assert_eq!(cache.a.len(), n, "Mlp::backward before forward");
        assert_eq!(
            d_out.shape(),
            cache.a[n - 1].shape(),
            "Mlp::backward: d_out shape differs from the output"
        );
        if let Some(g) = grads.as_deref() {
            assert_eq!(g.layers.len(), n, "Mlp::backward: grads of another network");
        }
        cache.d.copy_from(d_out);
        for l in (0..n).rev() {
            let act = self.activations[l];
            let kept = if act.needs_pre_activation() {
                cache.z[l].as_slice()
            } else {
                cache.a[l].as_slice()
            };
            act.backward_kept(kept, cache.a[l].as_slice(), cache.d.as_mut_slice());
            let input = if l == 0 {
                &cache.input
            } else {
                &cache.a[l - 1]
            };
            if let Some(g) = grads.as_deref_mut() {
                self.layers[l].backward_params(input, &cache.d, &mut g.layers[l]);
            }
            if l > 0 || input_grad {
                self.layers[l].backward_input(&cache.d, &mut cache.d_next);
                std::mem::swap(&mut cache.d, &mut cache.d_next);
            }
        }
        &cache.d
    }

    /// Parameter tensors in a fixed order (`w0, b0, w1, b1, ...`), the order [`MlpGrads::tensors`] uses.
    pub fn params(&self) -> Vec<&[f32]> {
        self.layers
            .iter()
            .flat_map(|l| [l.w.as_slice(), l.b.as_slice()])
            .collect()
    }

    /// Mutable parameter tensors, same order as [`params`](Self::params).
    pub fn params_mut(&mut self) -> Vec<&mut [f32]> {
        self.layers
            .iter_mut()
            .flat_map(|l| [l.w.as_mut_slice(), l.b.as_mut_slice()])
            .collect()
    }

    /// Becomes a copy of `source`'s parameters (e.g. the shield policy initialised from the actor).
    ///
    /// # Panics
    /// If the architectures differ.
    pub fn copy_from(&mut self, source: &Mlp) {
        assert_eq!(
            self.activations, source.activations,
            "copy_from: activations differ"
        );
        params::copy_params(&mut self.params_mut(), &source.params());
    }

    /// Polyak averaging `self ← (1 − tau)·self + tau·source` (target networks).
    pub fn polyak_from(&mut self, source: &Mlp, tau: f32) {
        params::polyak_update(&mut self.params_mut(), &source.params(), tau);
    }
}

impl MlpGrads {
    /// Sets every gradient to zero (PyTorch `zero_grad`).
    pub fn zero(&mut self) {
        self.layers.iter_mut().for_each(LinearGrads::zero);
    }

    /// Gradient tensors in the order of [`Mlp::params`].
    pub fn tensors(&self) -> Vec<&[f32]> {
        self.layers
            .iter()
            .flat_map(|l| [l.w.as_slice(), l.b.as_slice()])
            .collect()
    }

    /// Mutable gradient tensors (for [`clip_grad_norm`](super::clip_grad_norm)).
    pub fn tensors_mut(&mut self) -> Vec<&mut [f32]> {
        self.layers
            .iter_mut()
            .flat_map(|l| [l.w.as_mut_slice(), l.b.as_mut_slice()])
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn random(rows: usize, cols: usize, rng: &mut ChaCha8Rng) -> Matrix {
        Matrix::from_vec(
            rows,
            cols,
            (0..rows * cols)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect(),
        )
    }

    /// loss = Σ c ⊙ mlp(x); checks every parameter gradient and the input gradient by central
    /// differences, with the network evaluated in f32 (step 1e-2, tolerance 2e-3 relative + 2e-4).
    fn check_mlp(hidden: Activation, output: Activation, seed: u64) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut mlp = Mlp::new(&[3, 6, 5, 2], hidden, output, &mut rng);
        let x = random(4, 3, &mut rng);
        let c = random(4, 2, &mut rng);
        let mut cache = MlpCache::default();
        let loss = |mlp: &Mlp, x: &Matrix| -> f64 {
            let mut cache = MlpCache::default();
            let y = mlp.forward(x, &mut cache);
            y.as_slice()
                .iter()
                .zip(c.as_slice())
                .map(|(&a, &b)| f64::from(a) * f64::from(b))
                .sum()
        };
        let mut grads = mlp.zero_grads();
        mlp.forward(&x, &mut cache);
        let dx = mlp.backward(&mut cache, &c, &mut grads).clone();
        let h = 1e-2f32;
        let close = |fd: f64, an: f32, what: &str| {
            let an = f64::from(an);
            assert!(
                (fd - an).abs() <= 2e-3 * an.abs().max(fd.abs()) + 2e-4,
                "{hidden:?}/{output:?} {what}: fd {fd} vs backward {an}"
            );
        };
        let grad_flat: Vec<f32> = grads.tensors().concat();
        let mut k = 0;
        for t in 0..mlp.params().len() {
            for i in 0..mlp.params()[t].len() {
                let old = mlp.params()[t][i];
                mlp.params_mut()[t][i] = old + h;
                let up = loss(&mlp, &x);
                mlp.params_mut()[t][i] = old - h;
                let down = loss(&mlp, &x);
                mlp.params_mut()[t][i] = old;
                close((up - down) / (2.0 * f64::from(h)), grad_flat[k], "param");
                k += 1;
            }
        }
        let mut xp = x.clone();
        for i in 0..xp.as_slice().len() {
            let old = xp.as_slice()[i];
            xp.as_mut_slice()[i] = old + h;
            let up = loss(&mlp, &xp);
            xp.as_mut_slice()[i] = old - h;
            let down = loss(&mlp, &xp);
            xp.as_mut_slice()[i] = old;
            close(
                (up - down) / (2.0 * f64::from(h)),
                dx.as_slice()[i],
                "input",
            );
        }
        // backward_params accumulates the same parameter gradients.
        let mut g2 = mlp.zero_grads();
        mlp.forward(&x, &mut cache);
        mlp.backward_params(&mut cache, &c, &mut g2);
        assert_eq!(g2, grads);
        // backward_input returns the same input gradient and leaves grads alone.
        let before = grads.clone();
        mlp.forward(&x, &mut cache);
        let dx2 = mlp.backward_input(&mut cache, &c);
        assert_eq!(dx2, &dx);
        assert_eq!(grads, before);
    }

    #[test]
    fn relu_mlp_gradients_match_finite_differences() {
        check_mlp(Activation::Relu, Activation::Identity, 11);
    }

    #[test]
    fn tanh_mlp_gradients_match_finite_differences() {
        check_mlp(Activation::Tanh, Activation::Tanh, 12);
    }

    #[test]
    fn swish_mlp_gradients_match_finite_differences() {
        check_mlp(Activation::Swish, Activation::Identity, 13);
    }

    #[test]
    fn backward_accumulates_until_zeroed() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mlp = Mlp::new(&[2, 4, 1], Activation::Relu, Activation::Identity, &mut rng);
        let x = random(3, 2, &mut rng);
        let d = random(3, 1, &mut rng);
        let mut cache = MlpCache::default();
        let mut g = mlp.zero_grads();
        mlp.forward(&x, &mut cache);
        mlp.backward(&mut cache, &d, &mut g);
        let once = g.clone();
        mlp.forward(&x, &mut cache);
        mlp.backward(&mut cache, &d, &mut g);
        for (a, b) in g.tensors().concat().iter().zip(once.tensors().concat()) {
            assert_eq!(*a, 2.0 * b);
        }
        g.zero();
        assert!(g.tensors().concat().iter().all(|&v| v == 0.0));
    }

    #[test]
    fn copy_and_polyak() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let a = Mlp::new(&[2, 3, 1], Activation::Relu, Activation::Identity, &mut rng);
        let mut b = Mlp::new(&[2, 3, 1], Activation::Relu, Activation::Identity, &mut rng);
        let b0 = b.clone();
        b.polyak_from(&a, 0.25);
        for ((pb, pa), p0) in b
            .params()
            .concat()
            .iter()
            .zip(a.params().concat())
            .zip(b0.params().concat())
        {
            assert_eq!(*pb, 0.75 * p0 + 0.25 * pa);
        }
        b.copy_from(&a);
        assert_eq!(a, b);
    }

    #[test]
    fn serde_round_trip_is_bit_exact() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let a = Mlp::new(&[3, 7, 2], Activation::Swish, Activation::Tanh, &mut rng);
        let text = serde_json::to_string(&a).unwrap();
        let b: Mlp = serde_json::from_str(&text).unwrap();
        assert_eq!(a, b);
    }
}
