//! `host-trainer scan`: the certificate along each constraint direction ([`crate::scan`]).

use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;

/// `host-trainer scan --bundle X.bin [--points 41] [--png scan.png] [--json]`.
#[derive(Args, Debug, Clone)]
pub struct ScanArgs {
    /// The bundle (f32 or int8).
    #[arg(long)]
    pub bundle: PathBuf,
    /// Points per line.
    #[arg(long, default_value_t = 41)]
    pub points: usize,
    /// Also draw the lines into this PNG.
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Print JSON instead of Markdown.
    #[arg(long)]
    pub json: bool,
}

/// Scan the bundle and print (and draw) the lines.
pub fn run_scan(args: &ScanArgs) -> Result<()> {
    let bytes = std::fs::read(&args.bundle)
        .with_context(|| format!("reading bundle {}", args.bundle.display()))?;
    let lines = crate::scan::scan(&bytes, args.points)
        .with_context(|| format!("scanning {}", args.bundle.display()))?;
    if let Some(png) = &args.png {
        crate::plots::write_scan(png, &args.bundle.display().to_string(), &lines)?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&lines)?);
    } else {
        print!("{}", crate::scan::to_markdown(&lines));
    }
    Ok(())
}
