//! Every way a bundle, a write or a run-time call can fail: flat `Copy` enums with fixed texts.
//!
//! Errors carry small `Copy` context (which network, layer, channel), never a `String`, so the same
//! types print well on the host and cost nothing on the microcontroller.

use core::fmt;

/// Which network of the bundle an error refers to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NetId {
    /// DRC trunk on `[normalised obs, action]`.
    Trunk,
    /// DRC mean head (one output per constraint row).
    MuHead,
    /// DRC log-σ head (one output per constraint row).
    LogSigmaHead,
    /// Shield policy π_h.
    Shield,
    /// Main policy π.
    Main,
}

impl NetId {
    /// Lower-case name used in messages.
    pub const fn name(self) -> &'static str {
        match self {
            NetId::Trunk => "DRC trunk",
            NetId::MuHead => "DRC mean head",
            NetId::LogSigmaHead => "DRC log-sigma head",
            NetId::Shield => "shield policy",
            NetId::Main => "main policy",
        }
    }
}

/// Which tensor of a layer an error refers to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Tensor {
    /// Weight matrix, row-major `[out][in]`.
    Weights,
    /// Bias (f32 or i32 per output channel).
    Bias,
    /// Fixed-point multiplier `q` per output channel (i32).
    Multiplier,
    /// Shift per output channel (i8).
    Shift,
    /// Dequantization scale per output channel (f32).
    Scale,
}

impl Tensor {
    /// Name used in messages.
    pub const fn name(self) -> &'static str {
        match self {
            Tensor::Weights => "weights",
            Tensor::Bias => "bias",
            Tensor::Multiplier => "multiplier",
            Tensor::Shift => "shift",
            Tensor::Scale => "dequantization scale",
        }
    }
}

/// Which header field an error refers to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Field {
    /// `obs_dim`.
    ObsDim,
    /// `act_dim`.
    ActDim,
    /// `rows` (constraint rows).
    Rows,
    /// `act_low`.
    ActLow,
    /// `act_high`.
    ActHigh,
    /// `obs_mean`.
    ObsMean,
    /// `obs_std`.
    ObsStd,
    /// `log_std_min` / `log_std_max`.
    LogStd,
    /// `phi_inv_beta`.
    PhiInvBeta,
    /// `beta`.
    Beta,
    /// `train_threshold`.
    TrainThreshold,
    /// `eval_threshold`.
    EvalThreshold,
    /// `margin`.
    Margin,
    /// `line_search_n`.
    LineSearchN,
}

impl Field {
    /// Header field name used in messages.
    pub const fn name(self) -> &'static str {
        match self {
            Field::ObsDim => "obs_dim",
            Field::ActDim => "act_dim",
            Field::Rows => "rows",
            Field::ActLow => "act_low",
            Field::ActHigh => "act_high",
            Field::ObsMean => "obs_mean",
            Field::ObsStd => "obs_std",
            Field::LogStd => "log_std_min/log_std_max",
            Field::PhiInvBeta => "phi_inv_beta",
            Field::Beta => "beta",
            Field::TrainThreshold => "train_threshold",
            Field::EvalThreshold => "eval_threshold",
            Field::Margin => "margin",
            Field::LineSearchN => "line_search_n",
        }
    }
}

/// What postcard reported when the body did not decode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DecodeKind {
    /// The body ended inside a value.
    UnexpectedEnd,
    /// A varint was malformed or too long.
    BadVarint,
    /// A bool or option tag had an unknown value.
    BadTag,
    /// serde rejected a value: an unknown enum variant, or a vector longer than its compile-time
    /// capacity (e.g. more than `MAX_LAYERS` layers).
    Invalid,
    /// A string was not UTF-8.
    BadString,
    /// Anything else postcard reported.
    Other,
}

impl From<postcard::Error> for DecodeKind {
    fn from(e: postcard::Error) -> Self {
        use postcard::Error as P;
        match e {
            P::DeserializeUnexpectedEnd => DecodeKind::UnexpectedEnd,
            P::DeserializeBadVarint => DecodeKind::BadVarint,
            P::DeserializeBadBool | P::DeserializeBadEnum | P::DeserializeBadOption => {
                DecodeKind::BadTag
            }
            P::SerdeDeCustom => DecodeKind::Invalid,
            P::DeserializeBadUtf8 | P::DeserializeBadChar => DecodeKind::BadString,
            _ => DecodeKind::Other,
        }
    }
}

/// Why [`crate::Bundle::parse`] rejected a byte slice. One variant per check.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum BundleError {
    // --- framing ---
    /// Fewer bytes than the fixed preamble plus CRC.
    TooShort {
        /// Bytes available.
        len: u32,
    },
    /// The first four bytes are not `DRPB`.
    BadMagic,
    /// A format version this build does not read.
    UnsupportedVersion {
        /// Version found in the preamble.
        found: u16,
    },
    /// The preamble declares more body bytes than the slice holds.
    Truncated {
        /// Total bytes the preamble declares (preamble + body + CRC).
        declared: u32,
        /// Bytes available.
        available: u32,
    },
    /// Bytes after the CRC.
    TrailingBytes {
        /// How many.
        extra: u32,
    },
    /// Stored CRC-32 differs from the CRC-32 of the stored bytes.
    CrcMismatch {
        /// CRC at the end of the bundle.
        stored: u32,
        /// CRC of the bytes before it.
        computed: u32,
    },
    /// The body does not decode as format v1.
    Decode {
        /// What postcard reported.
        kind: DecodeKind,
    },
    /// The body decoded but did not use all of its declared length.
    UnusedBody {
        /// Bytes left over.
        extra: u32,
    },
    // --- header ---
    /// A dimension is zero or above its compile-time capacity.
    DimOutOfRange {
        /// Which dimension.
        field: Field,
        /// Value found.
        value: u32,
        /// Largest value this build accepts.
        max: u32,
    },
    /// A header vector has the wrong length for `obs_dim` / `act_dim`.
    VectorLength {
        /// Which vector.
        field: Field,
        /// Length the dimensions require.
        expected: u32,
        /// Length found.
        found: u32,
    },
    /// A header number is NaN or infinite.
    NonFiniteHeader {
        /// Which field.
        field: Field,
        /// Element index for vectors, 0 for scalars.
        index: u32,
    },
    /// `act_low[i] >= act_high[i]`.
    BoundsOrder {
        /// Action component.
        index: u32,
    },
    /// `obs_std[i] <= 0`.
    NonPositiveStd {
        /// Observation component.
        index: u32,
    },
    /// `log_std_min >= log_std_max`.
    LogStdOrder,
    /// `beta` outside `(0, 1)`.
    BetaOutOfRange,
    /// `line_search_n` is zero or above `MAX_LINE_SEARCH_N`.
    LineSearchN,
    /// `margin` is negative.
    NegativeMargin,
    // --- networks ---
    /// A network has no layers or more than `MAX_LAYERS`.
    LayerCount {
        /// Which network.
        net: NetId,
        /// Layers found.
        count: u32,
    },
    /// A layer width is zero or above `MAX_WIDTH`.
    WidthOutOfRange {
        /// Which network.
        net: NetId,
        /// Layer index.
        layer: u8,
        /// Width found.
        width: u32,
    },
    /// Layer `layer` does not take the previous layer's output width.
    ShapeChain {
        /// Which network.
        net: NetId,
        /// Layer index.
        layer: u8,
        /// Previous layer's output width.
        expected: u32,
        /// This layer's input width.
        found: u32,
    },
    /// A network's input width does not match what feeds it.
    InputWidth {
        /// Which network.
        net: NetId,
        /// Width required (obs_dim + act_dim, trunk width, or obs_dim).
        expected: u32,
        /// First layer's input width.
        found: u32,
    },
    /// A network's output width does not match what reads it.
    OutputWidth {
        /// Which network.
        net: NetId,
        /// Width required (trunk: head input; heads: rows; policies: act_dim).
        expected: u32,
        /// Last layer's output width.
        found: u32,
    },
    /// A tensor's byte count does not match the layer shape.
    ByteCount {
        /// Which network.
        net: NetId,
        /// Layer index.
        layer: u8,
        /// Which tensor.
        tensor: Tensor,
        /// Bytes the shape requires.
        expected: u32,
        /// Bytes found.
        found: u32,
    },
    /// A layer's precision differs from the header's.
    PrecisionMismatch {
        /// Which network.
        net: NetId,
        /// Layer index.
        layer: u8,
    },
    /// An int8 layer's output stage is wrong for its position: the last layer of a head or policy
    /// must dequantize to f32, every other layer must requantize to int8.
    OutputStage {
        /// Which network.
        net: NetId,
        /// Layer index.
        layer: u8,
    },
    /// A requantization shift outside `[-31, 30]`.
    ShiftOutOfRange {
        /// Which network.
        net: NetId,
        /// Layer index.
        layer: u8,
        /// Output channel.
        channel: u16,
        /// Shift found.
        shift: i8,
    },
    /// A negative fixed-point multiplier `q`.
    NegativeMultiplier {
        /// Which network.
        net: NetId,
        /// Layer index.
        layer: u8,
        /// Output channel.
        channel: u16,
    },
    /// `n_in·127·255 + |bias| >= 2³¹`: the i32 accumulator could overflow.
    AccumulatorBound {
        /// Which network.
        net: NetId,
        /// Layer index.
        layer: u8,
        /// Output channel.
        channel: u16,
    },
    /// An int8 weight of -128 (weights are symmetric, `[-127, 127]`).
    WeightOutOfRange {
        /// Which network.
        net: NetId,
        /// Layer index.
        layer: u8,
        /// Element index in the weight matrix.
        index: u32,
    },
    /// A NaN or infinite f32 in a layer tensor.
    NonFiniteTensor {
        /// Which network.
        net: NetId,
        /// Layer index.
        layer: u8,
        /// Which tensor.
        tensor: Tensor,
        /// Element index.
        index: u32,
    },
    /// A network's input quantization scale is not finite and positive.
    BadInputScale {
        /// Which network.
        net: NetId,
    },
    /// Consecutive int8 layers disagree on the zero point of the tensor between them.
    ZeroPointMismatch {
        /// Which network.
        net: NetId,
        /// Layer index whose input zero point differs from its producer's output zero point.
        layer: u8,
    },
    // --- fault policy (format v2) ---
    /// The plausibility table is not 12 bytes per observation component.
    FaultTableLength {
        /// Bytes `obs_dim` requires.
        expected: u32,
        /// Bytes found.
        found: u32,
    },
    /// A plausibility table value is NaN or infinite.
    FaultTableNonFinite {
        /// Observation component.
        component: u8,
    },
    /// A plausibility table entry has `low > high`.
    FaultTableOrder {
        /// Observation component.
        component: u8,
    },
    /// A plausibility table entry has a negative `max_step`.
    FaultTableStep {
        /// Observation component.
        component: u8,
    },
    /// The safe action has the wrong length for `act_dim`.
    SafeActionLength {
        /// `act_dim`.
        expected: u32,
        /// Length found.
        found: u32,
    },
    /// A safe action component is NaN or outside `[act_low, act_high]`.
    SafeActionOutOfBounds {
        /// Action component.
        index: u32,
    },
    /// The answer is `Predict` but the policy has no predictor (only the writer can see this:
    /// the parser reads a predictor after every `Predict` policy).
    PredictorMissing,
    /// A predictor with an answer other than `Predict` (writer only: the parser would not read it).
    PredictorUnused,
    /// A predictor for more observation components than [`crate::MAX_PREDICT_OBS`].
    PredictorTooLarge {
        /// `obs_dim`.
        obs_dim: u32,
        /// The largest accepted.
        max: u32,
    },
    /// The predictor's knot count is 1 or above [`crate::MAX_PREDICT_KNOTS`].
    PredictorKnots {
        /// Knots found.
        knots: u8,
    },
    /// The predictor's byte string does not hold `obs_dim·(obs_dim + inputs + 2)` f32.
    PredictorLength {
        /// Bytes the dimensions need.
        expected: u32,
        /// Bytes found.
        found: u32,
    },
    /// A predictor coefficient is NaN or infinite.
    PredictorNonFinite {
        /// Coefficient index in storage order (`A`, `B`, `c`, tolerance).
        index: u32,
    },
    /// A predictor tolerance is negative.
    PredictorTolerance {
        /// Observation component.
        component: u8,
    },
    // --- format v3 ---
    /// The v3 line-search rule byte is not a rule this build knows (`1` = bisection; the scan
    /// is written as v1 or v2, so `0` is refused too).
    LineSearchRule {
        /// The byte found.
        found: u8,
    },
}

impl fmt::Display for BundleError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use BundleError as E;
        match *self {
            E::TooShort { len } => write!(f, "bundle is only {len} bytes, shorter than the 14-byte preamble + CRC; is this a bundle file?"),
            E::BadMagic => write!(f, "bad magic: bundles start with \"DRPB\"; this is not a shield bundle"),
            E::UnsupportedVersion { found } => write!(f, "bundle format version {found} is not supported (this build reads versions 1 to {}); re-export with a matching host-trainer", crate::FORMAT_VERSION),
            E::Truncated { declared, available } => write!(f, "bundle truncated: preamble declares {declared} bytes but only {available} are present; re-copy or re-flash the file"),
            E::TrailingBytes { extra } => write!(f, "{extra} trailing bytes after the CRC; pass exactly the bundle (see bundle_len) to parse"),
            E::CrcMismatch { stored, computed } => write!(f, "CRC mismatch (stored {stored:#010x}, computed {computed:#010x}): the bundle is corrupted"),
            E::Decode { kind } => write!(f, "bundle body does not decode as its format version ({kind:?}); the file is corrupted or was written by an incompatible exporter"),
            E::UnusedBody { extra } => write!(f, "bundle body decoded with {extra} bytes unused; the exporter and this build disagree on the format"),
            E::DimOutOfRange { field, value, max } => write!(f, "header {} = {value} is out of range 1..={max}", field.name()),
            E::VectorLength { field, expected, found } => write!(f, "header {} has {found} entries, expected {expected}", field.name()),
            E::NonFiniteHeader { field, index } => write!(f, "header {}[{index}] is NaN or infinite", field.name()),
            E::BoundsOrder { index } => write!(f, "action bound {index}: act_low must be < act_high"),
            E::NonPositiveStd { index } => write!(f, "observation normaliser obs_std[{index}] must be > 0"),
            E::LogStdOrder => write!(f, "log_std_min must be < log_std_max"),
            E::BetaOutOfRange => write!(f, "beta must lie in (0, 1)"),
            E::LineSearchN => write!(f, "line_search_n must lie in 1..={}", crate::bundle::MAX_LINE_SEARCH_N),
            E::NegativeMargin => write!(f, "quantization margin must be >= 0"),
            E::LayerCount { net, count } => write!(f, "{} has {count} layers; 1..={} are supported", net.name(), crate::MAX_LAYERS),
            E::WidthOutOfRange { net, layer, width } => write!(f, "{} layer {layer}: width {width} is out of range 1..={}", net.name(), crate::MAX_WIDTH),
            E::ShapeChain { net, layer, expected, found } => write!(f, "{} layer {layer} takes {found} inputs but the previous layer gives {expected}", net.name()),
            E::InputWidth { net, expected, found } => write!(f, "{} takes {found} inputs, expected {expected}", net.name()),
            E::OutputWidth { net, expected, found } => write!(f, "{} gives {found} outputs, expected {expected}", net.name()),
            E::ByteCount { net, layer, tensor, expected, found } => write!(f, "{} layer {layer}: {} has {found} bytes, the shape needs {expected}", net.name(), tensor.name()),
            E::PrecisionMismatch { net, layer } => write!(f, "{} layer {layer}: precision differs from the header's; one bundle is all f32 or all int8", net.name()),
            E::OutputStage { net, layer } => write!(f, "{} layer {layer}: wrong output stage (only the last layer of a head or policy dequantizes to f32)", net.name()),
            E::ShiftOutOfRange { net, layer, channel, shift } => write!(f, "{} layer {layer} channel {channel}: shift {shift} outside [-31, 30]; the exporter's multiplier is out of range", net.name()),
            E::NegativeMultiplier { net, layer, channel } => write!(f, "{} layer {layer} channel {channel}: negative multiplier q", net.name()),
            E::AccumulatorBound { net, layer, channel } => write!(f, "{} layer {layer} channel {channel}: n*127*255 + |bias| >= 2^31, the i32 accumulator could overflow; rescale the bias", net.name()),
            E::WeightOutOfRange { net, layer, index } => write!(f, "{} layer {layer}: weight {index} is -128; symmetric int8 weights lie in [-127, 127]", net.name()),
            E::NonFiniteTensor { net, layer, tensor, index } => write!(f, "{} layer {layer}: {} element {index} is NaN or infinite", net.name(), tensor.name()),
            E::BadInputScale { net } => write!(f, "{}: input quantization scale must be finite and > 0", net.name()),
            E::ZeroPointMismatch { net, layer } => write!(f, "{} layer {layer}: input zero point differs from the producing layer's output zero point", net.name()),
            E::FaultTableLength { expected, found } => write!(f, "fault policy: plausibility table has {found} bytes, obs_dim needs {expected} (12 per component)"),
            E::FaultTableNonFinite { component } => write!(f, "fault policy: plausibility table entry {component} is NaN or infinite"),
            E::FaultTableOrder { component } => write!(f, "fault policy: plausibility table entry {component} has low > high"),
            E::FaultTableStep { component } => write!(f, "fault policy: plausibility table entry {component} has a negative max_step"),
            E::SafeActionLength { expected, found } => write!(f, "fault policy: safe action has {found} entries, expected {expected}"),
            E::SafeActionOutOfBounds { index } => write!(f, "fault policy: safe action component {index} is NaN or outside the action bounds"),
            E::PredictorMissing => write!(f, "fault policy: the answer predict needs a predictor"),
            E::PredictorUnused => write!(f, "fault policy: a predictor is stored only with the answer predict"),
            E::PredictorTooLarge { obs_dim, max } => write!(f, "fault policy: a predictor for {obs_dim} observation components; at most {max} are accepted"),
            E::PredictorKnots { knots } => write!(f, "fault policy: predictor with {knots} knots per action component; 0 (linear) or 2 to 16 are accepted"),
            E::PredictorLength { expected, found } => write!(f, "fault policy: predictor has {found} bytes, the dimensions need {expected} (4 per coefficient)"),
            E::PredictorNonFinite { index } => write!(f, "fault policy: predictor coefficient {index} is NaN or infinite"),
            E::PredictorTolerance { component } => write!(f, "fault policy: predictor tolerance of component {component} is negative"),
            E::LineSearchRule { found } => write!(f, "line-search rule {found} is not known (format v3 carries 1 = bisection; the scan is written as v1 or v2)"),
        }
    }
}

impl core::error::Error for BundleError {}

/// Why [`crate::write_bundle`] could not write a bundle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum WriteError {
    /// The output buffer is too small.
    BufferTooSmall {
        /// Buffer length.
        capacity: u32,
    },
    /// The parts do not form a valid bundle (the written bytes failed [`crate::Bundle::parse`]).
    Invalid(BundleError),
}

impl fmt::Display for WriteError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            WriteError::BufferTooSmall { capacity } => write!(
                f,
                "output buffer of {capacity} bytes is too small for the bundle; use encoded_len"
            ),
            WriteError::Invalid(e) => write!(f, "refusing to write an invalid bundle: {e}"),
        }
    }
}

impl core::error::Error for WriteError {}

/// Why a run-time call ([`crate::Bundle::z_beta`], [`crate::Bundle::filter`], ...) refused its input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum FilterError {
    /// Observation slice has the wrong length.
    ObsLength {
        /// `obs_dim` of the bundle.
        expected: u8,
        /// Length passed.
        found: u32,
    },
    /// Action slice (input or output) has the wrong length.
    ActLength {
        /// `act_dim` of the bundle.
        expected: u8,
        /// Length passed.
        found: u32,
    },
    /// An observation component is NaN or infinite.
    NonFiniteObs {
        /// Component index.
        index: u8,
    },
    /// An action component passed to `z_beta` is NaN or infinite. (`filter` does not return this:
    /// a non-finite proposed action gets the fail-safe decision instead.)
    NonFiniteAction {
        /// Component index.
        index: u8,
    },
    /// `main_action` on a bundle without a main policy.
    NoMainPolicy,
    /// A network produced NaN (possible only with pathological weights): no action can be trusted.
    NonFiniteOutput {
        /// Which network.
        net: NetId,
    },
}

impl fmt::Display for FilterError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            FilterError::ObsLength { expected, found } => write!(
                f,
                "observation has {found} components, the bundle expects {expected}"
            ),
            FilterError::ActLength { expected, found } => write!(
                f,
                "action has {found} components, the bundle expects {expected}"
            ),
            FilterError::NonFiniteObs { index } => write!(
                f,
                "observation component {index} is NaN or infinite; check the sensor"
            ),
            FilterError::NonFiniteAction { index } => {
                write!(f, "action component {index} is NaN or infinite")
            }
            FilterError::NoMainPolicy => write!(f, "this bundle has no main policy"),
            FilterError::NonFiniteOutput { net } => write!(
                f,
                "{} produced NaN; the bundle's weights are unusable",
                net.name()
            ),
        }
    }
}

impl core::error::Error for FilterError {}
