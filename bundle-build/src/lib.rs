//! # bundle-build: owned shield bundles and the int8 quantizer core (std, host only)
//!
//! `shield-core` borrows every tensor from a flash slice and never allocates; the host tools need
//! the other direction: networks they own, turned into bundle bytes. This crate is that one
//! builder and the one int8 quantizer, shared by host-trainer (export, quantize, calibrate),
//! firmware-sim (synthetic bundles, margins) and shield-core's own tests (a dev-dependency, so
//! shield-core itself stays `no_std` and free of `alloc`).
//!
//! - [`owned`]: [`OwnedBundle`] (header + owned networks) → bytes through
//!   `shield_core::write_bundle` (so the parser's rules hold), and [`with_margin`];
//! - [`faults`]: [`with_fault_policy`], a bundle's copy with a plausibility table and an answer
//!   to untrusted frames (format v2);
//! - [`align`]: [`with_aligned_f32_weights`], a bundle's copy whose f32 weights are word-aligned
//!   (redundant varint bytes, the same values) for the Cortex-M4's `VLDMIA` kernels;
//! - [`golden`]: [`golden_file`], golden-vector files computed by shield-core;
//! - [`rule`]: [`with_line_search`], a bundle's copy with the Eval filter's line-search rule
//!   (bisection: format v3);
//! - [`quant`]: the per-tensor activation parameters ([`TensorQuant`]) and the per-channel
//!   weights, bias and multipliers of a network's layers ([`quantize_network`]); where the
//!   activation ranges come from is the caller's choice.

pub mod align;
pub mod faults;
pub mod golden;
pub mod owned;
pub mod quant;
pub mod rule;

pub use align::{with_aligned_f32_weights, AlignError};
pub use faults::{with_fault_policy, OwnedFaultPolicy, OwnedPredictor, PolicyError};
pub use golden::golden_file;

pub use owned::{
    le_bytes, with_margin, write_parts, BuildError, MarginError, OwnedBundle, OwnedLayer, OwnedNet,
    OwnedOut, OwnedTensors,
};
pub use quant::{
    quantize_network, F32Weights, LayerError, LayerMeta, NetError, QuantizedNet, TensorQuant,
    HEADROOM, MIN_MULTIPLIER, MIN_SPAN,
};
pub use rule::{parse_rule, with_line_search, RuleError};
