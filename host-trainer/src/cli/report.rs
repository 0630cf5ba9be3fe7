//! `host-trainer report`: a run directory's ER, ECV, CTV, wall time and throughput
//! ([`crate::report`]).

use anyhow::Result;
use clap::Args;
use std::path::PathBuf;

/// `host-trainer report --run DIR [--json]`.
#[derive(Args, Debug, Clone)]
pub struct ReportArgs {
    /// Run directory (holds config.toml and metrics.csv; the run may still be going).
    #[arg(long)]
    pub run: PathBuf,
    /// Print JSON instead of the Markdown table.
    #[arg(long)]
    pub json: bool,
}

/// Print the report of `args.run`.
pub fn run_report(args: &ReportArgs) -> Result<()> {
    let r = crate::report::report_dir(&args.run)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        print!("{}", crate::report::to_markdown(&r));
    }
    Ok(())
}
