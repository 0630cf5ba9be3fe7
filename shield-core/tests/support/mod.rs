//! Dev-only support shared by tests, examples and benches (included with `#[path]`, std is fine):
//! deterministic synthetic networks from a seed, exported both as an f32 bundle and as an int8
//! bundle quantized from the same f32 weights (per-channel symmetric weights, calibrated
//! per-tensor activations, `quantize_multiplier` from the crate). The host exporter does the real
//! thing later; this is the minimum the tests need.
#![allow(
    dead_code,
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::indexing_slicing,
    clippy::needless_range_loop
)]

pub mod golden_gen;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shield_core::{
    quantize_multiplier, write_bundle, Bundle, BundleParts, Drc, Header, I8Output, Layer, Network,
    Precision, Provenance, Rounding, Tensors,
};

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

/// Owned tensors of one layer in bundle encoding.
#[derive(Clone, Debug)]
pub enum OwnedTensors {
    F32 {
        w: Vec<u8>,
        b: Vec<u8>,
    },
    I8 {
        w: Vec<u8>,
        b: Vec<u8>,
        in_zero: i8,
        out: OwnedOut,
    },
}

#[derive(Clone, Debug)]
pub enum OwnedOut {
    Requant {
        q: Vec<u8>,
        shift: Vec<u8>,
        out_zero: i8,
    },
    Dequant {
        scale: Vec<u8>,
    },
}

#[derive(Clone, Debug)]
pub struct OwnedLayer {
    pub n_in: u16,
    pub n_out: u16,
    pub relu: bool,
    pub t: OwnedTensors,
    /// int8 only: the real scales behind the integers (for the quantization-error bound).
    pub meta: Option<QMeta>,
}

/// Real-valued quantization parameters of one int8 layer.
#[derive(Clone, Debug)]
pub struct QMeta {
    pub input: QParams,
    pub w_scales: Vec<f32>,
    /// Output tensor params (requantizing layers only).
    pub output: Option<QParams>,
}

#[derive(Clone, Debug)]
pub struct OwnedNet {
    pub input_scale: f32,
    pub input_zero: i8,
    pub layers: Vec<OwnedLayer>,
}

impl OwnedNet {
    pub fn view(&self) -> Network<'_> {
        let mut layers = heapless::Vec::new();
        for l in &self.layers {
            let tensors = match &l.t {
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
            layers
                .push(Layer {
                    n_in: l.n_in,
                    n_out: l.n_out,
                    relu: l.relu,
                    tensors,
                })
                .unwrap();
        }
        Network {
            input_scale: self.input_scale,
            input_zero: self.input_zero,
            layers,
        }
    }
}

/// An owned bundle: header plus five (or four) networks; `parts()` borrows it for the writer.
#[derive(Clone, Debug)]
pub struct Owned {
    pub header: Header,
    pub trunk: OwnedNet,
    pub mu: OwnedNet,
    pub log_sigma: OwnedNet,
    pub shield: OwnedNet,
    pub main: Option<OwnedNet>,
}

impl Owned {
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
        }
    }

    /// Validated bytes via `write_bundle`.
    pub fn to_bytes(&self) -> Vec<u8> {
        let parts = self.parts();
        let mut out = vec![0u8; shield_core::encoded_len(&parts)];
        let n = write_bundle(&parts, &mut out).expect("synthetic bundle is valid");
        out.truncate(n);
        out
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
        let le = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        OwnedNet {
            input_scale: 1.0,
            input_zero: 0,
            layers: net
                .layers
                .iter()
                .map(|l| OwnedLayer {
                    n_in: l.n_in as u16,
                    n_out: l.n_out as u16,
                    relu: l.relu,
                    t: OwnedTensors::F32 {
                        w: le(&l.w),
                        b: le(&l.b),
                    },
                    meta: None,
                })
                .collect(),
        }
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
        let (mu, _, _) = quantize_net(&self.mu, &trunk_out, Some(tq), true);
        let (log_sigma, _, _) = quantize_net(&self.log_sigma, &trunk_out, Some(tq), true);
        let (shield, _, _) = quantize_net(&self.shield, &obs_in, None, true);
        let main = self
            .main
            .as_ref()
            .map(|m| quantize_net(m, &obs_in, None, true).0);
        let mut header = self.header.clone();
        header.precision = Precision::Int8;
        Owned {
            header,
            trunk,
            mu,
            log_sigma,
            shield,
            main,
        }
    }
}

/// Per-tensor asymmetric int8 parameters covering `[lo, hi]` (0 always included), with headroom.
#[derive(Clone, Copy, Debug)]
pub struct QParams {
    pub scale: f32,
    pub zero: i8,
}

pub fn qparams(lo: f32, hi: f32) -> QParams {
    let (lo, hi) = (lo.min(0.0) * 1.25, hi.max(0.0) * 1.25);
    let scale = ((hi - lo) / 255.0).max(1e-6);
    let zero = (-128.0 - lo / scale).round().clamp(-128.0, 127.0) as i8;
    QParams { scale, zero }
}

fn range(xs: &[Vec<f32>]) -> (f32, f32) {
    xs.iter()
        .flatten()
        .fold((0.0f32, 0.0f32), |(lo, hi), &x| (lo.min(x), hi.max(x)))
}

/// Quantize one network: returns the int8 network, its output tensor params (requant layers)
/// and its f32 outputs on the calibration inputs (to calibrate a network fed by it).
fn quantize_net(
    net: &FNet,
    calib_in: &[Vec<f32>],
    input: Option<QParams>,
    dequant_last: bool,
) -> (OwnedNet, QParams, Vec<Vec<f32>>) {
    let input = input.unwrap_or_else(|| {
        let (lo, hi) = range(calib_in);
        qparams(lo, hi)
    });
    let all: Vec<Vec<Vec<f32>>> = calib_in.iter().map(|x| net.forward_all(x)).collect();
    let mut cur = input;
    let mut layers = Vec::new();
    let n = net.layers.len();
    for (li, l) in net.layers.iter().enumerate() {
        let mut w = Vec::with_capacity(l.n_in * l.n_out);
        let mut b = Vec::with_capacity(4 * l.n_out);
        let mut w_scales = Vec::with_capacity(l.n_out);
        for c in 0..l.n_out {
            let row = &l.w[c * l.n_in..(c + 1) * l.n_in];
            let maxabs = row.iter().fold(0.0f32, |m, x| m.max(x.abs()));
            let sw = if maxabs > 0.0 { maxabs / 127.0 } else { 1.0 };
            w_scales.push(sw);
            w.extend(
                row.iter()
                    .map(|x| ((x / sw).round().clamp(-127.0, 127.0) as i8) as u8),
            );
            let bias_scale = f64::from(cur.scale) * f64::from(sw);
            let limit = (1i64 << 31) - 1 - (l.n_in as i64) * 127 * 255;
            let bq = (f64::from(l.b[c]) / bias_scale)
                .round()
                .clamp(-(limit as f64), limit as f64) as i32;
            b.extend(bq.to_le_bytes());
        }
        let is_last = li + 1 == n;
        let (out, output) = if is_last && dequant_last {
            let scale = w_scales
                .iter()
                .flat_map(|sw| (cur.scale * sw).to_le_bytes())
                .collect();
            (OwnedOut::Dequant { scale }, None)
        } else {
            let outs: Vec<Vec<f32>> = all.iter().map(|o| o[li].clone()).collect();
            let (lo, hi) = range(&outs);
            let oq = qparams(lo, hi);
            let mut q = Vec::new();
            let mut shift = Vec::new();
            for sw in &w_scales {
                let m = f64::from(cur.scale) * f64::from(*sw) / f64::from(oq.scale);
                let (qm, s) = quantize_multiplier(m);
                q.extend(qm.to_le_bytes());
                shift.push(s as u8);
            }
            let out = OwnedOut::Requant {
                q,
                shift,
                out_zero: oq.zero,
            };
            (out, Some(oq))
        };
        layers.push(OwnedLayer {
            n_in: l.n_in as u16,
            n_out: l.n_out as u16,
            relu: l.relu,
            t: OwnedTensors::I8 {
                w,
                b,
                in_zero: cur.zero,
                out,
            },
            meta: Some(QMeta {
                input: cur,
                w_scales,
                output,
            }),
        });
        cur = output.unwrap_or(cur);
    }
    let outs = all.iter().map(|o| o[n - 1].clone()).collect();
    (
        OwnedNet {
            input_scale: input.scale,
            input_zero: input.zero,
            layers,
        },
        cur,
        outs,
    )
}
