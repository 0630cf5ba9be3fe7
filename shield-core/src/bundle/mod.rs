//! Bundle formats v1, v2 and v3: the one contract between the host exporter and the device.
//!
//! Layout (all integers little-endian):
//!
//! | offset | size | content |
//! | --- | --- | --- |
//! | 0 | 4 | magic `DRPB` |
//! | 4 | 2 | format version (`1`; `2` with a fault policy; `3` with a line-search rule other than the scan) |
//! | 6 | 4 | body length `L` in bytes |
//! | 10 | `L` | postcard body: [`BundleParts`] (header, DRC trunk, μ head, log-σ head, π_h, optional π); v2: then a [`FaultPolicy`]; v3: then an optional [`FaultPolicy`] and a [`LineSearchRule`] byte |
//! | 10 + `L` | 4 | CRC-32 (IEEE) of bytes `0 .. 10 + L` |
//!
//! Magic and version come before the postcard body because postcard is not self-describing: an
//! unknown version must be rejected before anything is decoded. The CRC covers the stored bytes
//! (postcard encodings are not canonical, so nothing is ever re-serialised to compare). Tensors are
//! postcard byte strings borrowed zero-copy from the input slice (the bundle stays in flash) and
//! decoded with `from_le_bytes` at use, so no alignment is assumed.

pub mod faults;
pub(crate) mod parse;
pub mod predictor;
pub mod rule;
mod write;

pub use faults::{Answer, FaultPolicy, Implausible, TABLE_ENTRY_LEN};
pub use predictor::{
    hat, predictor_inputs, predictor_len, Predictor, MAX_PREDICT_KNOTS, MAX_PREDICT_OBS,
};
pub use rule::{LineSearchRule, RULE_BISECTION};

pub use parse::bundle_len;
pub use write::{encoded_len, write_bundle, write_bundle_unchecked};

use crate::requant::Rounding;
use heapless::{String, Vec};
use serde::{Deserialize, Serialize};

/// The four bytes every bundle starts with.
pub const MAGIC: [u8; 4] = *b"DRPB";
/// The newest format version this build reads and writes: 3, a v1 body followed by an optional
/// [`FaultPolicy`] and a [`LineSearchRule`] byte. The writer writes the oldest version that
/// carries the parts ([`FORMAT_V1`] without a policy, [`FORMAT_V2`] with one, 3 only for a rule
/// other than the scan), so every v1 and v2 bundle (and golden file) keeps its bytes.
pub const FORMAT_VERSION: u16 = 3;
/// Format v1: no fault policy, the scan. Still read and written.
pub const FORMAT_V1: u16 = 1;
/// Format v2: a v1 body followed by a [`FaultPolicy`], the scan. Still read and written.
pub const FORMAT_V2: u16 = 2;
/// Bytes before the postcard body: magic, version, body length.
pub const PREAMBLE_LEN: usize = 10;
/// Bytes of the trailing CRC-32.
pub const CRC_LEN: usize = 4;

/// Largest observation dimension.
pub const MAX_OBS: usize = 64;
/// Largest action dimension.
pub const MAX_ACT: usize = 8;
/// Largest number of constraint rows.
pub const MAX_ROWS: usize = 8;
/// Largest layer width (inputs or outputs).
pub const MAX_WIDTH: usize = 256;
/// Largest number of layers per network.
pub const MAX_LAYERS: usize = 4;
/// Largest line-search resolution N (the scan has `N + 1` candidates, counted in a `u8`).
pub const MAX_LINE_SEARCH_N: u8 = 100;
/// Longest task name in the header.
pub const MAX_TASK_NAME: usize = 32;
/// Longest source revision string in the header (a git SHA-1 in hex is 40).
pub const MAX_REVISION: usize = 40;

const _: () = {
    // The DRC trunk input is [obs, act]; it must fit one layer's width.
    assert!(MAX_OBS + MAX_ACT <= MAX_WIDTH);
    assert!(MAX_ROWS <= MAX_WIDTH && MAX_ACT <= MAX_WIDTH);
    // Widths are stored as u16 and counts reported as u8.
    assert!(MAX_WIDTH <= u16::MAX as usize && MAX_LAYERS <= u8::MAX as usize);
    assert!(MAX_OBS <= u8::MAX as usize);
    assert!(MAX_ACT <= u8::MAX as usize);
    // The accumulator bound n·127·255 < 2^31 must hold for the widest layer with zero bias.
    assert!((MAX_WIDTH as u64) * 127 * 255 < (1u64 << 31));
};

/// Number format of every network in a bundle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Precision {
    /// f32 weights and activations: the reference for quantization error.
    F32,
    /// int8 weights (symmetric, per output channel), int8 activations, i32 accumulators.
    Int8,
}

/// Where the bundle came from.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Provenance {
    /// Training seed.
    pub seed: u64,
    /// Real environment steps the networks were trained on.
    pub env_steps: u64,
    /// Source revision (e.g. git SHA) of the exporter.
    pub source_rev: String<MAX_REVISION>,
}

/// Everything about a bundle except its networks.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Number format of all networks.
    pub precision: Precision,
    /// Requantization rounding of the int8 networks (ignored for f32).
    pub rounding: Rounding,
    /// Task name, e.g. `cartpole-move`.
    pub task: String<MAX_TASK_NAME>,
    /// Observation dimension.
    pub obs_dim: u8,
    /// Action dimension.
    pub act_dim: u8,
    /// Constraint rows: one Gaussian per row, the certificate is the max over rows.
    pub rows: u8,
    /// Lower action bound per component.
    pub act_low: Vec<f32, MAX_ACT>,
    /// Upper action bound per component.
    pub act_high: Vec<f32, MAX_ACT>,
    /// Observation normaliser mean: the networks see `(obs - mean) / std`.
    pub obs_mean: Vec<f32, MAX_OBS>,
    /// Observation normaliser standard deviation (> 0).
    pub obs_std: Vec<f32, MAX_OBS>,
    /// Lower end of the log-σ soft clamp.
    pub log_std_min: f32,
    /// Upper end of the log-σ soft clamp.
    pub log_std_max: f32,
    /// `Φ⁻¹(β)`, computed on the host (the device never needs erfinv).
    pub phi_inv_beta: f32,
    /// β, the quantile level (informational).
    pub beta: f32,
    /// Line-search resolution N: candidates `k = 1, (N-1)/N, …, 0`.
    pub line_search_n: u8,
    /// Train-mode switch threshold: use π_h when `z_beta + margin > train_threshold`.
    pub train_threshold: f32,
    /// Eval-mode pass threshold: a candidate passes when `z_beta + margin <= eval_threshold`.
    pub eval_threshold: f32,
    /// Conservative quantization margin δ (≥ 0) added to `z_beta` before every comparison.
    pub margin: f32,
    /// Seed, steps and source revision.
    pub provenance: Provenance,
}

/// An MLP: up to [`MAX_LAYERS`] dense layers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Network<'a> {
    /// int8 only: scale of the f32 input, `q = round(x / input_scale) + input_zero` (for the
    /// heads, whose input is the trunk's int8 output, it is informational). f32 bundles: 1.0.
    pub input_scale: f32,
    /// int8 only: zero point of the input tensor. f32 bundles: 0.
    pub input_zero: i8,
    /// The layers, input first.
    #[serde(borrow)]
    pub layers: Vec<Layer<'a>, MAX_LAYERS>,
}

/// One dense layer `y = act(W·x + b)`, `W` row-major `[n_out][n_in]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Layer<'a> {
    /// Input width.
    pub n_in: u16,
    /// Output width.
    pub n_out: u16,
    /// ReLU after the layer (int8: a clamp at the output zero point).
    pub relu: bool,
    /// Tensors.
    #[serde(borrow)]
    pub tensors: Tensors<'a>,
}

/// A layer's tensors, by precision. All are little-endian byte strings borrowed from the bundle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Tensors<'a> {
    /// f32 weights (`4·n_out·n_in` bytes) and f32 bias (`4·n_out`).
    F32 {
        /// Weights, row-major `[out][in]`, f32 LE.
        #[serde(serialize_with = "as_bytes")]
        weights: &'a [u8],
        /// Bias, f32 LE.
        #[serde(serialize_with = "as_bytes")]
        bias: &'a [u8],
    },
    /// int8 weights (`n_out·n_in` bytes, symmetric, `[-127, 127]`) and i32 bias (`4·n_out`).
    I8 {
        /// Weights, row-major `[out][in]`, i8.
        #[serde(serialize_with = "as_bytes")]
        weights: &'a [u8],
        /// Bias, i32 LE, in units of `in_scale·w_scale[c]`.
        #[serde(serialize_with = "as_bytes")]
        bias: &'a [u8],
        /// Zero point of this layer's input tensor.
        in_zero: i8,
        /// What happens to the i32 accumulator.
        #[serde(borrow)]
        output: I8Output<'a>,
    },
}

/// Output stage of an int8 layer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum I8Output<'a> {
    /// Requantize to int8: `clamp(requantize(acc, q[c], shift[c]) + out_zero)`.
    Requant {
        /// `q` per output channel, i32 LE, `>= 0`.
        #[serde(serialize_with = "as_bytes")]
        multiplier: &'a [u8],
        /// Shift per output channel, i8, in `[-31, 30]`.
        #[serde(serialize_with = "as_bytes")]
        shift: &'a [u8],
        /// Zero point of the output tensor.
        out_zero: i8,
    },
    /// Dequantize to f32: `y[c] = acc as f32 · scale[c]` (final layers of heads and policies).
    Dequant {
        /// Scale per output channel, f32 LE (`in_scale·w_scale[c]`).
        #[serde(serialize_with = "as_bytes")]
        scale: &'a [u8],
    },
}

/// The distributional reachability certificate: trunk, mean head, log-σ head.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Drc<'a> {
    /// Trunk on `[normalised obs, action]`; its output feeds both heads.
    #[serde(borrow)]
    pub trunk: Network<'a>,
    /// μ per constraint row.
    #[serde(borrow)]
    pub mu: Network<'a>,
    /// Raw log σ per constraint row (soft-clamped at evaluation).
    #[serde(borrow)]
    pub log_sigma: Network<'a>,
}

/// The postcard body: what the writer takes and what the parser validates.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BundleParts<'a> {
    /// Header.
    pub header: Header,
    /// Certificate networks.
    #[serde(borrow)]
    pub drc: Drc<'a>,
    /// Shield policy π_h (pre-tanh means).
    #[serde(borrow)]
    pub shield: Network<'a>,
    /// Main policy π (pre-tanh means), optional.
    #[serde(borrow)]
    pub main: Option<Network<'a>>,
    /// Format v2 only: the plausibility table and the answer to an untrusted frame. Not part of
    /// the derived encoding (a v1 body ends before it): the writer appends it after the v1 body
    /// and sets version 2, the parser reads it there.
    #[serde(skip)]
    pub faults: Option<FaultPolicy<'a>>,
    /// The Eval filter's line-search rule. Not part of the derived encoding either: the scan
    /// (the default) is what v1 and v2 mean; any other rule makes the writer append it after
    /// the optional policy and set version 3.
    #[serde(skip)]
    pub line_search: LineSearchRule,
}

impl BundleParts<'_> {
    /// The version these parts are written as: 3 for a rule other than the scan, else 2 with a
    /// fault policy, else 1 (so v1 and v2 bundles keep their bytes).
    pub fn format_version(&self) -> u16 {
        match (self.line_search, &self.faults) {
            (LineSearchRule::Bisection, _) => FORMAT_VERSION,
            (LineSearchRule::Scan, Some(_)) => FORMAT_V2,
            (LineSearchRule::Scan, None) => FORMAT_V1,
        }
    }
}

/// A parsed, validated bundle. Evaluation cannot fail on a `Bundle` except through bad run-time
/// input, because every shape, range and byte count was checked once in [`Bundle::parse`].
#[derive(Clone, Debug, PartialEq)]
pub struct Bundle<'a> {
    pub(crate) parts: BundleParts<'a>,
    pub(crate) crc: u32,
}

impl<'a> Bundle<'a> {
    /// Header fields (dims, bounds, normaliser, thresholds, provenance, precision, rounding).
    pub fn header(&self) -> &Header {
        &self.parts.header
    }

    /// The validated networks.
    pub fn parts(&self) -> &BundleParts<'a> {
        &self.parts
    }

    /// CRC-32 stored at the end of the bundle (identifies the bundle in telemetry and golden files).
    pub fn crc(&self) -> u32 {
        self.crc
    }

    /// The fault policy (format v2), `None` for a v1 bundle.
    pub fn fault_policy(&self) -> Option<&FaultPolicy<'a>> {
        self.parts.faults.as_ref()
    }

    /// The format version the bundle was read as (1, 2 or 3): each bundle has exactly one,
    /// the oldest that carries its parts ([`BundleParts::format_version`]).
    pub fn format_version(&self) -> u16 {
        self.parts.format_version()
    }

    /// The Eval filter's line-search rule ([`LineSearchRule::Scan`] for v1 and v2 bundles).
    pub fn line_search_rule(&self) -> LineSearchRule {
        self.parts.line_search
    }

    /// Whether the bundle carries a main policy π.
    pub fn has_main_policy(&self) -> bool {
        self.parts.main.is_some()
    }
}

/// Serialise a borrowed tensor as a postcard byte string (same bytes as a `u8` sequence, faster).
pub(crate) fn as_bytes<S: serde::Serializer>(v: &&[u8], s: S) -> Result<S::Ok, S::Error> {
    s.serialize_bytes(v)
}
