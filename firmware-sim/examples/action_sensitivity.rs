//! How much a bundle's certificate depends on the action, against how much it varies over states:
//! over `n` stress states, the mean (over states) standard deviation of `z_beta(s, a)` across 16
//! uniform actions, against the standard deviation of `z_beta(s, a_h)` across states.
//! `cargo run --release -p firmware-sim --example action_sensitivity -- BUNDLE [N]`
use rand::{Rng, SeedableRng};
use shield_core::Bundle;
use tasks::{make, EpisodeMode, TaskId};

fn std(v: &[f64]) -> f64 {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64).sqrt()
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let bytes = std::fs::read(&args[1]).expect("bundle");
    let n: u64 = args.get(2).map_or(500, |s| s.parse().expect("N"));
    let b = Bundle::parse(&bytes).expect("bundle parses");
    let h = b.header();
    let id: TaskId = h.task.parse().expect("known task");
    let mut t = make(id, EpisodeMode::Eval);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let ad = usize::from(h.act_dim);
    let (mut within, mut across) = (Vec::new(), Vec::new());
    let mut ah = vec![0.0f32; ad];
    for seed in 0..n {
        let obs = t.stress_reset(seed);
        let zs: Vec<f64> = (0..16)
            .map(|_| {
                let a: Vec<f32> = (0..ad)
                    .map(|i| h.act_low[i] + (h.act_high[i] - h.act_low[i]) * rng.random::<f32>())
                    .collect();
                f64::from(b.z_beta(&obs, &a).expect("z"))
            })
            .collect();
        within.push(std(&zs));
        b.shield_action(&obs, &mut ah).expect("a_h");
        across.push(f64::from(b.z_beta(&obs, &ah).expect("z")));
    }
    let w = within.iter().sum::<f64>() / within.len() as f64;
    let a = std(&across);
    println!(
        "{}: std of z over actions (mean over {n} stress states) {w:.4}; std of z(s, a_h) over states {a:.4}; ratio {:.4}",
        args[1],
        w / a
    );
}
