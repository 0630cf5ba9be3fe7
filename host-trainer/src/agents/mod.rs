//! Agents, one algorithm per file: `drpo` (the paper; with `certificate = false` the MBPO-like
//! baseline on the same pipeline). `sac` holds the SAC pieces they share.

pub mod drpo;
pub mod sac;

pub use drpo::{switch, DrpoAgent, UpdateStats};
