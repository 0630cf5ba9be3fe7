//! DRPO trainer (work in progress, see issue 4).

pub mod model;
pub mod nn;
pub mod buffer;
pub mod checkpoint;
pub mod config;
pub mod metrics;
pub mod plots;
pub mod seeds;
pub mod drc;
pub mod multiplier;
pub mod agents;
pub mod export;
pub mod rollout;
pub mod experiment;
pub mod cli;
