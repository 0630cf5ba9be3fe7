//! Gaussian dynamics-model ensemble (the authors' code (host-trainer/README-trainer.md), "Model").
//!
//! # Use
//! ```
//! use host_trainer::model::{Ensemble, EnsembleConfig, Prediction};
//! use host_trainer::nn::{Matrix, Pool};
//! use rand::SeedableRng;
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
//! let cfg = EnsembleConfig { members: 2, elites: 1, hidden: 16, ..EnsembleConfig::default() };
//! // inputs: [s, a] rows; targets: [Δs, r] (or [Δs, r, h]) rows, raw units.
//! let inputs = Matrix::from_rows(&[[0.0, 1.0], [1.0, 0.0], [0.5, 0.5], [1.0, 1.0], [0.2, 0.1]]);
//! let targets = Matrix::from_rows(&[[1.0], [1.0], [1.0], [2.0], [0.3]]);
//! let mut model = Ensemble::new(cfg, 2, 1, &mut rng);
//! let pool = Pool::new(2);
//! let report = model.fit(&inputs, &targets, 10, &mut rng, &pool);
//! assert_eq!(report.elites.len(), 1);
//! let mut pred = Prediction::default();
//! model.predict(&inputs, &mut rng, &mut pred); // one random elite per row
//! assert_eq!(pred.sample.shape(), (5, 1));
//! ```

mod ensemble;
mod nll;
mod normalizer;
#[cfg(test)]
mod tests;

pub use ensemble::{Ensemble, EnsembleConfig, FitReport, Member, Prediction};
pub use nll::{bounded_log_var, gaussian_nll, LogVarBounds, NllParts};
pub use normalizer::Normalizer;
