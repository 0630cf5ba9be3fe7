//! `firmware-sim`: parse, dispatch to the library, map the result to an exit code
//! (0 ok, 1 the check failed, 2 tool failure).
use std::process::ExitCode;

use clap::Parser as _;

fn main() -> ExitCode {
    let cli = firmware_sim::cli::Cli::parse();
    match firmware_sim::cli::run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("firmware-sim: {e:#}");
            ExitCode::from(2)
        }
    }
}
