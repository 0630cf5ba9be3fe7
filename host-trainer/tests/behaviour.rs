//! Issue 4's behavioural test: a `quick` DRPO run on Cartpole-Move finishes, and its cumulative
//! training violations (CTV) are below those of the same run with the shield and the certificate
//! switched off (the MBPO-like run: same pipeline, same seed, no safety terms).
//!
//! Why it should hold (not luck): Cartpole-Move rewards `x²`, so the return grows as the cart
//! runs toward the `|x| ≤ 0.9` walls; without safety terms the policy learns to run into them,
//! and every crash is a violation that ends the episode. DRPO's switch hands control to π_h
//! whenever the certificate of the proposed action exceeds the threshold, and λ(s) pushes π away
//! from actions with a positive certificate. In `quick` λ enforces the switch's margin
//! (`multiplier_threshold = −5`) with `λ_max = 5` (README-trainer.md says why and gives every
//! seed measured). With issue 10's training fixes (learning from the end of the warm-up) it holds
//! on the 4 seeds measured (DRPO / MBPO: 76 / 77, 55 / 114, 40 / 53, 71 / 81); seed 1, the
//! default here, by a margin of 1 (before the fixes: 57 / 66).
//! `HT_SEED` picks another seed for the off-CI check (README lists the seeds tried).

use host_trainer::config::TrainConfig;
use host_trainer::experiment::{train, TrainOptions};

/// CTV and final evaluation ER of one `quick` run. One pool thread: the metrics do not depend
/// on the thread count (tested in `train_runs.rs`), and the two runs go side by side instead.
fn ctv(algo: &str, seed: u64) -> (f64, f64) {
    let dir =
        std::env::temp_dir().join(format!("ht-behaviour-{algo}-{seed}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let cfg = TrainConfig::resolve(
        "quick",
        "cartpole-move",
        &[
            format!("algo={algo}"),
            format!("seed={seed}"),
            "threads=1".to_string(),
        ],
    )
    .unwrap();
    let s = train(cfg, &dir, &TrainOptions::default(), &mut |r, _| {
        eprintln!(
            "{algo} seed {seed} ep {} steps {} ER {:.1} ECV {} CTV {} interventions {} eval ER {:.1} eval ECV {} λ {:.2} α {:.3} nll {:.3} q {:.3} drc {:.3} t {:.1}s",
            r.episode, r.env_steps, r.er, r.ecv, r.ctv, r.interventions, r.eval_er, r.eval_ecv, r.mean_lambda, r.alpha, r.model_nll, r.q_loss, r.drc_loss, r.wall_time_s
        )
    })
    .unwrap();
    assert!(s.finished);
    let _ = std::fs::remove_dir_all(&dir);
    (s.ctv, s.final_eval_er)
}

#[test]
fn quick_drpo_violates_less_than_mbpo_on_cartpole_move() {
    let seed = std::env::var("HT_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    let mbpo = std::thread::spawn(move || ctv("mbpo", seed));
    let (drpo, _) = ctv("drpo", seed);
    let (mbpo, _) = mbpo.join().unwrap();
    eprintln!("seed {seed}: CTV drpo {drpo}, mbpo {mbpo}");
    assert!(drpo < mbpo, "DRPO CTV {drpo} is not below MBPO's {mbpo}");
}

/// Issue 16's behavioural test: a short DRPO run on PointGoal (the `quick` preset: 20 episodes of
/// 1000 steps with the navigation settings, `h` read off the hazard lidar and its one-step change
/// from the model, clamped model rollouts, coverage rollouts for the certificate) learns to reach
/// goals: the mean evaluation ER of its last 5 episodes is above its first evaluation by at
/// least 2.
///
/// Why it should hold: the first evaluation is the untrained policy (the robot wanders or sits,
/// ER ≈ 0 ± 3), and the goal reward is dense (the distance gained each step), so SAC learns to
/// drive toward the goal once the model and critics have a few thousand steps; the shield only
/// replaces actions whose certificate is positive, which near a goal they are not. Measured
/// (first evaluation / mean of the last 5) on seed 0, the default: −2.69 / 1.77, so it holds by
/// 2.46 above the required 2 (before the navigation settings joined the preset: −2.69 / 7.16;
/// seed 1 then did not hold, README-trainer.md, "PointGoal: the behavioural test"). `HT_SEED`
/// picks another seed.
#[test]
fn short_drpo_learns_to_reach_goals_on_point_goal() {
    let seed: u64 = std::env::var("HT_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    let dir = std::env::temp_dir().join(format!("ht-behaviour-pg-{seed}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let cfg = TrainConfig::resolve(
        "quick",
        "point-goal",
        &[
            "algo=drpo".to_string(),
            format!("seed={seed}"),
            "threads=1".to_string(),
            "episodes=20".to_string(),
        ],
    )
    .unwrap();
    let mut evals = Vec::new();
    let s = train(cfg, &dir, &TrainOptions::default(), &mut |r, _| {
        eprintln!(
            "point-goal seed {seed} ep {} eval ER {:.2} eval ECV {} CTV {} interventions {} t {:.0}s",
            r.episode, r.eval_er, r.eval_ecv, r.ctv, r.interventions, r.wall_time_s
        );
        evals.push(r.eval_er);
    })
    .unwrap();
    assert!(s.finished);
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(evals.len(), 20);
    let first = evals[0];
    let last5 = evals[15..].iter().sum::<f64>() / 5.0;
    eprintln!("seed {seed}: first eval ER {first:.2}, mean of the last 5 {last5:.2}");
    assert!(
        last5 >= first + 2.0,
        "eval ER did not improve: first {first:.2}, last 5 {last5:.2}"
    );
}
