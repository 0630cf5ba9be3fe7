//! `host-trainer`: parse, dispatch to `host_trainer::cli`, map the result to an exit code
//! (0 ok, 2 tool failure; clap's usage errors also exit 2).

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use host_trainer::cli;

/// Train DRPO on the host, inspect the plants, export the shield bundle.
#[derive(Parser, Debug)]
#[command(name = "host-trainer", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// One variant per subcommand.
#[derive(Subcommand, Debug)]
enum Command {
    /// List the tasks: sizes, control period, episode length, constraint rows.
    Tasks(cli::tasks::TasksArgs),
    /// Run one episode and print it as CSV (header row, then one row per step).
    Rollout(cli::tasks::RolloutArgs),
    /// Run one episode and draw it as a PNG.
    Render(cli::tasks::RenderArgs),
    /// List the algorithms `--algo` takes, one line each.
    Algos(cli::algos::AlgosArgs),
    /// Train one run (any algorithm of `algos`) into a run directory.
    Train(cli::train::TrainArgs),
    /// Evaluate a run's networks through shield-core's line search.
    Eval(cli::train::EvalArgs),
    /// Write the f32 bundle of a run's current networks.
    Export(cli::train::ExportArgs),
    /// Quantize an f32 bundle to int8 (per-channel weights, per-tensor activations).
    Quantize(cli::quantize::QuantizeArgs),
    /// Summarise a run directory: ER, ECV, CTV, wall time, steps/s at the start and the end.
    Report(cli::report::ReportArgs),
    /// Where a bundle's certificate says "safe", along each constraint direction of its task.
    Scan(cli::scan::ScanArgs),
    /// Run a grid (algorithms × seeds) as separate train processes, emit it as a Slurm array,
    /// or collect run folders into results.md, results.csv and curves.png.
    Experiment(cli::experiment::ExperimentArgs),
}

fn main() -> ExitCode {
    let result = match Cli::parse().command {
        Command::Tasks(args) => cli::tasks::run_tasks(&args),
        Command::Rollout(args) => cli::tasks::run_rollout(&args),
        Command::Render(args) => cli::tasks::run_render(&args),
        Command::Algos(args) => cli::algos::run_algos(&args),
        Command::Train(args) => cli::train::run_train(&args),
        Command::Eval(args) => cli::train::run_eval(&args),
        // A refused int8 export (thresholds missed, nothing written) exits 1; errors exit 2.
        Command::Export(args) => match cli::train::run_export(&args) {
            Ok(false) => return ExitCode::from(1),
            r => r.map(|_| ()),
        },
        Command::Quantize(args) => cli::quantize::run_quantize(&args),
        Command::Report(args) => cli::report::run_report(&args),
        Command::Scan(args) => cli::scan::run_scan(&args),
        Command::Experiment(args) => cli::experiment::run_experiment(&args),
    };
    cli::exit_code(result)
}
