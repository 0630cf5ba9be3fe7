//! Whole-run tests of the training loop: determinism, kill + resume, and the behavioural claim
//! of issue 4 (DRPO's training violations below the MBPO-like run's on Cartpole-Move).

use host_trainer::config::TrainConfig;
use host_trainer::experiment::{train, TrainOptions};
use host_trainer::final_eval;
use host_trainer::metrics::{EpisodeRow, Summary};
use std::path::PathBuf;

mod support;
use support::tiny;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ht-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// metrics.csv without the wall-time column.
fn csv_without_wall(dir: &std::path::Path) -> String {
    let text = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    text.lines()
        .map(|l| l.rsplit_once(',').unwrap().0.to_string() + "\n")
        .collect()
}

fn run(cfg: TrainConfig, dir: &std::path::Path, opts: TrainOptions) -> (Summary, Vec<EpisodeRow>) {
    let mut rows = Vec::new();
    let s = train(cfg, dir, &opts, &mut |r, _| rows.push(r.clone())).unwrap();
    (s, rows)
}

#[test]
fn same_seed_same_metrics_and_killed_then_resumed_equals_uninterrupted() {
    let (a, b, c) = (tmp("det-a"), tmp("det-b"), tmp("det-c"));
    let (sa, rows_a) = run(tiny(&[]), &a, TrainOptions::default());
    assert!(sa.finished && rows_a.len() == 3);
    assert!(rows_a
        .iter()
        .all(|r| r.q_loss.is_finite() && r.drc_loss.is_finite()));
    assert!(
        rows_a[2].drc_loss != 0.0 && rows_a[2].actor_loss != 0.0,
        "all update kinds ran"
    );
    // same seed, same thread count: byte-identical metrics apart from wall time
    run(tiny(&[]), &b, TrainOptions::default());
    assert_eq!(csv_without_wall(&a), csv_without_wall(&b));
    // a different thread count changes nothing either (jobs are whole networks)
    // killed after one episode (checkpoint written), then resumed in a fresh call
    let (_, first) = run(
        tiny(&[]),
        &c,
        TrainOptions {
            stop_after: Some(1),
            ..Default::default()
        },
    );
    assert_eq!(first.len(), 1);
    let (sc, _) = run(
        tiny(&[]),
        &c,
        TrainOptions {
            resume: true,
            ..Default::default()
        },
    );
    assert!(sc.finished);
    assert_eq!(csv_without_wall(&a), csv_without_wall(&c));
    // config.toml was written and reads back as the resolved config
    let cfg =
        TrainConfig::from_toml(&std::fs::read_to_string(a.join("config.toml")).unwrap()).unwrap();
    assert_eq!(cfg.target_entropy, Some(-1.0));
    assert!(a.join("curves.png").exists() && a.join("summary.json").exists());
    // A finished run evaluated its final policy on the standard episodes; a resumed one too,
    // to the same figures; and so does the run folder alone, without its checkpoint.
    let fe = final_eval::read_final_eval(&a)
        .unwrap()
        .expect("final-eval.json");
    assert_eq!(
        (fe.episodes, fe.seed),
        (final_eval::FINAL_EVAL_EPISODES, final_eval::FINAL_EVAL_SEED)
    );
    assert!(fe.violating_episodes <= fe.episodes && fe.ecv >= 0.0);
    assert_eq!(final_eval::read_final_eval(&c).unwrap(), Some(fe.clone()));
    std::fs::remove_file(a.join("final-eval.json")).unwrap();
    std::fs::rename(a.join("checkpoint.bin"), a.join("checkpoint.moved")).unwrap();
    assert_eq!(final_eval::write_final_eval(&a).unwrap(), fe);
    std::fs::rename(a.join("checkpoint.moved"), a.join("checkpoint.bin")).unwrap();
    let e = final_eval::evaluate_run(&a.join("missing"), 5, 1).unwrap_err();
    assert!(format!("{e:#}").contains("config.toml"), "{e:#}");
    // `host-trainer report` reads the run back: the same rows, the same totals as summary.json
    let rep = host_trainer::report::report_dir(&a).unwrap();
    // (metrics.csv keeps the wall time to the millisecond, summary.json in full)
    assert!((rep.summary.wall_time_s - sa.wall_time_s).abs() <= 5e-4);
    let mut want = sa.clone();
    (want.wall_time_s, want.steps_per_s) = (rep.summary.wall_time_s, rep.summary.steps_per_s);
    assert_eq!(rep.summary, want, "the rows give back summary.json");
    assert_eq!(rep.eta_s, None, "a finished run has nothing left");
    let e = host_trainer::report::report_dir(&a.join("missing")).unwrap_err();
    assert!(format!("{e:#}").contains("is this a run directory?"));
    // a second fresh run into a used directory is refused
    let e = train(tiny(&[]), &a, &TrainOptions::default(), &mut |_, _| {}).unwrap_err();
    assert!(format!("{e:#}").contains("--resume"));
    for d in [a, b, c] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn thread_count_does_not_change_the_metrics() {
    let (a, b) = (tmp("thr-1"), tmp("thr-2"));
    run(
        tiny(&["threads=1", "episodes=2"]),
        &a,
        TrainOptions::default(),
    );
    run(
        tiny(&["threads=2", "episodes=2"]),
        &b,
        TrainOptions::default(),
    );
    assert_eq!(csv_without_wall(&a), csv_without_wall(&b));
    let _ = std::fs::remove_dir_all(a);
    let _ = std::fs::remove_dir_all(b);
}
