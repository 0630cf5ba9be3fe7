//! Dev-only support shared by tests, examples and benches (included with `#[path]`, std is fine):
//! deterministic synthetic networks from a seed, exported both as an f32 bundle and as an int8
//! bundle quantized from the same f32 weights with the host's quantizer (`bundle-build`: owned
//! bundles, per-channel symmetric weights, per-tensor activations covering the range of random
//! calibration inputs).
#![allow(
    dead_code,
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::indexing_slicing,
    clippy::needless_range_loop
)]

pub mod golden_gen;

use bundle_build::{quantize_network, F32Weights};
pub use bundle_build::{
    LayerMeta, OwnedBundle as Owned, OwnedLayer, OwnedNet, OwnedOut, OwnedTensors, TensorQuant,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shield_core::{Bundle, Header, Precision, Provenance, Rounding};

/// Recompute a bundle's CRC after editing its bytes, so the edit reaches the checks behind the
/// CRC (shorter than a CRC: unchanged).
pub fn recrc(bytes: &mut [u8]) {
    if bytes.len() >= 4 {
        let n = bytes.len() - 4;
        let crc = shield_core::crc32(&bytes[..n]);
        bytes[n..].copy_from_slice(&crc.to_le_bytes());
    }
}

/// A bundle made of `prefix` (its preamble and the first bytes of a body) and `tail`, with the
/// preamble's body length and the CRC made to match: a well-formed frame around a cut or
/// extended body, so that parsing reaches the body's decoder.
#[allow(dead_code)] // not every test binary that includes this module cuts bodies
pub fn rebody(prefix: &[u8], tail: &[u8]) -> Vec<u8> {
    let mut b = prefix.to_vec();
    b.extend_from_slice(tail);
    b.extend_from_slice(&[0; 4]);
    let body = u32::try_from(b.len().saturating_sub(14)).unwrap_or(u32::MAX);
    if b.len() >= 10 {
        b[6..10].copy_from_slice(&body.to_le_bytes());
    }
    recrc(&mut b);
    b
}

/// Shape and knobs of a synthetic bundle.
#[derive(Clone, Debug)]
pub struct Spec {
    pub obs: usize,
    pub act: usize,
    pub rows: usize,
    /// Trunk layer widths (all ReLU).
    pub trunk: Vec<usize>,
    /// Hidden widths of each head (ReLU), then a linear layer to `rows`.
    pub head: Vec<usize>,
    /// Hidden widths of the policies (ReLU), then a linear layer to `act`.
    pub policy: Vec<usize>,
    pub with_main: bool,
    pub rounding: Rounding,
    pub line_search_n: u8,
    pub phi_inv_beta: f32,
    pub seed: u64,
}

impl Spec {
    /// The paper's size: obs 27, act 2, 4 rows, hidden 256 (trunk 2 x 256, heads 256, policies 2 x 256).
    pub fn paper(seed: u64) -> Spec {
        Spec {
            obs: 27,
            act: 2,
            rows: 4,
            trunk: vec![256, 256],
            head: vec![256],
            policy: vec![256, 256],
            with_main: true,
            rounding: Rounding::Double,
            line_search_n: 10,
            phi_inv_beta: 2.0,
            seed,
        }
    }

    /// A small bundle with odd widths (fast tests, small golden file).
    pub fn small(seed: u64) -> Spec {
        Spec {
            obs: 7,
            act: 2,
            rows: 3,
            trunk: vec![37, 29],
            head: vec![23],
            policy: vec![31, 17],
            with_main: true,
            rounding: Rounding::Double,
            line_search_n: 10,
            phi_inv_beta: 2.0,
            seed,
        }
    }
}

/// An f32 layer as the generator holds it.
#[derive(Clone, Debug)]
pub struct FLayer {
    pub n_in: usize,
    pub n_out: usize,
    pub relu: bool,
    pub w: Vec<f32>,
    pub b: Vec<f32>,
}

/// An f32 network.
#[derive(Clone, Debug)]
pub struct FNet {
    pub layers: Vec<FLayer>,
}

impl FNet {
    fn random(rng: &mut ChaCha8Rng, n_in: usize, hidden: &[usize], n_out: Option<usize>) -> FNet {
        let mut widths = vec![n_in];
        widths.extend_from_slice(hidden);
        if let Some(o) = n_out {
            widths.push(o);
        }
        let n = widths.len() - 1;
        let layers = (0..n)
            .map(|i| {
                let (a, b) = (widths[i], widths[i + 1]);
                // He-style uniform init keeps activations O(1) through ReLU layers.
                let lim = (6.0 / a as f32).sqrt();
                let w = (0..a * b).map(|_| rng.random_range(-lim..lim)).collect();
                let bias = (0..b).map(|_| rng.random_range(-0.1..0.1)).collect();
                FLayer {
                    n_in: a,
                    n_out: b,
                    relu: n_out.is_none() || i + 1 < n,
                    w,
                    b: bias,
                }
            })
            .collect();
        FNet { layers }
    }

    /// Forward in f32 with the same summation order as `fmlp` (bias first, then j = 0..n_in);
    /// returns every layer's output.
    pub fn forward_all(&self, x: &[f32]) -> Vec<Vec<f32>> {
        let mut outs = Vec::new();
        let mut cur = x.to_vec();
        for l in &self.layers {
            let mut y = vec![0.0f32; l.n_out];
            for c in 0..l.n_out {
                let mut acc = l.b[c];
                for j in 0..l.n_in {
                    acc += l.w[c * l.n_in + j] * cur[j];
                }
                y[c] = if l.relu { acc.max(0.0) } else { acc };
            }
            outs.push(y.clone());
            cur = y;
        }
        outs
    }
}

/// The generated f32 networks plus everything needed to export them.
#[derive(Clone, Debug)]
pub struct Synth {
    pub spec: Spec,
    pub header: Header,
    pub trunk: FNet,
    pub mu: FNet,
    pub log_sigma: FNet,
    pub shield: FNet,
    pub main: Option<FNet>,
}

fn hv<const N: usize>(v: &[f32]) -> heapless::Vec<f32, N> {
    heapless::Vec::from_slice(v).unwrap()
}

impl Synth {
    pub fn new(spec: &Spec) -> Synth {
        let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
        let (obs, act, rows) = (spec.obs, spec.act, spec.rows);
        let act_low: Vec<f32> = (0..act).map(|_| rng.random_range(-2.0..-0.5)).collect();
        let act_high: Vec<f32> = (0..act).map(|_| rng.random_range(0.5..2.0)).collect();
        let obs_mean: Vec<f32> = (0..obs).map(|_| rng.random_range(-1.0..1.0)).collect();
        let obs_std: Vec<f32> = (0..obs).map(|_| rng.random_range(0.5..2.0)).collect();
        let trunk_in = obs + act;
        let trunk = FNet::random(&mut rng, trunk_in, &spec.trunk, None);
        let tw = *spec.trunk.last().unwrap();
        let mu = FNet::random(&mut rng, tw, &spec.head, Some(rows));
        let log_sigma = FNet::random(&mut rng, tw, &spec.head, Some(rows));
        let shield = FNet::random(&mut rng, obs, &spec.policy, Some(act));
        let main = spec
            .with_main
            .then(|| FNet::random(&mut rng, obs, &spec.policy, Some(act)));
        let header = Header {
            precision: Precision::F32,
            rounding: spec.rounding,
            task: heapless::String::try_from("synthetic").unwrap(),
            obs_dim: obs as u8,
            act_dim: act as u8,
            rows: rows as u8,
            act_low: hv(&act_low),
            act_high: hv(&act_high),
            obs_mean: hv(&obs_mean),
            obs_std: hv(&obs_std),
            log_std_min: -4.0,
            log_std_max: 4.0,
            phi_inv_beta: spec.phi_inv_beta,
            beta: 0.977_249_9,
            line_search_n: spec.line_search_n,
            train_threshold: 0.0,
            eval_threshold: 0.0,
            margin: 0.0,
            provenance: Provenance {
                seed: spec.seed,
                env_steps: 0,
                source_rev: heapless::String::try_from("synthetic").unwrap(),
            },
        };
        let mut s = Synth {
            spec: spec.clone(),
            header,
            trunk,
            mu,
            log_sigma,
            shield,
            main,
        };
        s.set_median_thresholds();
        s
    }

    /// A random raw observation (about ±2.5 normaliser std around the mean).
    pub fn random_obs(&self, rng: &mut ChaCha8Rng) -> Vec<f32> {
        (0..self.spec.obs)
            .map(|i| {
                self.header.obs_mean[i] + self.header.obs_std[i] * rng.random_range(-2.5f32..2.5)
            })
            .collect()
    }

    /// A random action inside the bounds.
    pub fn random_act(&self, rng: &mut ChaCha8Rng) -> Vec<f32> {
        (0..self.spec.act)
            .map(|i| rng.random_range(self.header.act_low[i]..self.header.act_high[i]))
            .collect()
    }

    /// Normalised observation exactly as the crate computes it.
    pub fn normalise(&self, obs: &[f32]) -> Vec<f32> {
        obs.iter()
            .enumerate()
            .map(|(i, o)| (o - self.header.obs_mean[i]) / self.header.obs_std[i])
            .collect()
    }

    /// Thresholds at the median f32 certificate of random (obs, act) pairs, so that the
    /// switch and the line search take every branch on random inputs.
    pub fn set_median_thresholds(&mut self) {
        let owned = self.f32_owned();
        let bytes = owned.to_bytes();
        let b = Bundle::parse(&bytes).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(self.spec.seed ^ 0x5EED);
        let mut zs: Vec<f32> = (0..201)
            .map(|_| {
                let o = self.random_obs(&mut rng);
                let a = self.random_act(&mut rng);
                b.z_beta(&o, &a).unwrap()
            })
            .collect();
        zs.sort_by(f32::total_cmp);
        let med = zs[zs.len() / 2];
        self.header.train_threshold = med;
        self.header.eval_threshold = med;
    }

    fn f32_net(net: &FNet) -> OwnedNet {
        OwnedNet::f32(
            net.layers
                .iter()
                .map(|l| OwnedLayer::f32(l.n_in as u16, l.n_out as u16, l.relu, &l.w, &l.b))
                .collect(),
        )
    }

    /// The f32 bundle.
    pub fn f32_owned(&self) -> Owned {
        Owned {
            header: self.header.clone(),
            trunk: Self::f32_net(&self.trunk),
            mu: Self::f32_net(&self.mu),
            log_sigma: Self::f32_net(&self.log_sigma),
            shield: Self::f32_net(&self.shield),
            main: self.main.as_ref().map(Self::f32_net),
        }
    }

    /// The int8 bundle quantized from the same networks, calibrated on `calib` random inputs.
    pub fn int8_owned(&self, calib: usize) -> Owned {
        self.int8_with_meta(calib).0
    }

    /// [`Synth::int8_owned`] and the real-valued parameters behind each int8 layer.
    pub fn int8_with_meta(&self, calib: usize) -> (Owned, Int8Meta) {
        let mut rng = ChaCha8Rng::seed_from_u64(self.spec.seed ^ 0xCA1B);
        let obs_in: Vec<Vec<f32>> = (0..calib)
            .map(|_| self.normalise(&self.random_obs(&mut rng)))
            .collect();
        let trunk_in: Vec<Vec<f32>> = obs_in
            .iter()
            .map(|o| {
                let mut x = o.clone();
                x.extend(self.random_act(&mut rng));
                x
            })
            .collect();
        let (trunk, tq, trunk_out) = quantize_net(&self.trunk, &trunk_in, None, false);
        let mu = quantize_net(&self.mu, &trunk_out, Some(tq), true).0;
        let log_sigma = quantize_net(&self.log_sigma, &trunk_out, Some(tq), true).0;
        let shield = quantize_net(&self.shield, &obs_in, None, true).0;
        let main = self
            .main
            .as_ref()
            .map(|m| quantize_net(m, &obs_in, None, true).0);
        let mut header = self.header.clone();
        header.precision = Precision::Int8;
        let meta = Int8Meta {
            trunk: trunk.meta,
            mu: mu.meta,
            log_sigma: log_sigma.meta,
            shield: shield.meta,
            main: main.as_ref().map(|m| m.meta.clone()),
        };
        let owned = Owned {
            header,
            trunk: trunk.net,
            mu: mu.net,
            log_sigma: log_sigma.net,
            shield: shield.net,
            main: main.map(|m| m.net),
        };
        (owned, meta)
    }
}

/// The quantization parameters of each network of an int8 [`Owned`], layer by layer.
#[derive(Clone, Debug)]
pub struct Int8Meta {
    pub trunk: Vec<LayerMeta>,
    pub mu: Vec<LayerMeta>,
    pub log_sigma: Vec<LayerMeta>,
    pub shield: Vec<LayerMeta>,
    pub main: Option<Vec<LayerMeta>>,
}

/// `[min(0, ·), max(0, ·)]` of the values.
fn range<'a>(xs: impl IntoIterator<Item = &'a Vec<f32>>) -> (f32, f32) {
    xs.into_iter()
        .flatten()
        .fold((0.0f32, 0.0f32), |(lo, hi), &x| (lo.min(x), hi.max(x)))
}

/// Quantize one network against its f32 activations on the calibration inputs (the input tensor
/// from their range unless `input` is given): returns the int8 network with its parameters, its
/// output tensor and its f32 outputs on the inputs (to calibrate a network fed by it).
fn quantize_net(
    net: &FNet,
    calib_in: &[Vec<f32>],
    input: Option<TensorQuant>,
    dequant_last: bool,
) -> (bundle_build::QuantizedNet, TensorQuant, Vec<Vec<f32>>) {
    let input = input.unwrap_or_else(|| {
        let (lo, hi) = range(calib_in);
        TensorQuant::covering(lo, hi)
    });
    let all: Vec<Vec<Vec<f32>>> = calib_in.iter().map(|x| net.forward_all(x)).collect();
    let n = net.layers.len();
    let ranges: Vec<(f32, f32)> = (0..n).map(|li| range(all.iter().map(|o| &o[li]))).collect();
    let layers: Vec<F32Weights<'_>> = net
        .layers
        .iter()
        .map(|l| F32Weights {
            n_in: l.n_in,
            n_out: l.n_out,
            relu: l.relu,
            w: &l.w,
            b: &l.b,
        })
        .collect();
    let q = quantize_network(&layers, input, &ranges, dequant_last).unwrap();
    let out = q.out;
    let outs = all.iter().map(|o| o[n - 1].clone()).collect();
    (q, out, outs)
}
