//! `tca`: the command line of the tca toolkit, a thin layer over its
//! libraries (simulation in `tca-sim`).

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod analyse;
mod analyse_batch;
mod bench;
mod check;
mod error;
mod init_from;
mod limits;
mod output;
mod record;
mod recover;
mod run;
mod slurm;
mod stdout;
mod sweep;

/// Traffic cellular automata: simulate the VDR-TCA family exactly, record runs
/// to MCAP, and rebuild the science from recordings.
#[derive(Debug, Parser)]
#[command(name = "tca", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Simulate one run and print (or write) its averages as JSON.
    Run(Box<run::RunArgs>),
    /// Analyse recordings: space-time diagram, histograms, detectors, fundamental diagrams.
    Analyse(Box<analyse::AnalyseArgs>),
    /// Measure the simulation core's vehicle updates per second.
    Bench(bench::BenchArgs),
    /// Run a grid of simulations over densities and parameters into fundamental.csv.
    Sweep(Box<sweep::SweepArgs>),
    /// Verify a recording: format, metadata, step continuity and the rules' invariants.
    Check(Box<check::CheckArgs>),
    /// Write a finished, indexed copy of what survived of a killed or damaged recording.
    Recover(Box<recover::RecoverArgs>),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Run(args) => run::run(args),
        Command::Analyse(args) => analyse::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Sweep(args) => sweep::run(args),
        Command::Check(args) => check::run(args),
        Command::Recover(args) => recover::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(error::CliError::ClosedPipe) => ExitCode::from(141),
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
