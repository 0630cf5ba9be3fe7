//! DRPO trainer (work in progress, see issue 4).

pub mod agents;
pub mod buffer;
pub mod calibrate;
pub mod checkpoint;
pub mod cli;
pub mod config;
pub mod config_text;
pub mod drc;
pub mod experiment;
pub mod export;
pub mod final_eval;
pub mod grid;
pub mod losses;
pub mod metrics;
pub mod model;
pub mod multiplier;
pub mod nn;
pub mod plots;
pub mod quantize;
pub mod report;
pub mod results;
pub mod rollout;
pub mod scan;
pub mod seeds;
pub mod stats;
pub mod truth;
