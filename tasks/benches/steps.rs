//! Environment steps per second per task, single thread (prints a table, asserts nothing).
//!
//! Each task runs in evaluation mode under a fixed table of uniform random actions (drawn before the
//! clock starts), resetting with the next seed when an episode ends; the figure counts `step` calls
//! including the resets they trigger. `cargo bench -p tasks --bench steps`.

use std::hint::black_box;
use std::time::{Duration, Instant};

use tasks::{make, EpisodeMode, Policy, RandomPolicy, TaskId};

const BUDGET: Duration = Duration::from_millis(1500);

fn main() {
    println!("| task | steps/s | µs/step | physics substeps/s |");
    println!("| --- | ---: | ---: | ---: |");
    for id in TaskId::ALL {
        let mut task = make(id, EpisodeMode::Eval);
        let spec = task.spec().clone();
        let mut policy = RandomPolicy::new(&spec.act_low, &spec.act_high, 1);
        let actions: Vec<Vec<f32>> = (0..4096).map(|t| policy.act(&[], t).unwrap()).collect();
        let mut seed = 0;
        task.reset(seed);
        // Timed batches of 1024 steps until the budget is spent.
        let mut steps = 0usize;
        let start = Instant::now();
        while start.elapsed() < BUDGET {
            for a in actions.iter().take(1024) {
                let s = task.step(black_box(a));
                if s.terminated || s.truncated {
                    seed += 1;
                    task.reset(seed);
                }
                black_box(&s);
            }
            steps += 1024;
        }
        let secs = start.elapsed().as_secs_f64();
        let rate = steps as f64 / secs;
        println!(
            "| {id} | {:.0} | {:.2} | {:.0} |",
            rate,
            1e6 / rate,
            rate * spec.substeps as f64
        );
    }
}
