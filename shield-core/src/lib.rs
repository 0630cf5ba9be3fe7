//! # shield-core: the DRPO safety shield, `no_std`, no alloc, no panic
//!
//! Parse a bundle straight from a flash slice, then certify and filter actions. Nothing is
//! allocated, weights are borrowed zero-copy, and every failure is a typed error.
//!
//! ```
//! # fn demo(bytes: &[u8], obs: &[f32], proposed: &[f32]) -> Result<(), shield_core::BundleError> {
//! use shield_core::{Bundle, Mode};
//! let bundle = Bundle::parse(bytes)?; // checks magic, version, CRC, shapes, ranges: once
//! match bundle.filter(obs, proposed, Mode::Eval) {
//!     Ok(d) => { /* actuate d.action[..d.act_dim as usize]; log d.k, d.z_beta, d.intervened */ }
//!     Err(e) => { /* bad sensor frame: e.g. FilterError::NonFiniteObs; keep the last safe action */ }
//! }
//! # Ok(()) }
//! ```
//!
//! Inside (one concept per module, re-exported flat):
//! - [`bundle`]: format v1 types, [`Bundle::parse`] with all validation, [`write_bundle`];
//! - [`requant`]: bit-exact TFLM requantization (`srdhm`, `rdbpot`, `requantize`, [`Rounding`]);
//! - [`qmlp`]: int8 dense layers (`qmlp::reference::dense_i8` is the spec);
//! - [`fmlp`]: f32 dense layers (the reference for quantization error);
//! - [`rules`]: the scalar rules shared with the trainer (soft clamp, β-quantile, max over rows,
//!   threshold test and training switch);
//! - [`certificate`]: `z_beta` (max over rows of `μ + Φ⁻¹(β)·σ`), `shield_action`, `main_action`;
//! - [`filter`]: [`Mode`], [`Decision`], the train switch and the eval line search;
//! - [`bisection`]: the bisection line search (format v3's [`LineSearchRule::Bisection`]);
//! - [`golden`]: reader and replayer of golden vectors (for host tests and the Cortex-M4 firmware);
//! - [`error`]: [`BundleError`], [`WriteError`], [`FilterError`].
#![no_std]
#![forbid(unsafe_code)]
#![deny(missing_docs)]
#![cfg_attr(
    not(test),
    deny(
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::panic,
        clippy::indexing_slicing
    )
)]

pub mod bisection;
pub mod bundle;
pub mod certificate;
pub mod crc;
pub mod error;
pub mod error_bound;
pub mod filter;
pub mod fmlp;
mod forward;
pub mod golden;
pub mod qmlp;
pub mod requant;
pub mod rules;

pub use bundle::{
    bundle_len, encoded_len, write_bundle, write_bundle_unchecked, Answer, Bundle, BundleParts,
    Drc, FaultPolicy, Header, I8Output, Implausible, Layer, LineSearchRule, Network, Precision,
    Provenance, Tensors, CRC_LEN, FORMAT_V1, FORMAT_V2, FORMAT_VERSION, MAGIC, MAX_ACT, MAX_LAYERS,
    MAX_LINE_SEARCH_N, MAX_OBS, MAX_REVISION, MAX_ROWS, MAX_TASK_NAME, MAX_WIDTH, PREAMBLE_LEN,
    RULE_BISECTION, TABLE_ENTRY_LEN,
};
pub use bundle::{
    hat, predictor_inputs, predictor_len, Predictor, MAX_PREDICT_KNOTS, MAX_PREDICT_OBS,
};
pub use crc::crc32;
pub use error::{BundleError, DecodeKind, Field, FilterError, NetId, Tensor, WriteError};
pub use filter::{Decision, LineSearch, Mode, BLOCK};
pub use golden::{GoldenFile, GoldenRecord};
pub use requant::{quantize_multiplier, rdbpot, requantize, srdhm, Rounding};
