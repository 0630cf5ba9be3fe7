//! Owned bundles: every tensor in its bundle byte encoding (little-endian f32, int8, i32), held in
//! `Vec`s, viewed as `shield_core` parts for the writer.

use std::fmt;

use shield_core::{
    encoded_len, write_bundle, Bundle, BundleError, BundleParts, Drc, Header, I8Output, Layer,
    NetId, Network, Tensors, WriteError, MAX_LAYERS,
};

/// Little-endian bytes of f32 values (the bundle encoding of an f32 tensor).
pub fn le_bytes(xs: &[f32]) -> Vec<u8> {
    xs.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// One layer's tensors in bundle encoding.
#[derive(Clone, Debug, PartialEq)]
pub enum OwnedTensors {
    /// f32 weights (row-major `[n_out][n_in]`) and bias, little-endian.
    F32 {
        /// Weights.
        w: Vec<u8>,
        /// Bias.
        b: Vec<u8>,
    },
    /// int8 weights, i32 bias (little-endian), the input zero point and the output stage.
    I8 {
        /// Weights, one byte each.
        w: Vec<u8>,
        /// Bias, i32 little-endian.
        b: Vec<u8>,
        /// Zero point of the input tensor.
        in_zero: i8,
        /// Requantization or dequantization.
        out: OwnedOut,
    },
}

/// The output stage of an int8 layer.
#[derive(Clone, Debug, PartialEq)]
pub enum OwnedOut {
    /// int8 output: per channel multiplier (i32 LE) and shift (one byte, i8), one zero point.
    Requant {
        /// Multipliers.
        q: Vec<u8>,
        /// Shifts.
        shift: Vec<u8>,
        /// Output zero point.
        out_zero: i8,
    },
    /// f32 output: per channel scale (f32 LE).
    Dequant {
        /// Scales.
        scale: Vec<u8>,
    },
}

/// One owned dense layer.
#[derive(Clone, Debug, PartialEq)]
pub struct OwnedLayer {
    /// Inputs.
    pub n_in: u16,
    /// Outputs.
    pub n_out: u16,
    /// ReLU after the layer.
    pub relu: bool,
    /// The tensors.
    pub t: OwnedTensors,
}

impl OwnedLayer {
    /// An f32 layer from its weights (row-major `[n_out][n_in]`) and bias.
    pub fn f32(n_in: u16, n_out: u16, relu: bool, w: &[f32], b: &[f32]) -> OwnedLayer {
        OwnedLayer {
            n_in,
            n_out,
            relu,
            t: OwnedTensors::F32 {
                w: le_bytes(w),
                b: le_bytes(b),
            },
        }
    }

    fn view(&self) -> Layer<'_> {
        let tensors = match &self.t {
            OwnedTensors::F32 { w, b } => Tensors::F32 {
                weights: w,
                bias: b,
            },
            OwnedTensors::I8 { w, b, in_zero, out } => Tensors::I8 {
                weights: w,
                bias: b,
                in_zero: *in_zero,
                output: match out {
                    OwnedOut::Requant { q, shift, out_zero } => I8Output::Requant {
                        multiplier: q,
                        shift,
                        out_zero: *out_zero,
                    },
                    OwnedOut::Dequant { scale } => I8Output::Dequant { scale },
                },
            },
        };
        Layer {
            n_in: self.n_in,
            n_out: self.n_out,
            relu: self.relu,
            tensors,
        }
    }
}

/// One owned network.
#[derive(Clone, Debug, PartialEq)]
pub struct OwnedNet {
    /// int8: scale of the input tensor; f32: 1.0.
    pub input_scale: f32,
    /// int8: zero point of the input tensor; f32: 0.
    pub input_zero: i8,
    /// Layers, input first.
    pub layers: Vec<OwnedLayer>,
}

impl OwnedNet {
    /// An f32 network (input scale 1, zero point 0).
    pub fn f32(layers: Vec<OwnedLayer>) -> OwnedNet {
        OwnedNet {
            input_scale: 1.0,
            input_zero: 0,
            layers,
        }
    }

    /// The network as `shield_core` borrows it. Layers past `MAX_LAYERS` are left out (the
    /// writer of [`OwnedBundle::write`] refuses such a network instead).
    pub fn view(&self) -> Network<'_> {
        let mut layers = heapless::Vec::new();
        for l in &self.layers {
            if layers.push(l.view()).is_err() {
                break;
            }
        }
        Network {
            input_scale: self.input_scale,
            input_zero: self.input_zero,
            layers,
        }
    }
}

/// An owned bundle: header plus four or five networks.
#[derive(Clone, Debug, PartialEq)]
pub struct OwnedBundle {
    /// Header.
    pub header: Header,
    /// DRC trunk.
    pub trunk: OwnedNet,
    /// DRC μ head.
    pub mu: OwnedNet,
    /// DRC log-σ head.
    pub log_sigma: OwnedNet,
    /// Shield policy.
    pub shield: OwnedNet,
    /// Main policy, optional.
    pub main: Option<OwnedNet>,
}

/// Why an owned bundle could not be written.
#[derive(Clone, Debug, PartialEq)]
pub enum BuildError {
    /// A network has more layers than a bundle holds.
    TooManyLayers {
        /// Which network.
        net: NetId,
        /// Its layers.
        layers: usize,
    },
    /// `shield_core::write_bundle` refused the parts (the parser's rules).
    Write(WriteError),
}

impl fmt::Display for BuildError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BuildError::TooManyLayers { net, layers } => write!(
                f,
                "{} has {layers} layers, a bundle holds at most {MAX_LAYERS}",
                net.name()
            ),
            BuildError::Write(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for BuildError {}

impl OwnedBundle {
    /// The parts as the writer takes them (borrowing `self`).
    pub fn parts(&self) -> BundleParts<'_> {
        BundleParts {
            header: self.header.clone(),
            drc: Drc {
                trunk: self.trunk.view(),
                mu: self.mu.view(),
                log_sigma: self.log_sigma.view(),
            },
            shield: self.shield.view(),
            main: self.main.as_ref().map(OwnedNet::view),
            faults: None,
            line_search: shield_core::LineSearchRule::Scan,
        }
    }

    /// The bundle bytes, validated by `shield_core::write_bundle` (the parser's rules).
    ///
    /// # Errors
    /// [`BuildError`]: too many layers in a network, or the writer's refusal.
    pub fn write(&self) -> Result<Vec<u8>, BuildError> {
        let nets = [
            (NetId::Trunk, Some(&self.trunk)),
            (NetId::MuHead, Some(&self.mu)),
            (NetId::LogSigmaHead, Some(&self.log_sigma)),
            (NetId::Shield, Some(&self.shield)),
            (NetId::Main, self.main.as_ref()),
        ];
        for (net, n) in nets {
            if let Some(n) = n.filter(|n| n.layers.len() > MAX_LAYERS) {
                return Err(BuildError::TooManyLayers {
                    net,
                    layers: n.layers.len(),
                });
            }
        }
        write_parts(&self.parts()).map_err(BuildError::Write)
    }

    /// [`OwnedBundle::write`] for parts known to be valid (tests, synthetic bundles).
    ///
    /// # Panics
    /// If [`OwnedBundle::write`] fails: the caller built invalid parts.
    pub fn to_bytes(&self) -> Vec<u8> {
        match self.write() {
            Ok(b) => b,
            Err(e) => panic!("owned bundle is not valid: {e}"),
        }
    }
}

/// `shield_core::write_bundle` into a fresh `Vec` of exactly the bundle's length.
///
/// # Errors
/// The writer's.
pub fn write_parts(parts: &BundleParts<'_>) -> Result<Vec<u8>, WriteError> {
    let mut out = vec![0u8; encoded_len(parts)];
    let n = write_bundle(parts, &mut out)?;
    out.truncate(n);
    Ok(out)
}

/// Why [`with_margin`] refused.
#[derive(Clone, Debug, PartialEq)]
pub enum MarginError {
    /// The margin is negative or not finite.
    Margin(f32),
    /// The input is not a bundle.
    Parse(BundleError),
    /// The writer refused the rewritten parts.
    Write(WriteError),
}

impl fmt::Display for MarginError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MarginError::Margin(m) => write!(
                f,
                "margin {m}: must be finite and >= 0 (it is added to the certificate; a negative \
                 margin would let more actions pass than the trained threshold)"
            ),
            MarginError::Parse(e) => write!(f, "not a bundle: {e}"),
            MarginError::Write(e) => write!(f, "rewriting the bundle with the new margin: {e}"),
        }
    }
}

impl std::error::Error for MarginError {}

/// `bundle` with its margin δ set to `margin` (in the certificate's units, those of `z_beta`):
/// the line search then accepts a candidate only when `z_beta + δ ≤ eval_threshold`, and the
/// training switch likewise. The weights and every other header field are kept; the bundle is
/// rewritten by shield-core's writer, so it gets a fresh CRC and passes the parser's rules.
///
/// # Errors
/// [`MarginError`]: a margin that is negative or not finite (a negative margin would loosen the
/// certificate, which is never what a safety margin is for), a bundle that does not parse, or the
/// writer's refusal.
pub fn with_margin(bundle: &[u8], margin: f32) -> Result<Vec<u8>, MarginError> {
    if !margin.is_finite() || margin < 0.0 {
        return Err(MarginError::Margin(margin));
    }
    let parsed = Bundle::parse(bundle).map_err(MarginError::Parse)?;
    let mut parts = parsed.parts().clone();
    parts.header.margin = margin;
    write_parts(&parts).map_err(MarginError::Write)
}
