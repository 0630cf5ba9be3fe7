//! int8 export: turn an f32 bundle into an int8 bundle (TFLite-Micro / CMSIS-NN scheme, see
//! `host-trainer/README-export.md`) with the same header semantics except `precision = Int8` and
//! `rounding = Double`.
//!
//! The quantizer itself (per-channel symmetric int8 weights, i32 bias at `s_in·s_w,c`, per-tensor
//! activations covering a range widened by [`HEADROOM`], `quantize_multiplier` multipliers,
//! dequantizing final layers) and the owned bundle it writes are `bundle-build`'s, shared with
//! firmware-sim and shield-core's tests. This module chooses the activation ranges: the f32 range
//! each tensor takes on a fixed, seeded plant sample ([`observation_sample`]) or on a run's
//! buffers (`crate::calibrate`), optionally clipped to a coverage and with input equalization.
//!
//! "Without calibration": the margin δ of the f32 bundle is kept as it is; no data-fitted allowance
//! for the quantization error is added. The sample only sets activation ranges.

use std::fmt;

use crate::stats::nearest_rank;
use bundle_build::{quantize_network, BuildError, F32Weights, LayerError, OwnedBundle, OwnedNet};
pub use bundle_build::{TensorQuant, HEADROOM, MIN_MULTIPLIER, MIN_SPAN};
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shield_core::fmlp::{reference::dense_f32, F32Layer};
use shield_core::{Bundle, BundleError, Header, NetId, Network, Precision, Rounding};
use tasks::{EpisodeMode, Policy, RandomPolicy, TaskId, ZeroPolicy};

/// Observations in the default activation-range sample.
pub const DEFAULT_SAMPLES: usize = 4096;
/// Default seed of the sample.
pub const DEFAULT_SEED: u64 = 0;
/// The sample is spread over at least this many episodes (each contributes at most
/// `ceil(samples / EPISODES)` consecutive states).
pub const EPISODES: usize = 16;
/// What to quantize against.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct QuantizeOptions {
    /// Task whose plant generates the sample; `None`: the task named in the bundle header.
    pub task: Option<TaskId>,
    /// Observations in the sample.
    pub samples: usize,
    /// Seed of the sample (episode seeds, random-policy seeds, actions).
    pub seed: u64,
}

impl Default for QuantizeOptions {
    fn default() -> Self {
        QuantizeOptions {
            task: None,
            samples: DEFAULT_SAMPLES,
            seed: DEFAULT_SEED,
        }
    }
}

/// Why a bundle could not be quantized. Every variant names what to change.
#[derive(Clone, Debug, PartialEq)]
pub enum QuantizeError {
    /// The input is not a valid bundle.
    Parse(BundleError),
    /// The input is already quantized (only f32 bundles are exported).
    NotF32 {
        /// Precision found in the header.
        precision: Precision,
    },
    /// The header's task name is not a known task and no task was given.
    UnknownTask {
        /// Name in the header.
        name: String,
    },
    /// The task's plant does not match the bundle's dimensions.
    TaskMismatch {
        /// Task used for the sample.
        task: TaskId,
        /// `"obs_dim"` or `"act_dim"`.
        field: &'static str,
        /// Value in the bundle.
        bundle: usize,
        /// Value of the task.
        task_value: usize,
    },
    /// `samples == 0`.
    NoSamples,
    /// The f32 network produced NaN or ∞ on the sample.
    NonFiniteActivation {
        /// Network.
        net: NetId,
        /// Layer (0-based).
        layer: usize,
    },
    /// `s_in·s_w,c / s_out >= 2³⁰`: not representable as `(q, shift)` with `shift <= 30` (huge
    /// weights, or a huge bias that forced a large weight scale, next to a narrow output range).
    MultiplierOverflow {
        /// Network.
        net: NetId,
        /// Layer (0-based).
        layer: usize,
        /// Output channel.
        channel: usize,
        /// The real multiplier.
        multiplier: f64,
    },
    /// `s_in·s_w,c` is zero or not finite in f32 (final dequantizing layer).
    DequantScale {
        /// Network.
        net: NetId,
        /// Layer (0-based).
        layer: usize,
        /// Output channel.
        channel: usize,
    },
    /// The writer rejected the int8 parts (a bug in this exporter: report it).
    Write(BuildError),
}

impl fmt::Display for QuantizeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use QuantizeError as E;
        match self {
            E::Parse(e) => write!(f, "input bundle does not parse: {e}"),
            E::NotF32 { precision } => write!(
                f,
                "input bundle is {precision:?}, not F32: quantize the f32 bundle the trainer exported"
            ),
            E::UnknownTask { name } => write!(
                f,
                "bundle task {name:?} is not a known task: pass --task to choose the plant that generates the sample"
            ),
            E::TaskMismatch { task, field, bundle, task_value } => write!(
                f,
                "task {task} has {field} = {task_value} but the bundle has {bundle}: pass the --task the bundle was trained on"
            ),
            E::NoSamples => write!(f, "--samples must be at least 1"),
            E::NonFiniteActivation { net, layer } => write!(
                f,
                "{} layer {layer}: the f32 network gives NaN or infinity on the sample; the weights are unusable",
                net.name()
            ),
            E::MultiplierOverflow { net, layer, channel, multiplier } => write!(
                f,
                "{} layer {layer} channel {channel}: multiplier {multiplier:e} >= 2^30 is not representable; the channel's weights or bias are huge next to the layer's output range on the sample (a larger or more varied --samples widens the range)",
                net.name()
            ),
            E::DequantScale { net, layer, channel } => write!(
                f,
                "{} layer {layer} channel {channel}: dequantization scale s_in*s_w is zero or not finite in f32",
                net.name()
            ),
            E::Write(e) => write!(f, "bundle writer rejected the int8 bundle (exporter bug): {e}"),
        }
    }
}

impl std::error::Error for QuantizeError {}

/// The real-valued parameters behind one int8 layer (for error bounds and reports).
pub type LayerQuant = bundle_build::LayerMeta;

/// The parameters of one network.
#[derive(Clone, Debug, PartialEq)]
pub struct NetQuant {
    /// Which network.
    pub net: NetId,
    /// Per layer, input first.
    pub layers: Vec<LayerQuant>,
}

/// The int8 bundle and how it was made.
#[derive(Clone, Debug, PartialEq)]
pub struct Quantized {
    /// The bundle bytes (validated by `write_bundle`).
    pub bytes: Vec<u8>,
    /// Parameters of trunk, μ head, log-σ head, shield policy and (if present) main policy.
    pub nets: Vec<NetQuant>,
    /// Task that generated the sample.
    pub task: TaskId,
    /// Observations in the sample.
    pub samples: usize,
}

impl Quantized {
    /// Parameters of network `net`.
    pub fn net(&self, net: NetId) -> Option<&NetQuant> {
        self.nets.iter().find(|n| n.net == net)
    }
}

/// An action uniform in `[low, high]`, one draw per component in order.
pub fn uniform_action(low: &[f32], high: &[f32], rng: &mut impl Rng) -> Vec<f32> {
    low.iter()
        .zip(high)
        .map(|(&lo, &hi)| lo + (hi - lo) * rng.random::<f32>())
        .collect()
}

/// The activation-range sample: `samples` raw observations of `task` (Eval mode, so episodes do
/// not stop at a violation) and one action per observation, uniform in `[act_low, act_high]`.
///
/// From `ChaCha8Rng::seed_from_u64(seed)`: episodes `e = 0, 1, …` each draw a reset seed, then
/// even episodes follow a uniform random policy (its seed drawn next), odd ones the zero action;
/// each contributes its states from the reset on, at most `ceil(samples / EPISODES)` of them,
/// until `samples` are collected. Then one action per observation is drawn in order.
pub fn observation_sample(
    task: TaskId,
    samples: usize,
    seed: u64,
    act_low: &[f32],
    act_high: &[f32],
) -> (Vec<Vec<f32>>, Vec<Vec<f32>>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut env = tasks::make(task, EpisodeMode::Eval);
    let spec = env.spec().clone();
    let per_episode = samples.div_ceil(EPISODES).max(1);
    let mut obs = Vec::with_capacity(samples);
    let mut e = 0usize;
    while obs.len() < samples {
        let reset_seed = rng.next_u64();
        let mut policy: Box<dyn Policy> = if e.is_multiple_of(2) {
            Box::new(RandomPolicy::new(
                &spec.act_low,
                &spec.act_high,
                rng.next_u64(),
            ))
        } else {
            Box::new(ZeroPolicy {
                act_dim: spec.act_dim,
            })
        };
        let mut o = env.reset(reset_seed);
        for t in 0..per_episode.min(samples - obs.len()) {
            obs.push(o.clone());
            let Some(a) = policy.act(&o, t) else { break };
            let step = env.step(&a);
            if step.terminated || step.truncated {
                break;
            }
            o = step.obs;
        }
        e += 1;
    }
    let acts = obs
        .iter()
        .map(|_| uniform_action(act_low, act_high, &mut rng))
        .collect();
    (obs, acts)
}

/// Quantize the f32 bundle `f32_bytes` (see the module docs for the scheme and the sample).
///
/// # Errors
/// [`QuantizeError`]: bad or non-f32 input, unknown or mismatched task, a channel whose
/// multiplier, bias or scale is not representable (named by network, layer and channel).
pub fn quantize_bundle(
    f32_bytes: &[u8],
    opts: &QuantizeOptions,
) -> Result<Quantized, QuantizeError> {
    let (bundle, task) = check_f32_input(f32_bytes, opts.task)?;
    if opts.samples == 0 {
        return Err(QuantizeError::NoSamples);
    }
    let h = bundle.header();
    let (obs, acts) = observation_sample(task, opts.samples, opts.seed, &h.act_low, &h.act_high);
    quantize_with_sample(&bundle, task, &obs, &acts, 1.0, false)
}

/// Parse `f32_bytes` and check it is an f32 bundle of `task` (default: the header's task).
///
/// # Errors
/// [`QuantizeError::Parse`], [`QuantizeError::NotF32`], [`QuantizeError::UnknownTask`],
/// [`QuantizeError::TaskMismatch`].
pub fn check_f32_input(
    f32_bytes: &[u8],
    task: Option<TaskId>,
) -> Result<(Bundle<'_>, TaskId), QuantizeError> {
    let bundle = Bundle::parse(f32_bytes).map_err(QuantizeError::Parse)?;
    let h = bundle.header();
    if h.precision != Precision::F32 {
        return Err(QuantizeError::NotF32 {
            precision: h.precision,
        });
    }
    let task = match task {
        Some(t) => t,
        None => h
            .task
            .parse::<TaskId>()
            .map_err(|_| QuantizeError::UnknownTask {
                name: h.task.to_string(),
            })?,
    };
    let spec = tasks::spec(task);
    for (field, b, t) in [
        ("obs_dim", usize::from(h.obs_dim), spec.obs_dim),
        ("act_dim", usize::from(h.act_dim), spec.act_dim),
    ] {
        if b != t {
            return Err(QuantizeError::TaskMismatch {
                task,
                field,
                bundle: b,
                task_value: t,
            });
        }
    }
    Ok((bundle, task))
}

/// Quantize the f32 `bundle` with activation ranges taken from the given raw observations and
/// actions (one action per observation): the plant sample of [`quantize_bundle`], or a run's
/// buffers (`crate::calibrate`). The header, margin included, is kept. `coverage`: the share of
/// each tensor's sampled values its int8 range must cover (1: all of them, min to max).
/// `equalize`: fold per-component input factors into the normaliser and the first layers (see
/// [`equalization`]); the header's `obs_std` then differs from the f32 bundle's.
///
/// # Errors
/// [`QuantizeError::NoSamples`] on an empty sample, else as [`quantize_bundle`].
pub fn quantize_with_sample(
    bundle: &Bundle<'_>,
    task: TaskId,
    obs: &[Vec<f32>],
    acts: &[Vec<f32>],
    coverage: f64,
    equalize: bool,
) -> Result<Quantized, QuantizeError> {
    if obs.is_empty() || acts.len() != obs.len() {
        return Err(QuantizeError::NoSamples);
    }
    let h = bundle.header();
    let norm: Vec<Vec<f32>> = obs.iter().map(|o| normalise(h, o)).collect();
    // Input equalization: per observation component a factor c_j folded into the normaliser
    // (std_j·c_j) and the first layers' columns (W_·j·c_j), exact in real arithmetic, so that one
    // int8 input scale fits every component (module docs).
    let col = if equalize {
        equalization(&norm, coverage)
    } else {
        vec![1.0; norm.first().map_or(0, Vec::len)]
    };
    let mut header = Header {
        precision: Precision::Int8,
        rounding: Rounding::Double,
        ..h.clone()
    };
    for (s, c) in header.obs_std.iter_mut().zip(&col) {
        *s *= c;
    }
    let norm_q: Vec<Vec<f32>> = obs.iter().map(|o| normalise(&header, o)).collect();
    let with_acts = |xs: &[Vec<f32>]| -> Vec<Vec<f32>> {
        xs.iter()
            .zip(acts)
            .map(|(n, a)| n.iter().chain(a).copied().collect())
            .collect()
    };
    let (trunk_in, trunk_in_q) = (with_acts(&norm), with_acts(&norm_q));
    let input_of = |xs: &[Vec<f32>]| {
        let (lo, hi) = range_clipped(xs, coverage);
        Some(TensorQuant::covering(lo, hi))
    };
    let p = bundle.parts();
    let first = Input {
        quant: input_of(&trunk_in_q),
        col: &col,
    };
    let trunk = quantize_net(
        &p.drc.trunk,
        NetId::Trunk,
        &trunk_in,
        first,
        false,
        coverage,
    )?;
    let feed = Input {
        quant: Some(trunk.out),
        col: &[],
    };
    let mu = quantize_net(
        &p.drc.mu,
        NetId::MuHead,
        &trunk.outputs,
        feed,
        true,
        coverage,
    )?;
    let log_sigma = quantize_net(
        &p.drc.log_sigma,
        NetId::LogSigmaHead,
        &trunk.outputs,
        feed,
        true,
        coverage,
    )?;
    let obs_in = Input {
        quant: input_of(&norm_q),
        col: &col,
    };
    let shield = quantize_net(&p.shield, NetId::Shield, &norm, obs_in, true, coverage)?;
    let main = p
        .main
        .as_ref()
        .map(|m| quantize_net(m, NetId::Main, &norm, obs_in, true, coverage))
        .transpose()?;
    let mut nets = vec![trunk.meta, mu.meta, log_sigma.meta, shield.meta];
    let main = main.map(|m| {
        nets.push(m.meta);
        m.net
    });
    let owned = OwnedBundle {
        header,
        trunk: trunk.net,
        mu: mu.net,
        log_sigma: log_sigma.net,
        shield: shield.net,
        main,
    };
    let bytes = owned.write().map_err(QuantizeError::Write)?;
    Ok(Quantized {
        bytes,
        nets,
        task,
        samples: obs.len(),
    })
}

/// `(obs − mean) / std` in f32, the operation shield-core applies before every network.
pub fn normalise(h: &Header, obs: &[f32]) -> Vec<f32> {
    obs.iter()
        .zip(h.obs_mean.iter().zip(h.obs_std.iter()))
        .map(|(o, (m, s))| (o - m) / s)
        .collect()
}

/// Every layer's f32 outputs of `net` on input `x` (shield-core's reference kernel, so the same
/// bits the f32 bundle computes). f32 layers only: int8 layers give an empty output.
pub fn f32_layer_outputs(net: &Network<'_>, x: &[f32]) -> Vec<Vec<f32>> {
    let mut outs: Vec<Vec<f32>> = Vec::with_capacity(net.layers.len());
    for layer in &net.layers {
        let Some(l) = F32Layer::of(layer) else {
            outs.push(Vec::new());
            continue;
        };
        let mut y = vec![0.0f32; l.n_out];
        dense_f32(&l, outs.last().map_or(x, Vec::as_slice), &mut y);
        outs.push(y);
    }
    outs
}

struct NetResult {
    net: OwnedNet,
    meta: NetQuant,
    /// Output tensor of the last requantizing layer (the trunk's feeds the heads).
    out: TensorQuant,
    /// f32 outputs of the last layer on the sample (inputs of the networks fed by this one).
    outputs: Vec<Vec<f32>>,
}

/// The input of a network being quantized: its tensor parameters when another network produces
/// it or they were computed from the equalized inputs, and the equalization factors of its first
/// layer's leading columns (empty: none).
#[derive(Clone, Copy)]
struct Input<'a> {
    quant: Option<TensorQuant>,
    col: &'a [f32],
}

/// Equalization factors of the normalised observation components: `c_j` = the component's
/// largest magnitude on the sample (within `coverage`), so that each equalized component spans
/// at most `[-1, 1]` like the actions; 1 for a component that is zero on the sample.
fn equalization(norm: &[Vec<f32>], coverage: f64) -> Vec<f32> {
    let d = norm.first().map_or(0, Vec::len);
    (0..d)
        .map(|j| {
            let v: Vec<Vec<f32>> = vec![norm.iter().map(|x| x[j]).collect()];
            let (lo, hi) = range_clipped(&v, coverage);
            let m = lo.abs().max(hi.abs());
            if m.is_finite() && m > 0.0 {
                m
            } else {
                1.0
            }
        })
        .collect()
}

/// `[lo, hi]` of the values, or with `coverage < 1` the nearest-rank quantiles
/// `(1 − coverage)/2` and `(1 + coverage)/2` (outliers saturate instead of coarsening every
/// other value's resolution). A non-finite value makes the range non-finite either way.
fn range_clipped<'a>(xs: impl IntoIterator<Item = &'a Vec<f32>>, coverage: f64) -> (f32, f32) {
    let mut v: Vec<f32> = xs.into_iter().flatten().copied().collect();
    if v.iter().any(|x| !x.is_finite()) {
        return (f32::NAN, f32::NAN);
    }
    if v.is_empty() {
        return (f32::INFINITY, f32::NEG_INFINITY);
    }
    let n = v.len();
    let tail = (((1.0 - coverage.clamp(0.0, 1.0)) / 2.0) * n as f64).floor() as usize;
    let tail = tail.min((n - 1) / 2);
    if tail == 0 {
        // Min to max: no sort needed (the same order as the sort's, `total_cmp`).
        let lo = v.iter().copied().min_by(f32::total_cmp);
        let hi = v.iter().copied().max_by(f32::total_cmp);
        return (lo.unwrap_or(f32::INFINITY), hi.unwrap_or(f32::NEG_INFINITY));
    }
    v.sort_by(f32::total_cmp);
    (v[tail], v[n - 1 - tail])
}

/// Quantize one f32 network against its f32 activations on `inputs`. `input`: the tensor
/// parameters of its input when another network produces it (heads), else from the inputs' range.
fn quantize_net(
    net: &Network<'_>,
    id: NetId,
    inputs: &[Vec<f32>],
    input: Input<'_>,
    dequant_last: bool,
    coverage: f64,
) -> Result<NetResult, QuantizeError> {
    let col = input.col;
    let input = input.quant.unwrap_or_else(|| {
        let (lo, hi) = range_clipped(inputs, coverage);
        TensorQuant::covering(lo, hi)
    });
    let acts: Vec<Vec<Vec<f32>>> = inputs.iter().map(|x| f32_layer_outputs(net, x)).collect();
    let mut ranges = Vec::with_capacity(net.layers.len());
    let mut weights: Vec<(Vec<f32>, Vec<f32>, F32Layer<'_>)> = Vec::with_capacity(net.layers.len());
    for (li, layer) in net.layers.iter().enumerate() {
        // The parser guarantees every layer of an F32 bundle has f32 tensors.
        let Some(l) = F32Layer::of(layer) else {
            return Err(QuantizeError::NotF32 {
                precision: Precision::Int8,
            });
        };
        let (lo, hi) = range_clipped(acts.iter().map(|a| &a[li]), coverage);
        if !(lo.is_finite() && hi.is_finite()) {
            return Err(QuantizeError::NonFiniteActivation { net: id, layer: li });
        }
        ranges.push((lo, hi));
        let mut w = f32s(l.w);
        if li == 0 && col.iter().any(|&c| c != 1.0) {
            // Input equalization: column j < col.len() multiplied by col[j].
            for (i, v) in w.iter_mut().enumerate() {
                *v *= col.get(i % l.n_in).copied().unwrap_or(1.0);
            }
        }
        weights.push((w, f32s(l.b), l));
    }
    let layers: Vec<F32Weights<'_>> = weights
        .iter()
        .map(|(w, b, l)| F32Weights {
            n_in: l.n_in,
            n_out: l.n_out,
            relu: l.relu,
            w,
            b,
        })
        .collect();
    let q = quantize_network(&layers, input, &ranges, dequant_last).map_err(|e| {
        let layer = e.layer;
        match e.error {
            LayerError::MultiplierOverflow {
                channel,
                multiplier,
            } => QuantizeError::MultiplierOverflow {
                net: id,
                layer,
                channel,
                multiplier,
            },
            LayerError::DequantScale { channel } => QuantizeError::DequantScale {
                net: id,
                layer,
                channel,
            },
        }
    })?;
    let outputs = acts
        .into_iter()
        .map(|mut a| a.pop().unwrap_or_default())
        .collect();
    Ok(NetResult {
        net: q.net,
        meta: NetQuant {
            net: id,
            layers: q.meta,
        },
        out: q.out,
        outputs,
    })
}

/// Little-endian f32 bytes as values.
fn f32s(bytes: &[u8]) -> Vec<f32> {
    bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

/// How often an int8 bundle decides as its f32 original on held-out states (Eval-mode `filter`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Agreement {
    /// States compared.
    pub states: usize,
    /// Both intervene or both execute the proposed action (the `k = 1` test).
    pub same_branch: usize,
    /// Same `k` from the line search.
    pub same_k: usize,
    /// States whose f32 certificate clears the threshold by more than the int8 certificate error
    /// there, `|Z_f32(a) + δ − thr| > |Z_i8(a) − Z_f32(a)|`: on these the branch cannot differ.
    pub clear: usize,
    /// Of the clear states, those whose branch differs anyway (0 unless a decision is inconsistent
    /// with its certificate).
    pub clear_but_different: usize,
    /// Largest `|Z_i8 − Z_f32|` of the proposed action.
    pub max_dz: f32,
    /// Median and 95th percentile (nearest rank) of `|Z_i8 − Z_f32|`.
    pub dz_p50_p95: (f32, f32),
    /// Largest difference of an executed action component.
    pub max_da: f32,
}

/// Compare `int8` against `f32` on `states` held-out states: observations from
/// [`observation_sample`]`(task, states, seed, ..)`, actions uniform in the bounds from
/// `ChaCha8Rng::seed_from_u64(seed ^ 0xA11CE)`, both bundles' Eval-mode `filter`.
///
/// # Errors
/// A filter error of either bundle (e.g. wrong dimensions for `task`).
pub fn agreement(
    f32: &Bundle<'_>,
    int8: &Bundle<'_>,
    task: TaskId,
    states: usize,
    seed: u64,
) -> Result<Agreement, shield_core::FilterError> {
    let h = f32.header();
    let (obs, _) = observation_sample(task, states, seed, &h.act_low, &h.act_high);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xA11CE);
    let mut r = Agreement {
        states: obs.len(),
        ..Agreement::default()
    };
    let mut dzs = Vec::with_capacity(obs.len());
    for o in &obs {
        let a = uniform_action(&h.act_low, &h.act_high, &mut rng);
        let (zf, zq) = (f32.z_beta(o, &a)?, int8.z_beta(o, &a)?);
        let df = f32.filter(o, &a, shield_core::Mode::Eval)?;
        let dq = int8.filter(o, &a, shield_core::Mode::Eval)?;
        let dz = (zq - zf).abs();
        let same = df.intervened == dq.intervened;
        r.same_branch += usize::from(same);
        r.same_k += usize::from(df.k == dq.k);
        if (zf + h.margin - h.eval_threshold).abs() > dz {
            r.clear += 1;
            r.clear_but_different += usize::from(!same);
        }
        r.max_dz = r.max_dz.max(dz);
        dzs.push(dz);
        for (x, y) in df.action().iter().zip(dq.action()) {
            r.max_da = r.max_da.max((x - y).abs());
        }
    }
    dzs.sort_by(f32::total_cmp);
    r.dz_p50_p95 = (nearest_rank(&dzs, 50.0), nearest_rank(&dzs, 95.0));
    Ok(r)
}
