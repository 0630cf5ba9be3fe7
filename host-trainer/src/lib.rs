//! DRPO trainer (work in progress, see issue 4).

pub mod model;
pub mod nn;
