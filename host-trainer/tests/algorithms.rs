//! Every algorithm `host-trainer algos` lists runs a few tiny episodes on every task, and each
//! run shows the parts that define its algorithm: the shield acts only where the algorithm has
//! one, the model is fitted only where it is model-based, the constraint critic and the
//! multiplier learn only where they exist (issue 12, item 6).

use host_trainer::config::{Algo, TrainConfig};
use host_trainer::experiment::{train, TrainOptions};
use host_trainer::metrics::EpisodeRow;

mod support;
use support::TINY;

/// Every algorithm.
fn implemented() -> Vec<Algo> {
    Algo::ALL.to_vec()
}

fn config(algo: Algo, task: &str) -> TrainConfig {
    let mut set: Vec<String> = TINY.iter().map(|s| s.to_string()).collect();
    set.push(format!("algo={algo}"));
    TrainConfig::resolve("quick", task, &set).unwrap()
}

fn run(algo: Algo, task: &str) -> (TrainConfig, Vec<EpisodeRow>) {
    let cfg = config(algo, task);
    let dir = std::env::temp_dir().join(format!("ht-algo-{algo}-{task}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut rows = Vec::new();
    let summary = train(cfg.clone(), &dir, &TrainOptions::default(), &mut |r, _| {
        rows.push(r.clone())
    })
    .unwrap_or_else(|e| panic!("{algo} on {task}: {e:#}"));
    assert!(summary.finished, "{algo} on {task}");
    let _ = std::fs::remove_dir_all(&dir);
    (cfg, rows)
}

#[test]
fn every_algorithm_runs_tiny_episodes_on_every_task() {
    for task in tasks::TaskId::ALL {
        for algo in implemented() {
            let (cfg, rows) = run(algo, task.name());
            let what = format!("{algo} on {}", task.name());
            assert_eq!(rows.len(), 3, "{what}");
            for r in &rows {
                let values = [
                    r.er,
                    r.ecv,
                    r.ctv,
                    r.eval_er,
                    r.eval_ecv,
                    r.alpha,
                    r.q_loss,
                    r.drc_loss,
                    r.actor_loss,
                    r.shield_loss,
                    r.multiplier_loss,
                    r.mean_lambda,
                    r.model_nll,
                ];
                assert!(values.iter().all(|v| v.is_finite()), "{what}: {r:?}");
            }
            let last = rows.last().unwrap();
            // the warm-up is random; learning ran in the last episodes
            assert_ne!(last.q_loss, 0.0, "{what}: the critics learnt");
            assert_ne!(last.actor_loss, 0.0, "{what}: the actor learnt");
            // the model is fitted exactly when the algorithm is model-based
            assert_eq!(last.model_nll != 0.0, cfg.model_based, "{what}: model");
            // the constraint critic and the multiplier learn exactly where they exist
            assert_eq!(
                last.drc_loss != 0.0,
                cfg.certificate,
                "{what}: constraint critic"
            );
            assert_eq!(
                last.multiplier_loss != 0.0,
                cfg.certificate || cfg.algo == Algo::PpoLag, // CPO has no multiplier
                "{what}: multiplier"
            );
            // π_h's loss (eq. 17) is reported exactly when π_h learns
            let shield_trained = cfg.certificate && cfg.train_shield_policy;
            assert_eq!(
                last.shield_loss != 0.0,
                shield_trained,
                "{what}: shield policy"
            );
            // no shield, no intervention (CSC's rejections count as its interventions)
            let acts = cfg.shield || cfg.rejection_samples > 0;
            if !acts {
                assert!(
                    rows.iter().all(|r| r.interventions == 0),
                    "{what}: intervened without a shield"
                );
            }
            if !cfg.shield {
                assert!(
                    rows.iter().all(|r| r.eval_interventions == 0),
                    "{what}: the line search ran without a shield"
                );
            }
        }
    }
}

#[test]
fn each_algorithm_sets_what_defines_it() {
    use host_trainer::config::{CertificateOf, ConstraintCritic, MultiplierKind};
    let c = |a| config(a, "cartpole-move");
    let drpo = c(Algo::Drpo);
    assert!(drpo.model_based && drpo.certificate && drpo.shield && drpo.train_shield_policy);
    assert_eq!(
        drpo.constraint_critic,
        ConstraintCritic::DistributionalReachability
    );
    assert_eq!(drpo.certificate_of, CertificateOf::Shield);
    assert_eq!(drpo.phi_inv_beta, 2.0);
    assert_eq!((drpo.conservative_weight, drpo.rejection_samples), (0.0, 0));
    let sac_lag = c(Algo::SacLag);
    assert!(!sac_lag.model_based && !sac_lag.shield && !sac_lag.train_shield_policy);
    assert_eq!(sac_lag.constraint_critic, ConstraintCritic::Cost);
    assert_eq!(sac_lag.multiplier_kind, MultiplierKind::Scalar);
    let csc = c(Algo::Csc);
    assert_eq!(csc.constraint_critic, ConstraintCritic::Cost);
    assert_eq!(
        (csc.conservative_weight, csc.rejection_samples),
        (0.001, 100)
    );
    let rac = c(Algo::Rac);
    assert!(!rac.model_based && !rac.shield && !rac.train_shield_policy);
    assert_eq!(rac.constraint_critic, ConstraintCritic::Reachability);
    assert_eq!(rac.multiplier_kind, MultiplierKind::StateWise);
    assert_eq!(
        (rac.certificate_of, rac.phi_inv_beta),
        (CertificateOf::Main, 0.0)
    );
    let smbpo = c(Algo::Smbpo);
    assert!(smbpo.violation_penalty && !smbpo.certificate && smbpo.model_based);
    assert!(!c(Algo::Mbpo).violation_penalty && !c(Algo::Mbpo).certificate);
    let vanilla = c(Algo::DrpoVanilla);
    assert!(!vanilla.shield && vanilla.train_shield_policy);
    assert_eq!(vanilla.constraint_critic, ConstraintCritic::Reachability);
    assert_eq!(vanilla.phi_inv_beta, 0.0);
    let unc = c(Algo::DrpoUncertaintyOnly);
    assert!(!unc.shield);
    assert_eq!(
        unc.constraint_critic,
        ConstraintCritic::DistributionalReachability
    );
    let shield = c(Algo::DrpoShieldOnly);
    assert!(shield.shield && shield.phi_inv_beta == 0.0);
    assert_eq!(shield.constraint_critic, ConstraintCritic::Reachability);
    let pi = c(Algo::DrpoPiConstraint);
    assert!(pi.shield && pi.train_shield_policy);
    assert_eq!(pi.certificate_of, CertificateOf::Main);
    // the Φ⁻¹(β) sweep: a --set on the uncertainty-only ablation, which leaves Φ⁻¹(β) alone
    let mut set: Vec<String> = TINY.iter().map(|s| s.to_string()).collect();
    set.extend([
        "algo=drpo-uncertainty-only".to_string(),
        "phi_inv_beta=-1".to_string(),
        "terminate_on_violation=false".to_string(),
    ]);
    let sweep = TrainConfig::resolve("quick", "car-goal", &set).unwrap();
    assert_eq!((sweep.phi_inv_beta, sweep.shield), (-1.0, false));
    assert!(!sweep.terminate_on_violation);
    let ppo = c(Algo::PpoLag);
    assert!(ppo.on_policy && !ppo.model_based && !ppo.certificate && !ppo.shield);
    assert!(!drpo.on_policy);
    let cpo = c(Algo::Cpo);
    assert!(cpo.on_policy && !cpo.model_based && !cpo.certificate && !cpo.shield);
}

/// Without termination at a violation (the Φ⁻¹(β) sweep) a training episode runs on past its
/// violations: the random warm-up of Cartpole-Move violates, and with termination every
/// violation ends its task episode, so fewer steps violate.
#[test]
fn terminate_on_violation_off_keeps_episodes_running_past_violations() {
    let cfg = |terminate: bool| {
        let mut set: Vec<String> = TINY.iter().map(|s| s.to_string()).collect();
        set.extend([
            "algo=mbpo".to_string(),
            "episodes=1".to_string(),
            format!("terminate_on_violation={terminate}"),
        ]);
        TrainConfig::resolve("quick", "cartpole-move", &set).unwrap()
    };
    let ctv = |c: TrainConfig| {
        let dir = std::env::temp_dir().join(format!(
            "ht-term-{}-{}",
            c.terminate_on_violation,
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&dir);
        let s = train(c, &dir, &TrainOptions::default(), &mut |_, _| {}).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        s.ctv
    };
    let (with, without) = (ctv(cfg(true)), ctv(cfg(false)));
    assert!(
        without > with,
        "CTV {without} without termination vs {with} with"
    );
}

/// The on-policy loop keeps resume exact: PPO-Lagrangian killed after one episode and resumed
/// ends with the uninterrupted run's metrics (its trajectory is empty at every checkpoint).
#[test]
fn ppo_lag_killed_then_resumed_equals_uninterrupted() {
    let metrics = |stop: Option<usize>, name: &str| {
        let dir = std::env::temp_dir().join(format!("ht-ppo-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let cfg = config(Algo::PpoLag, "cartpole-move");
        let opts = TrainOptions {
            stop_after: stop,
            ..Default::default()
        };
        train(cfg.clone(), &dir, &opts, &mut |_, _| {}).unwrap();
        if stop.is_some() {
            let resume = TrainOptions {
                resume: true,
                ..Default::default()
            };
            train(cfg, &dir, &resume, &mut |_, _| {}).unwrap();
        }
        let text = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        // without the wall-time column
        text.lines()
            .map(|l| l.rsplit_once(',').unwrap().0.to_string())
            .collect::<Vec<_>>()
    };
    let whole = metrics(None, "whole");
    assert_eq!(whole.len(), 4);
    assert_eq!(metrics(Some(1), "resumed"), whole);
}
