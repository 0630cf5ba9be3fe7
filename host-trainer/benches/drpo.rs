//! Whole-loop DRPO benchmark (prints figures; no assertions).
//!
//! 1. Environment steps/s of the whole loop (act, store, model refits, rollouts, updates,
//!    evaluation) with the `paper` preset on Cartpole-Move, per block of `BLOCK` steps, so the
//!    start and late figures show any slowdown (denormals). Warm-up and the first model fit are
//!    moved to step 300 (`--set`) so the paper's update mix starts quickly; everything else is
//!    the paper preset. `HT_BENCH_STEPS` (default 600) sets the length.
//! 2. Updates/s of each update kind on a paper-size agent and a 256 batch.
//!
//! Run: `cargo bench -p host-trainer --bench drpo`.

use host_trainer::agents::DrpoAgent;
use host_trainer::buffer::{sample_mixed, ReplayBuffer};
use host_trainer::config::TrainConfig;
use host_trainer::experiment::{train, TrainOptions};
use host_trainer::nn::{flush_denormals, Pool};
use host_trainer::seeds::{Seeds, Stream};
use rand::Rng;
use std::time::Instant;

const BLOCK: usize = 100;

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
    let mut last = 0.0f64;
    println!(
        "whole loop, paper preset, cartpole-move, {} threads",
        cfg.threads
    );
    train(cfg, &dir, &TrainOptions::default(), &mut |r, _| {
        let dt = r.wall_time_s - last;
        last = r.wall_time_s;
        println!(
            "  steps {:>5}-{:>5}: {:>7.2} env steps/s ({:.2} s per block{})",
            r.env_steps - BLOCK,
            r.env_steps,
            BLOCK as f64 / dt,
            dt,
            if r.env_steps <= 300 {
                ", random warm-up"
            } else {
                ""
            }
        );
    })
    .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}

fn per_update() {
    let mut cfg = TrainConfig::resolve("paper", "cartpole-move", &[]).unwrap();
    cfg.resolve_derived(1);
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
        let t = Instant::now();
        for _ in 0..n {
            f();
        }
        let per = t.elapsed().as_secs_f64() / n as f64;
        println!("  {name:<42} {:>8.1} /s  ({:.2} ms)", 1.0 / per, per * 1e3);
    };
    time(
        "critic update (twin Q + DRC, side by side)",
        100,
        &mut || {
            agent.update_critics(&batch, &mut rng, &pool);
        },
    );
    time("actor + shield + alpha update", 100, &mut || {
        agent.update_actor_and_shield(&batch, &mut rng, &pool);
    });
    time("multiplier update (own certificates)", 100, &mut || {
        agent.update_multiplier(&batch, None, &mut rng);
    });
}

fn main() {
    flush_denormals();
    per_update();
    if std::env::var("HT_BENCH_STEPS").as_deref() != Ok("0") {
        whole_loop();
    }
}
