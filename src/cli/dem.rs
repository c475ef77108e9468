//! `biax dem ...`: the DEM core from the command line (filled by the DEM issue).

use clap::Subcommand;

/// DEM subcommands.
#[derive(Debug, Subcommand)]
pub enum DemCommand {
    /// Print the DEM core version.
    Version,
}

/// Run one DEM subcommand.
pub fn run(command: DemCommand) -> anyhow::Result<()> {
    match command {
        DemCommand::Version => println!("biax-dem {}", env!("CARGO_PKG_VERSION")),
    }
    Ok(())
}
