//! Whole-loop DRPO benchmark (being written).
fn main() {}
