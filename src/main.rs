//! The `biax` binary: parses the command line and hands over to the library.

use std::process::ExitCode;

use biax::cli::serve::ServeArgs;
use clap::{Parser, Subcommand};
use tracing_subscriber::EnvFilter;

#[derive(Debug, Parser)]
#[command(
    name = "biax",
    version,
    about = "Control and acquisition for a true biaxial shear tester, with a DEM digital twin",
    long_about = "Control and acquisition for a true biaxial shear tester, with a DEM digital twin.\n\nLogging: set RUST_LOG (e.g. RUST_LOG=biax=debug); the default is info."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the daemon: the rig task and the HTTP API.
    Serve(ServeArgs),
    /// Rig description files.
    #[command(subcommand)]
    Rig(biax::cli::rig::RigCommand),
    /// Serve the simulated plate drives over Modbus TCP.
    SimDevices(biax::cli::sim_devices::SimDevicesArgs),
    /// Export a stored run's samples (CSV or JSON).
    Export(biax::cli::export::ExportArgs),
    /// Analyse stored runs as in the paper: void ratio curves, dE/dσ, rescaling, collapse,
    /// the fit of λ and σ_l, history offsets; a table and figures (SVG, PNG).
    Analyze(biax::cli::analyze::AnalyzeArgs),
    /// Test protocols: check, dry-run, schema.
    #[command(subcommand)]
    Protocol(biax::cli::protocol::ProtocolCommand),
    /// The DEM core: deposits, fractals, compaction, sweeps, benchmarks.
    #[command(subcommand)]
    Dem(biax::cli::dem::DemCommand),
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Serve(args) => serve(args),
        Command::Rig(command) => return ExitCode::from(biax::cli::rig::run(command) as u8),
        Command::Dem(command) => biax::cli::dem::run(command),
        Command::Export(args) => biax::cli::export::run(args),
        Command::Analyze(args) => biax::cli::analyze::run(args),
        Command::SimDevices(args) => biax::cli::sim_devices::run(args),
        Command::Protocol(command) => match biax::cli::protocol::run(command) {
            Ok(code) => return ExitCode::from(code as u8),
            Err(e) => Err(e),
        },
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn serve(args: ServeArgs) -> anyhow::Result<()> {
    let (config, rig, backend) = args.resolve()?;
    for w in &rig.warnings {
        tracing::warn!(message = "Rig description warning.", warning = %w);
    }
    // A bounded blocking pool: store reads, exports and protocol checks queue for a thread
    // instead of growing the process to hundreds of threads under a flood of requests.
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .max_blocking_threads(biax::daemon::MAX_BLOCKING_THREADS)
        .build()?;
    runtime.block_on(async move {
        // Before the store writes anything: a file-size limit (SIGXFSZ) must fail the write
        // (EFBIG), which faults the run and stops the plates, not kill the daemon silently.
        biax::daemon::catch_file_size_limit();
        let data_dir = config.data_dir.clone();
        let daemon = biax::daemon::start(config, rig, backend).await?;
        let addr = daemon.local_addr;
        eprintln!("biax: serving the {backend:?} rig on http://{addr}/  (API: http://{addr}/api/v1/rig)");
        if let Some(e) = daemon.estop_addr {
            eprintln!("biax: e-stop alone on http://{e}/api/v1/rig/estop (its own real-time thread)");
        }
        if let Some((name, token)) = &daemon.generated_token {
            eprintln!("biax: dashboard: http://{addr}/?token={token}");
            eprintln!(
                "biax: no tokens configured, so one admin token was generated (caller name \"{name}\" in the audit log); the token itself is in {}/admin.token",
                data_dir.display()
            );
            eprintln!("      e.g. curl -H \"Authorization: Bearer $(cat {}/admin.token)\" http://{addr}/api/v1/rig", data_dir.display());
        }
        shutdown_signal().await;
        tracing::info!(message = "Shutting down: stopping motion first.");
        daemon.shutdown().await
    })
}

async fn shutdown_signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        let mut term =
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(s) => s,
                Err(_) => {
                    let _ = ctrl_c.await;
                    return;
                }
            };
        tokio::select! {
            _ = ctrl_c => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    {
        let _ = ctrl_c.await;
    }
}
