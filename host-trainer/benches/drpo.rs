//! Whole-loop DRPO benchmark (prints figures; no assertions).
//!
//! 1. Environment steps/s of the whole loop (act, store, model refits, rollouts, updates,
//!    evaluation) with the `paper` preset on Cartpole-Move, per block of `BLOCK` steps, so the
//!    start and late figures show any slowdown (denormals). Warm-up and the first model fit are
//!    moved to step 300 (`--set`) so the paper's update mix starts quickly; everything else is
//!    the paper preset. `HT_BENCH_STEPS` (default 600) sets the length.
//! 2. Updates/s of each update kind on a paper-size agent and a 256 batch.
//! 3. The GFLOP/s the loop achieves (the products' operations counted by `nn::gemm_flop`, per
//!    second of wall time) beside the machine's `sgemm` peak: a 256³ product through `nn::gemm`
//!    on one thread, times the loop's threads.
//!
//! Run: `cargo bench -p host-trainer --bench drpo`.

use host_trainer::agents::DrpoAgent;
use host_trainer::buffer::{sample_mixed, ReplayBuffer};
use host_trainer::config::TrainConfig;
use host_trainer::experiment::{train, TrainOptions};
use host_trainer::nn::{flush_denormals, gemm, gemm_flop, Op, Pool};
use host_trainer::seeds::{Seeds, Stream};
use rand::Rng;
use std::time::Instant;

const BLOCK: usize = 100;

/// CPU seconds (user + system, all threads) of this process so far, from /proc (Linux);
/// wall time on a shared 2-core machine depends on everyone else's load, CPU time much less.
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<&str> = after.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|x| x.parse::<f64>().ok()).unwrap_or(0.0);
    // fields 14 and 15 of stat (utime, stime) are 11 and 12 after the ")"; 100 ticks/s
    (ticks(11) + ticks(12)) / 100.0
}

/// GFLOP/s of one thread running 256³ products through `nn::gemm` for about a second.
fn sgemm_peak() -> f64 {
    let n = 256;
    let a: Vec<f32> = (0..n * n).map(|i| (i as f32 * 0.37).sin()).collect();
    let b: Vec<f32> = (0..n * n).map(|i| (i as f32 * 0.91).cos()).collect();
    let mut c = vec![0.0f32; n * n];
    for _ in 0..20 {
        gemm(n, n, n, 1.0, &a, Op::N, &b, Op::N, 0.0, &mut c);
    }
    let (t, mut reps) = (Instant::now(), 0u32);
    while t.elapsed().as_secs_f64() < 1.0 {
        gemm(n, n, n, 1.0, &a, Op::N, &b, Op::N, 0.0, &mut c);
        reps += 1;
    }
    2.0 * (n * n * n) as f64 * f64::from(reps) / t.elapsed().as_secs_f64() / 1e9
}

fn whole_loop() {
    let steps: usize = std::env::var("HT_BENCH_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(600);
    let set: Vec<String> = vec![
        format!("episodes={}", steps / BLOCK),
        format!("steps_per_episode={BLOCK}"),
        "warmup_steps=300".into(),
        "model_initial_steps=300".into(),
        "eval_episodes=0".into(),
    ];
    let cfg = TrainConfig::resolve("paper", "cartpole-move", &set).unwrap();
    let dir = std::env::temp_dir().join(format!("ht-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let peak = sgemm_peak() * cfg.threads as f64;
    let mut last = 0.0f64;
    let mut last_cpu = cpu_seconds();
    let mut last_flop = gemm_flop();
    println!(
        "whole loop, paper preset, cartpole-move, {} threads (sgemm peak {peak:.0} GFLOP/s: \
         256^3 products, one thread's rate x {})",
        cfg.threads, cfg.threads
    );
    train(cfg, &dir, &TrainOptions::default(), &mut |r, _| {
        let dt = r.wall_time_s - last;
        last = r.wall_time_s;
        let cpu = cpu_seconds() - last_cpu;
        last_cpu += cpu;
        let flop = gemm_flop() - last_flop;
        last_flop += flop;
        let gflops = flop as f64 / dt / 1e9;
        let note = match r.env_steps {
            0..=200 => ", random warm-up",
            201..=300 => ", warm-up + first model fit (1000 fit steps)",
            _ => "",
        };
        println!(
            "  steps {:>5}-{:>5}: {:>6.2} env steps/s wall, {:.1} CPU-ms per step, {:.1} GFLOP \
             per step, {gflops:.0} GFLOP/s ({:.0} % of the peak){note}",
            r.env_steps - BLOCK,
            r.env_steps,
            BLOCK as f64 / dt,
            cpu * 1e3 / BLOCK as f64,
            flop as f64 / BLOCK as f64 / 1e9,
            100.0 * gflops / peak
        );
    })
    .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}

fn per_update() {
    let mut cfg = TrainConfig::resolve("paper", "cartpole-move", &[]).unwrap();
    cfg.resolve_derived(&[-1.0], &[1.0]);
    let mut rng = Seeds::new(0).rng(Stream::Init);
    let mut agent = DrpoAgent::new(&cfg, 4, &[-1.0], &[1.0], 4, 1_000_000, &mut rng);
    let mut real = ReplayBuffer::new(4, 1, 4, 10_000);
    let mut virt = ReplayBuffer::new(4, 1, 4, 10_000);
    for _ in 0..5000 {
        let o: Vec<f32> = (0..4).map(|_| rng.random_range(-0.5..0.5)).collect();
        let n: Vec<f32> = o.iter().map(|x| x + 0.01).collect();
        let h = [-o[0] - 0.9, -o[1] - 0.2, o[0] - 0.9, o[1] - 0.2];
        real.push(
            &o,
            &[rng.random_range(-1.0..1.0)],
            o[0] * o[0],
            &h,
            &n,
            false,
        );
        virt.push(
            &o,
            &[rng.random_range(-1.0..1.0)],
            o[0] * o[0],
            &h,
            &n,
            false,
        );
    }
    let pool = Pool::new(cfg.threads);
    let batch = sample_mixed(&real, &virt, 256, 0.1, &mut rng);
    println!(
        "per update kind, paper sizes (hidden {}, batch 256), {} threads",
        cfg.hidden, cfg.threads
    );
    let time = |name: &str, n: usize, f: &mut dyn FnMut()| {
        f();
        let (t, c) = (Instant::now(), cpu_seconds());
        for _ in 0..n {
            f();
        }
        let per = t.elapsed().as_secs_f64() / n as f64;
        let cpu = (cpu_seconds() - c) / n as f64;
        println!(
            "  {name:<42} {:>7.1} /s wall ({:.2} ms), {:.2} CPU-ms each",
            1.0 / per,
            per * 1e3,
            cpu * 1e3
        );
    };
    time(
        "critic update (twin Q + DRC, side by side)",
        100,
        &mut || {
            agent.update_critics(&batch, &batch, &mut rng, &pool);
        },
    );
    time("actor + shield + alpha update", 100, &mut || {
        agent.update_actor_and_shield(&batch, &batch, &mut rng, &pool);
    });
    time("multiplier update (own certificates)", 100, &mut || {
        agent.update_multiplier(&batch, None, &mut rng, &pool);
    });
}

fn main() {
    flush_denormals();
    per_update();
    if std::env::var("HT_BENCH_STEPS").as_deref() != Ok("0") {
        whole_loop();
    }
}
