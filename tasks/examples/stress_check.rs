//! How many stress starts a reference LQR law holds: `cargo run --release -p tasks --example
//! stress_check -- [episodes] [steps]`. Prints per task the episodes that violated, and the
//! first few violating starts.

use tasks::{make, reference, EpisodeMode, TaskId};

fn main() {
    let mut args = std::env::args().skip(1);
    let episodes: u64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(1000);
    let steps: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(250);
    for id in [TaskId::CartpoleMove, TaskId::Quadrotor] {
        let law = reference::lqr(id).expect("lqr");
        println!(
            "{id}: gain {:?}",
            law.gain
                .iter()
                .map(|g| format!("{g:.3}"))
                .collect::<Vec<_>>()
        );
        let mut task = make(id, EpisodeMode::Eval);
        let mut bad = 0;
        for seed in 0..episodes {
            task.stress_reset(seed);
            let start = task.state();
            let mut violated = None;
            for t in 0..steps {
                let a = law.act(&task.state());
                let step = task.step(&a);
                if step.cost > 0.0 {
                    violated = Some(t);
                    break;
                }
                if step.terminated || step.truncated {
                    break;
                }
            }
            if let Some(t) = violated {
                bad += 1;
                if bad <= 5 {
                    println!("  seed {seed}: violated at step {t} from {start:.3?}");
                }
            }
        }
        println!("{id}: {bad} of {episodes} stress starts violate under LQR within {steps} steps");
    }
}
