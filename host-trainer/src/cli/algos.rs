//! `host-trainer algos`: every algorithm id `--algo` and `--algos` take, one line each.

use crate::config::Algo;
use std::io::Write;

/// Arguments of `host-trainer algos` (none).
#[derive(clap::Args, Debug)]
pub struct AlgosArgs {}

/// The listing: `id  summary`, ids padded to one column.
pub fn listing() -> String {
    let width = Algo::ALL.iter().map(|a| a.name().len()).max().unwrap_or(0);
    Algo::ALL
        .iter()
        .map(|&a| format!("{:width$}  {}\n", a.name(), crate::agents::summary(a)))
        .collect()
}

/// Print [`listing`].
pub fn run_algos(_: &AlgosArgs) -> anyhow::Result<()> {
    std::io::stdout().write_all(listing().as_bytes())?;
    Ok(())
}
