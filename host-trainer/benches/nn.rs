//! Benchmarks of the nn layer (prints figures). Filled in below.
fn main() {}
