//! A small neural-network layer library over the `gemm` crate (`gemm::gemm`, one thread), written for
//! the DRPO trainer.
//!
//! Chosen by measurement (see `host-trainer/README-nn.md`): for the 2 x 256 MLPs of SAC at batch 256 a
//! hand-written layer stack over a packed GEMM beats PyTorch, burn and candle on these 2 cores, and a
//! critic update runs at about 85–90 % of the product's rate. `gemm` replaced `matrixmultiply`
//! because it measured 1.01–1.26x faster on the trainer's shapes with bit-identical results.
//!
//! # Conventions
//! - [`Matrix`]: row-major `f32`, **batch x features** (one sample per row).
//! - [`Linear`]: `y = x Wᵀ + b`, `W` stored `[out][in]` row-major (the bundle layout), PyTorch-default
//!   initialisation from a passed RNG ([`Linear::new`]).
//! - [`Activation`]: `Relu` (branch-free backward), `Tanh`, `Swish`, `Identity`; tanh and swish use
//!   the vectorisable [`tanh_fast`] / [`sigmoid_fast`] (errors below 2e-7 abs / 1e-6 rel; libm's
//!   scalar calls were the bottleneck). [`sigmoid`] and [`softplus`] are the exact scalar versions.
//! - [`Mlp`]: layers + one activation per layer.
//!   - `mlp.forward(&x, &mut cache) -> &Matrix` fills an [`MlpCache`] (one cache per network and use).
//!   - `mlp.backward(&mut cache, &d_out, &mut grads) -> &Matrix` **adds** parameter gradients into
//!     [`MlpGrads`] and returns `d loss / d input` (e.g. the action part of a critic's input gradient
//!     for the actor loss; use [`Matrix::columns_into`] to cut it out).
//!   - `mlp.backward_input(&mut cache, &d_out) -> &Matrix`: input gradient only (frozen critic).
//!   - `mlp.backward_params(&mut cache, &d_out, &mut grads)`: parameter gradients only (a critic's own
//!     update; skips the first layer's input-gradient product).
//!   - `grads.zero()` is `zero_grad`; `mlp.params()` / `mlp.params_mut()` / `grads.tensors()` /
//!     `grads.tensors_mut()` give the tensors in one fixed order (`w0, b0, w1, b1, ...`).
//!   - `mlp.copy_from(&other)` (shield policy initialised as a copy of the actor),
//!     `target.polyak_from(&source, tau)`.
//! - Parameter sets: several networks optimised together (DRC trunk + heads) are just the concatenated
//!   tensor lists; [`Adam::step`], [`clip_grad_norm`], [`polyak_update`] and [`copy_params`] take
//!   `&mut [&mut [f32]]` / `&[&[f32]]`.
//! - [`Adam`]: `torch.optim.Adam` semantics, weight decay as L2 added to the gradient (what the authors'
//!   code uses); set `adam.config.lr` (or [`Adam::set_lr`]) from a [`CosineSchedule`] before each step.
//! - [`clip_grad_norm`]: global L2 norm over a set, returns the norm before clipping (PyTorch formula).
//! - [`mse_loss`]: fused MSE value + gradient. [`gemm`]: the one matrix product (fixed order).
//! - [`flush_denormals`]: FTZ/DAZ on the calling thread (call it on the main thread once; workers of
//!   the pool set it themselves).
//! - [`Pool`]: persistent threads for independent networks side by side (`pool.join(a, b)`,
//!   `pool.for_each_mut(&mut members, f)`, `pool.run(jobs)`); each job runs whole on one thread,
//!   so results are identical to a sequential run.
//! - [`standard_normal`]: one N(0, 1) draw from a passed RNG.
//! - Everything that holds state is `serde`-serialisable (plain `Vec<f32>` per tensor), so a checkpoint
//!   restores bit-exactly.
//!
//! # Example: one SAC-style critic update
//! ```
//! use host_trainer::nn::*;
//! use rand::SeedableRng;
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
//! let mut q = Mlp::new(&[5, 32, 32, 1], Activation::Relu, Activation::Identity, &mut rng);
//! let mut adam = Adam::new(AdamConfig::new(3e-4, 1e-4));
//! let (mut cache, mut grads, mut d) = (MlpCache::default(), q.zero_grads(), Matrix::default());
//! let x = Matrix::zeros(8, 5);
//! let y = Matrix::zeros(8, 1);
//! grads.zero();
//! let pred = q.forward(&x, &mut cache);
//! let loss = mse_loss(pred, &y, &mut d);
//! q.backward(&mut cache, &d, &mut grads);
//! clip_grad_norm(&mut grads.tensors_mut(), 5.0);
//! adam.step(&mut q.params_mut(), &grads.tensors());
//! assert!(loss.is_finite());
//! ```

mod activation;
mod adam;
mod denormals;
mod gaussian;
mod linear;
mod loss;
mod matrix;
mod mlp;
mod params;
mod pool;
mod schedule;

pub use activation::{exp_fast, sigmoid, sigmoid_fast, softplus, tanh_fast, Activation};
pub use adam::{Adam, AdamConfig};
pub use denormals::{denormals_flushed, flush_denormals};
pub use gaussian::standard_normal;
pub use linear::{Linear, LinearGrads};
pub use loss::mse_loss;
pub use matrix::{gemm, gemm_flop, Matrix, Op};
pub use mlp::{Mlp, MlpCache, MlpGrads};
pub use params::{clip_grad_norm, copy_params, count_subnormal, polyak_update};
pub use pool::{Pool, ScopedJob};
pub use schedule::CosineSchedule;
