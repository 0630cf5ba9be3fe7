//! Agents, one algorithm per file. Every off-policy algorithm runs the one agent of `drpo` (the
//! paper's networks, optimisers and update plan: twin Q, a constraint critic, the shield
//! policy, a multiplier), each file setting what makes it that algorithm ([`configure`]) and
//! holding the pieces only it has; the on-policy `ppo_lag` and `cpo` run `on_policy` (their
//! loop inside `experiment`: collect an episode with π, then update on it).
//! `sac` holds the SAC pieces they share; the losses are in `crate::losses`.

pub mod cpo;
pub mod csc;
pub mod drpo;
pub mod drpo_pi_constraint;
pub mod drpo_shield_only;
pub mod drpo_uncertainty_only;
pub mod drpo_vanilla;
pub mod mbpo;
pub mod on_policy;
pub mod ppo_lag;
pub mod rac;
pub mod sac;
pub mod sac_lag;
pub mod smbpo;

pub use drpo::{switch, DrpoAgent, UpdateStats};

use crate::config::{Algo, TrainConfig};

/// One line about `algo` (`host-trainer algos`).
pub fn summary(algo: Algo) -> &'static str {
    match algo {
        Algo::Drpo => drpo::SUMMARY,
        Algo::SacLag => sac_lag::SUMMARY,
        Algo::Rac => rac::SUMMARY,
        Algo::Mbpo => mbpo::SUMMARY,
        Algo::Smbpo => smbpo::SUMMARY,
        Algo::Csc => csc::SUMMARY,
        Algo::PpoLag => ppo_lag::SUMMARY,
        Algo::Cpo => cpo::SUMMARY,
        Algo::DrpoVanilla => drpo_vanilla::SUMMARY,
        Algo::DrpoUncertaintyOnly => drpo_uncertainty_only::SUMMARY,
        Algo::DrpoShieldOnly => drpo_shield_only::SUMMARY,
        Algo::DrpoPiConstraint => drpo_pi_constraint::SUMMARY,
    }
}

/// Apply the settings that define `cfg.algo` on the shared pipeline (after the preset and
/// `--set` layers: an algorithm's defining settings win; its hyper-parameters come from the
/// preset and may be overridden).
pub fn configure(cfg: &mut TrainConfig) {
    match cfg.algo {
        Algo::Drpo => {}
        Algo::Cpo => cpo::configure(cfg),
        Algo::PpoLag => ppo_lag::configure(cfg),
        Algo::SacLag => sac_lag::configure(cfg),
        Algo::Rac => rac::configure(cfg),
        Algo::Mbpo => mbpo::configure(cfg),
        Algo::Smbpo => smbpo::configure(cfg),
        Algo::Csc => csc::configure(cfg),
        Algo::DrpoVanilla => drpo_vanilla::configure(cfg),
        Algo::DrpoUncertaintyOnly => drpo_uncertainty_only::configure(cfg),
        Algo::DrpoShieldOnly => drpo_shield_only::configure(cfg),
        Algo::DrpoPiConstraint => drpo_pi_constraint::configure(cfg),
    }
    if cfg.algo != Algo::Csc {
        // CSC's knobs live in the presets' [defaults]; no other algorithm has them
        cfg.conservative_weight = 0.0;
        cfg.rejection_samples = 0;
    }
}
