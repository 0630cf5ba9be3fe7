//! Command-line front ends: one module per group of subcommands, each with clap `Args` structs and
//! `run_*` functions returning `anyhow::Result`; `main.rs` only parses, dispatches and calls
//! [`exit_code`].

use std::process::ExitCode;

pub mod algos;
pub mod experiment;
pub mod quantize;
pub mod report;
pub mod scan;
pub mod tasks;
pub mod train;

/// Program name used in error messages.
pub const PROGRAM: &str = "host-trainer";

/// Map a subcommand's result to the process exit code, printing the error chain once (`{:#}`) with the
/// program name: 0 ok (also when stdout was closed early, e.g. piped into `head`), 2 tool failure.
pub fn exit_code(result: anyhow::Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{PROGRAM}: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|cause| {
        cause
            .downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}
