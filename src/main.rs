//! The `biax` binary: parses the command line and hands over to the library.

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "biax",
    version,
    about = "Control and acquisition for a true biaxial shear tester, with a DEM digital twin"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// The DEM core: deposits, fractals, compaction, sweeps, benchmarks.
    #[command(subcommand)]
    Dem(biax::cli::dem::DemCommand),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Dem(command) => biax::cli::dem::run(command),
    }
}
