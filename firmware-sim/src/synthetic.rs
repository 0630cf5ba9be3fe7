//! Synthetic f32 bundles for tests and measurements, built as `bundle_build::OwnedBundle`s:
//! random weights of a chosen hidden width in the contract's shapes (DRC trunk on
//! `[obs, act]`, μ and log-σ heads, shield and main policies), and shields that certify
//! everything as unsafe (so the filter always returns exactly `a_h`) or everything as safe (so it
//! never intervenes: a shield that stops nothing, for `certify`'s negative test).

use bundle_build::{OwnedBundle, OwnedLayer, OwnedNet, OwnedTensors};
use heapless::String;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shield_core::{Bundle, Header, Precision, Provenance, Rounding};
use shield_firmware::bench::{self, Job};
use tasks::TaskId;

/// What the synthetic shield certifies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Certify {
    /// Thresholds at the median `z_beta` of the bench inputs (`shield_firmware::bench`, seed 42):
    /// about half the proposals pass, the rest go through the line search.
    Mixed,
    /// Eval and train thresholds far below any `z_beta`: nothing passes, the action is `a_h`.
    AllUnsafe,
    /// Thresholds far above any `z_beta` (as if `z_beta` were very negative everywhere):
    /// everything passes, at any margin a deployment would use.
    AllSafe,
}

/// Shape and content of a synthetic bundle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Synthetic {
    /// Task whose dimensions and bounds the bundle takes.
    pub task: TaskId,
    /// Hidden width of every network (the paper: 256).
    pub hidden: u16,
    /// Line-search resolution N.
    pub line_search_n: u8,
    /// Certificate behaviour.
    pub certify: Certify,
    /// Include a main policy π.
    pub with_main: bool,
    /// Seed of the weights.
    pub seed: u64,
}

impl Synthetic {
    /// A mixed-certificate bundle for `task`: hidden 64, N = 10, with a main policy.
    pub fn new(task: TaskId) -> Self {
        Synthetic {
            task,
            hidden: 64,
            line_search_n: 10,
            certify: Certify::Mixed,
            with_main: true,
            seed: 1,
        }
    }
}

/// The f32 weights of one network.
struct Weights {
    net: OwnedNet,
}

/// One layer with weights uniform in `±1/√n_in` and biases in `±0.1` (weights drawn first).
fn random_layer(rng: &mut ChaCha8Rng, n_in: u16, n_out: u16, relu: bool) -> OwnedLayer {
    let scale = 1.0 / f32::from(n_in).sqrt();
    let w: Vec<f32> = (0..usize::from(n_in) * usize::from(n_out))
        .map(|_| scale * rng.random_range(-1.0f32..1.0))
        .collect();
    let b: Vec<f32> = (0..n_out)
        .map(|_| 0.1 * rng.random_range(-1.0f32..1.0))
        .collect();
    OwnedLayer::f32(n_in, n_out, relu, &w, &b)
}

/// The weight and bias bytes of an f32 layer (every layer here is f32).
fn f32_tensors(l: &mut OwnedLayer) -> Option<(&mut Vec<u8>, &mut Vec<u8>)> {
    match &mut l.t {
        OwnedTensors::F32 { w, b } => Some((w, b)),
        OwnedTensors::I8 { .. } => None,
    }
}

impl Weights {
    fn mlp(rng: &mut ChaCha8Rng, dims: &[u16]) -> Weights {
        let layers = dims
            .windows(2)
            .enumerate()
            .map(|(i, d)| random_layer(rng, d[0], d[1], i + 2 < dims.len()))
            .collect();
        Weights {
            net: OwnedNet::f32(layers),
        }
    }

    /// The same shapes with every weight and bias 0.0.
    fn zeroed(mut self) -> Weights {
        for l in &mut self.net.layers {
            if let Some((w, b)) = f32_tensors(l) {
                w.fill(0);
                b.fill(0);
            }
        }
        self
    }

    /// Zero weights except a linear law through the ReLU layers: `π_h(obs) = squash(K·obs)`,
    /// `K` row-major `act × obs`. Hidden unit `2i` carries `K_i·obs`, unit `2i + 1` its
    /// negative, the middle layer passes both on, and output `i` is their difference (ReLU(u) −
    /// ReLU(−u) = u), so the law is exact in f32 up to the sums' rounding.
    fn linear_law(mut self, gain: &[f32], obs: usize, act: usize) -> Weights {
        let set = |l: &mut OwnedLayer, row: usize, col: usize, v: f32| {
            let i = 4 * (row * usize::from(l.n_in) + col);
            if let Some(w) = f32_tensors(l).and_then(|(w, _)| w.get_mut(i..i + 4)) {
                w.copy_from_slice(&v.to_le_bytes());
            }
        };
        self = self.zeroed();
        if let [first, middle, last] = &mut self.net.layers[..] {
            for i in 0..act {
                for j in 0..obs {
                    let k = gain.get(i * obs + j).copied().unwrap_or(0.0);
                    set(first, 2 * i, j, k);
                    set(first, 2 * i + 1, j, -k);
                }
                set(middle, 2 * i, 2 * i, 1.0);
                set(middle, 2 * i + 1, 2 * i + 1, 1.0);
                set(last, i, 2 * i, 1.0);
                set(last, i, 2 * i + 1, -1.0);
            }
        }
        self
    }
}

/// The bundle bytes.
///
/// # Panics
/// If the writer refuses the parts (a bug here, not bad input: every field is set in range).
pub fn bundle(s: &Synthetic) -> Vec<u8> {
    build(s, None)
}

/// A bundle whose certificate is one constant `c` everywhere (every certificate weight and bias
/// is zero), with both thresholds at `c + gap`, and whose shield policy is the saturated linear
/// law `π_h(obs) = squash(K·obs)` (`shield_gain` = `K`, row-major `act_dim × obs_dim`, in task
/// units: the normaliser is the identity; all zeros: `a_h` is the centre of the bounds). A
/// candidate passes exactly when `c + δ ≤ c + gap` in f32, i.e. for margins δ up to `gap` (keep
/// `gap` off the margins you test: at equality f32 rounding decides). So below `gap` the shield
/// stops nothing, above it every step is `a_h`: a bundle whose best margin is known. The main
/// policy is random (seeded), as in [`bundle`]. Needs hidden width `>= 2·act_dim` (64 here).
///
/// # Panics
/// As [`bundle`].
pub fn constant_certificate(task: TaskId, gap: f32, shield_gain: &[f32]) -> Vec<u8> {
    build(&Synthetic::new(task), Some((gap, shield_gain)))
}

fn build(s: &Synthetic, constant: Option<(f32, &[f32])>) -> Vec<u8> {
    let spec = tasks::spec(s.task);
    let (obs, act) = (spec.obs_dim as u16, spec.act_dim as u16);
    let rows = spec.n_constraints as u16;
    let h = s.hidden;
    let mut rng = ChaCha8Rng::seed_from_u64(s.seed);
    let trunk = Weights::mlp(&mut rng, &[obs + act, h, h]);
    let mu = Weights::mlp(&mut rng, &[h, h, rows]);
    let log_sigma = Weights::mlp(&mut rng, &[h, h, rows]);
    let shield = Weights::mlp(&mut rng, &[obs, h, h, act]);
    let main = Weights::mlp(&mut rng, &[obs, h, h, act]);
    let (trunk, mu, log_sigma, shield) = match constant {
        Some((_, gain)) => (
            trunk.zeroed(),
            mu.zeroed(),
            log_sigma.zeroed(),
            shield.linear_law(gain, spec.obs_dim, spec.act_dim),
        ),
        None => (trunk, mu, log_sigma, shield),
    };
    let threshold = match s.certify {
        Certify::Mixed => 0.0, // replaced by the median below
        Certify::AllUnsafe => -1.0e30,
        Certify::AllSafe => 1.0e30,
    };
    let header = Header {
        precision: Precision::F32,
        rounding: Rounding::Double,
        task: String::try_from(s.task.name()).unwrap_or_default(),
        obs_dim: obs as u8,
        act_dim: act as u8,
        rows: rows as u8,
        act_low: spec.act_low.iter().copied().collect(),
        act_high: spec.act_high.iter().copied().collect(),
        obs_mean: (0..obs).map(|_| 0.0).collect(),
        obs_std: (0..obs).map(|_| 1.0).collect(),
        log_std_min: -5.0,
        log_std_max: 2.0,
        phi_inv_beta: 1.644_853_6,
        beta: 0.95,
        line_search_n: s.line_search_n,
        train_threshold: threshold,
        eval_threshold: threshold,
        margin: 0.0,
        provenance: Provenance {
            seed: s.seed,
            env_steps: 0,
            source_rev: String::try_from("synthetic").unwrap_or_default(),
        },
    };
    let mut owned = OwnedBundle {
        header,
        trunk: trunk.net,
        mu: mu.net,
        log_sigma: log_sigma.net,
        shield: shield.net,
        main: s.with_main.then_some(main.net),
    };
    let out = owned.to_bytes();
    let threshold = match (constant, s.certify) {
        (Some((gap, _)), _) => constant_z_beta(&out) + gap,
        (None, Certify::Mixed) => median_z_beta(&out),
        (None, _) => return out,
    };
    owned.header.train_threshold = threshold;
    owned.header.eval_threshold = threshold;
    owned.to_bytes()
}

/// The `z_beta` of a bundle whose certificate weights are all zero (at the zero input).
fn constant_z_beta(bytes: &[u8]) -> f32 {
    let bundle = Bundle::parse(bytes).expect("a bundle the writer produced parses");
    let h = bundle.header();
    let obs = vec![0.0f32; usize::from(h.obs_dim)];
    let act = vec![0.0f32; usize::from(h.act_dim)];
    bundle.z_beta(&obs, &act).expect("finite inputs")
}

/// Median `z_beta` over 64 bench inputs (seed 42), the same stream the Cortex-M4 test uses.
fn median_z_beta(bytes: &[u8]) -> f32 {
    let bundle = Bundle::parse(bytes).expect("a bundle the writer produced parses");
    let job = Job {
        count: 64,
        with_main: false,
        seed: 42,
        explicit: false,
    };
    let mut z: Vec<f32> = Vec::new();
    bench::run(&bundle, &job, &[], &mut || 0, &mut |r| {
        if let Ok(v) = r.z_beta {
            z.push(v);
        }
    });
    z.sort_by(f32::total_cmp);
    z.get(z.len() / 2).copied().unwrap_or(0.0)
}
