//! Benchmarks of the `nn` layer and the model ensemble; prints figures (README-nn.md quotes them).
//!
//! `cargo bench -p host-trainer --bench nn` (about 2.5 minutes), or
//! `target/release/deps/nn-* [quick]` (`quick`: short timings and a short long-run check).
//!
//! Shapes are Cartpole-Move's: obs 4, act 1, critic input 5, model targets `[Δs, r]` = 5.

use host_trainer::model::{Ensemble, EnsembleConfig, Prediction};
use host_trainer::nn::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

const OBS: usize = 4;
const ACT: usize = 1;
const BATCH: usize = 256;
const HIDDEN: usize = 256;

fn random(rows: usize, cols: usize, rng: &mut ChaCha8Rng) -> Matrix {
    Matrix::from_vec(
        rows,
        cols,
        (0..rows * cols).map(|_| standard_normal(rng)).collect(),
    )
}

/// Calls `f` until `secs` have passed (after a short warm-up); returns calls per second of wall time.
fn rate(secs: f64, f: impl FnMut()) -> f64 {
    rate_cpu(secs, f).0
}

/// Like [`rate`], also returning calls per second of this thread's CPU time: the machine is shared
/// (2 cores, several engineers compiling), and CPU time is what a call costs when it is not
/// descheduled. CPU time comes from /proc/thread-self/stat (clock ticks; 10 ms resolution).
fn rate_cpu(secs: f64, mut f: impl FnMut()) -> (f64, f64) {
    for _ in 0..10 {
        f();
    }
    let (start, cpu0) = (Instant::now(), thread_cpu_secs());
    let mut n = 0u64;
    while start.elapsed().as_secs_f64() < secs {
        f();
        n += 1;
    }
    let wall = start.elapsed().as_secs_f64();
    let cpu = thread_cpu_secs().map(|c| c - cpu0.unwrap_or(c));
    let per_cpu = cpu.filter(|&c| c > 0.0).map_or(f64::NAN, |c| n as f64 / c);
    (n as f64 / wall, per_cpu)
}

/// User + system CPU seconds of the calling thread (Linux), `None` elsewhere.
fn thread_cpu_secs() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = &stat[stat.rfind(')')? + 2..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "?".into())
}

/// A SAC critic with its optimiser and buffers: 2 x 256 ReLU on `[s, a]`.
struct Critic {
    net: Mlp,
    adam: Adam,
    cache: MlpCache,
    grads: MlpGrads,
    d: Matrix,
}

impl Critic {
    fn new(rng: &mut ChaCha8Rng) -> Self {
        let net = Mlp::new(
            &[OBS + ACT, HIDDEN, HIDDEN, 1],
            Activation::Relu,
            Activation::Identity,
            rng,
        );
        Critic {
            grads: net.zero_grads(),
            net,
            adam: Adam::new(AdamConfig::new(3e-4, 1e-4)),
            cache: MlpCache::default(),
            d: Matrix::default(),
        }
    }

    /// forward + MSE + backward + clip 5 + Adam.
    fn update(&mut self, x: &Matrix, y: &Matrix) -> f32 {
        self.grads.zero();
        let q = self.net.forward(x, &mut self.cache);
        let loss = mse_loss(q, y, &mut self.d);
        self.net
            .backward_params(&mut self.cache, &self.d, &mut self.grads);
        clip_grad_norm(&mut self.grads.tensors_mut(), 5.0);
        self.adam
            .step(&mut self.net.params_mut(), &self.grads.tensors());
        loss
    }
}

/// A squashed-Gaussian SAC actor (2 x 256 ReLU → mean, log σ), updated through a frozen critic:
/// loss = mean(α·log π(a|s) − Q(s, a)), a = tanh(μ + σ·ε).
struct Actor {
    net: Mlp,
    adam: Adam,
    cache: MlpCache,
    grads: MlpGrads,
    critic_cache: MlpCache,
    eps: Matrix,
    act: Matrix,
    sa: Matrix,
    d_q: Matrix,
    d_out: Matrix,
}

impl Actor {
    fn new(rng: &mut ChaCha8Rng) -> Self {
        let net = Mlp::new(
            &[OBS, HIDDEN, HIDDEN, 2 * ACT],
            Activation::Relu,
            Activation::Identity,
            rng,
        );
        Actor {
            grads: net.zero_grads(),
            net,
            adam: Adam::new(AdamConfig::new(1e-4, 1e-4)),
            cache: MlpCache::default(),
            critic_cache: MlpCache::default(),
            eps: Matrix::default(),
            act: Matrix::default(),
            sa: Matrix::default(),
            d_q: Matrix::default(),
            d_out: Matrix::default(),
        }
    }

    fn update(&mut self, obs: &Matrix, critic: &Mlp, rng: &mut ChaCha8Rng, alpha: f32) {
        let n = obs.rows();
        self.eps.resize(n, ACT);
        self.eps
            .as_mut_slice()
            .iter_mut()
            .for_each(|e| *e = standard_normal(rng));
        self.grads.zero();
        let out = self.net.forward(obs, &mut self.cache).clone();
        self.act.resize(n, ACT);
        for r in 0..n {
            for j in 0..ACT {
                let (mu, ls) = (out.get(r, j), out.get(r, ACT + j).clamp(-6.0, 4.0));
                self.act
                    .set(r, j, (mu + ls.exp() * self.eps.get(r, j)).tanh());
            }
        }
        self.sa.hcat_into(obs, &self.act);
        critic.forward(&self.sa, &mut self.critic_cache);
        // d(−mean Q)/dQ = −1/n, back through the frozen critic to the action columns.
        self.d_q.resize(n, 1);
        self.d_q.fill(-1.0 / n as f32);
        let d_sa = critic.backward_input(&mut self.critic_cache, &self.d_q);
        self.d_out.resize(n, 2 * ACT);
        for r in 0..n {
            for j in 0..ACT {
                let a = self.act.get(r, j);
                let ls = out.get(r, ACT + j).clamp(-6.0, 4.0);
                let (sigma, e) = (ls.exp(), self.eps.get(r, j));
                // log π = Σ[−½ε² − log σ − ½ log 2π − log(1 − a² + 1e-6)]; ∂/∂u of the last term ≈ 2a.
                let d_u = d_sa.get(r, OBS + j) * (1.0 - a * a) + alpha * 2.0 * a / n as f32;
                self.d_out.set(r, j, d_u);
                let d_ls = d_u * sigma * e - alpha / n as f32;
                let inside = (-6.0..=4.0).contains(&out.get(r, ACT + j));
                self.d_out.set(r, ACT + j, if inside { d_ls } else { 0.0 });
            }
        }
        self.net
            .backward(&mut self.cache, &self.d_out, &mut self.grads);
        clip_grad_norm(&mut self.grads.tensors_mut(), 5.0);
        self.adam
            .step(&mut self.net.params_mut(), &self.grads.tensors());
    }
}

/// ReLU backward written with a branch, to compare against the branch-free one in the library.
fn relu_backward_branchy(a: &[f32], d: &mut [f32]) {
    for (d, &a) in d.iter_mut().zip(a) {
        if a <= 0.0 {
            *d = 0.0;
        }
    }
}

fn gflops_per_critic_update() -> f64 {
    // forward 2·B·Σ(in·out); backward twice that (weight and input gradients).
    let macs = (OBS + ACT) * HIDDEN + HIDDEN * HIDDEN + HIDDEN;
    3.0 * 2.0 * (BATCH * macs) as f64 / 1e9
}

fn main() {
    let quick = std::env::args().any(|a| a == "quick");
    let secs = if quick { 0.5 } else { 3.0 };
    let long_secs = if quick { 4.0 } else { 40.0 };
    let flushed = flush_denormals();
    println!(
        "nn benchmark ({}), FTZ/DAZ on main thread: {flushed}, load average {}",
        if quick { "quick" } else { "full" },
        load_average()
    );
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let x = random(BATCH, OBS + ACT, &mut rng);
    let obs = random(BATCH, OBS, &mut rng);
    let y1 = random(BATCH, 1, &mut rng);
    let y2 = random(BATCH, 1, &mut rng);

    // 0. The raw product at the hidden layer's shape, for scale.
    let (ga, gb) = (
        random(BATCH, HIDDEN, &mut rng),
        random(HIDDEN, HIDDEN, &mut rng),
    );
    let mut gc = Matrix::zeros(BATCH, HIDDEN);
    let flop = 2.0 * (BATCH * HIDDEN * HIDDEN) as f64 / 1e9;
    let (r_nn, r_nn_cpu) = rate_cpu(secs, || {
        let (a, b, c) = (ga.as_slice(), gb.as_slice(), gc.as_mut_slice());
        gemm(BATCH, HIDDEN, HIDDEN, 1.0, a, Op::N, b, Op::T, 0.0, c);
    });
    println!(
        "product {BATCH}x{HIDDEN} . {HIDDEN}x{HIDDEN} (nn::gemm = gemm::gemm): {:.1} GFLOP/s wall, {:.1} GFLOP/s CPU",
        r_nn * flop,
        r_nn_cpu * flop
    );

    // 1. One SAC critic update.
    let mut c1 = Critic::new(&mut rng);
    let mut c2 = Critic::new(&mut rng);
    let (r, rc) = rate_cpu(secs, || {
        c1.update(&x, &y1);
    });
    println!(
        "critic update (2x{HIDDEN} ReLU, batch {BATCH}, fwd+MSE+bwd+clip+Adam), 1 thread: {r:.0} /s wall, {rc:.0} /s CPU ({:.1} GFLOP/s CPU)",
        rc * gflops_per_critic_update()
    );

    // 2. Actor update through a critic.
    let mut actor = Actor::new(&mut rng);
    let mut arng = ChaCha8Rng::seed_from_u64(1);
    let critic_net = c1.net.clone();
    let (r, rc) = rate_cpu(secs, || actor.update(&obs, &critic_net, &mut arng, 0.2));
    println!(
        "actor update through a critic (squashed Gaussian, input grad only), 1 thread: {r:.0} /s wall, {rc:.0} /s CPU"
    );

    // 3. Twin critics: sequential vs persistent pool vs std::thread::scope per update.
    let r_seq = rate(secs, || {
        c1.update(&x, &y1);
        c2.update(&x, &y2);
    });
    let pool = Pool::new(2);
    let r_pool = rate(secs, || {
        let (a, b) = (&mut c1, &mut c2);
        pool.join(|| a.update(&x, &y1), || b.update(&x, &y2));
    });
    let r_scope = rate(secs, || {
        let (a, b) = (&mut c1, &mut c2);
        std::thread::scope(|s| {
            let h = s.spawn(|| {
                flush_denormals();
                a.update(&x, &y1)
            });
            b.update(&x, &y2);
            h.join().unwrap();
        });
    });
    println!(
        "twin critic updates (pairs/s): sequential {r_seq:.0}, nn::Pool(2) {r_pool:.0} ({:.2}x), std::thread::scope {r_scope:.0} ({:.2}x)",
        r_pool / r_seq,
        r_scope / r_seq
    );

    // 4. ReLU backward, branch-free vs branchy, on one hidden layer's batch.
    let a = random(BATCH, HIDDEN, &mut rng);
    let mut a_relu = a.clone();
    Activation::Relu.forward_in_place(a_relu.as_mut_slice());
    let d0 = random(BATCH, HIDDEN, &mut rng);
    let mut d = d0.clone();
    let r_free = rate(secs, || {
        d.copy_from(&d0);
        Activation::Relu.backward(a_relu.as_slice(), a_relu.as_slice(), d.as_mut_slice());
        std::hint::black_box(&d);
    });
    let r_branch = rate(secs, || {
        d.copy_from(&d0);
        relu_backward_branchy(a_relu.as_slice(), d.as_mut_slice());
        std::hint::black_box(&d);
    });
    println!(
        "ReLU backward {BATCH}x{HIDDEN} (incl. copy): branch-free {r_free:.0} /s, branchy {r_branch:.0} /s ({:.2}x)",
        r_free / r_branch
    );

    // 5. Ensemble: 7 members, 2 x 200 swish, batch 256 each.
    let n_data = 10_000;
    let inputs = random(n_data, OBS + ACT, &mut rng);
    let targets = random(n_data, OBS + 1, &mut rng);
    let rows: Vec<usize> = (0..n_data).collect();
    let mut model = Ensemble::new(EnsembleConfig::default(), OBS + ACT, OBS + 1, &mut rng);
    let mut mrng = ChaCha8Rng::seed_from_u64(2);
    let seq = Pool::new(1);
    let (r1, r1c) = rate_cpu(secs, || {
        model.train_step(&inputs, &targets, &rows, &mut mrng, &seq);
    });
    let r2 = rate(secs, || {
        model.train_step(&inputs, &targets, &rows, &mut mrng, &pool);
    });
    println!(
        "ensemble train step (7 members, 2x200 swish, batch 256 each): 1 thread {r1:.1} /s wall ({r1c:.1} /s CPU), Pool(2) {r2:.1} /s wall ({:.2}x); a 1000-step refit takes {:.1} s",
        r2 / r1,
        1000.0 / r2
    );
    let start_states = random(100, OBS + ACT, &mut rng);
    let mut pred = Prediction::default();
    let r = rate(secs, || model.predict(&start_states, &mut mrng, &mut pred));
    println!("ensemble predict, 100 rows (one random elite per row): {r:.0} /s");

    // 6. Long run: critic updates per second over time, FTZ/DAZ off vs on, each on a fresh thread.
    println!("load average {}", load_average());
    for ftz in [false, true] {
        std::thread::spawn(move || {
            if ftz {
                flush_denormals();
            }
            long_run(ftz, long_secs);
        })
        .join()
        .unwrap();
    }
    println!("load average at the end {}", load_average());
}

/// Critic updates on fresh random data every update, the critic that made PyTorch meet denormals;
/// prints the rate per window and how many subnormals the state holds at the end.
fn long_run(ftz: bool, secs: f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut c = Critic::new(&mut rng);
    let mut x = Matrix::default();
    let mut y = Matrix::default();
    let start = Instant::now();
    let mut window = Instant::now();
    let mut window_cpu = thread_cpu_secs().unwrap_or(0.0);
    let (mut n, mut total) = (0u64, 0u64);
    let mut rates = Vec::new();
    while start.elapsed().as_secs_f64() < secs {
        x.copy_from(&random(BATCH, OBS + ACT, &mut rng));
        y.copy_from(&random(BATCH, 1, &mut rng));
        c.update(&x, &y);
        n += 1;
        total += 1;
        if window.elapsed().as_secs_f64() >= secs / 8.0 {
            let cpu = thread_cpu_secs().unwrap_or(0.0) - window_cpu;
            rates.push((n as f64 / window.elapsed().as_secs_f64(), n as f64 / cpu));
            window_cpu += cpu;
            n = 0;
            window = Instant::now();
        }
    }
    let sub = count_subnormal(c.net.params()) + count_subnormal(c.adam.moments());
    let act = count_subnormal(c.grads.tensors());
    let list: Vec<String> = rates
        .iter()
        .map(|(w, c)| format!("{w:.0}/{c:.0}"))
        .collect();
    println!(
        "long run, FTZ/DAZ {}: {total} critic updates in {secs:.0} s; updates/s per window (wall/CPU): [{}]; subnormal params+moments at end: {sub}, subnormal grads: {act}",
        if ftz { "on " } else { "off" },
        list.join(", ")
    );
}
