//! `biax export RUN_ID`: a stored run's samples as CSV or JSON, from the data directory
//! (read-only: works while the daemon runs).

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, ValueEnum};

use crate::store::{RunId, SampleRange, Store};

/// Options of `biax export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The run id (as in GET /api/v1/runs).
    pub run: i64,
    /// Data directory of the daemon.
    #[arg(long, default_value = "biax-data", env = "BIAX_DATA_DIR")]
    pub data_dir: PathBuf,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Csv)]
    pub format: Format,
    /// Write here instead of standard output.
    #[arg(long, short)]
    pub output: Option<PathBuf>,
    /// From this time into the run (s).
    #[arg(long)]
    pub from: Option<f64>,
    /// To this time into the run (s).
    #[arg(long)]
    pub to: Option<f64>,
    /// Keep every n-th sample.
    #[arg(long, default_value_t = 1)]
    pub every: u64,
}

/// Export formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// CSV, units in the header.
    Csv,
    /// One JSON document: the run, its events, its samples.
    Json,
}

/// Run `biax export`.
pub fn run(args: ExportArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.every >= 1, "--every must be at least 1");
    let store = Store::open_read_only(&args.data_dir)
        .with_context(|| format!("opening the run store in {}", args.data_dir.display()))?;
    let id = RunId(args.run);
    let record = store.get_run(id)?;
    let t0 = record.first_sample_time_s.unwrap_or(0.0);
    let range = SampleRange {
        from_time_s: args.from.map(|f| t0 + f),
        to_time_s: args.to.map(|t| t0 + t),
        from_sequence: None,
        to_sequence: None,
    };
    let mut out: Box<dyn Write> = match &args.output {
        Some(p) => Box::new(
            std::fs::File::create(p).with_context(|| format!("cannot create {}", p.display()))?,
        ),
        None => Box::new(std::io::stdout().lock()),
    };
    let n = match args.format {
        Format::Csv => store.write_csv(id, range, args.every, &mut out)?,
        Format::Json => store.write_json(id, range, args.every, &mut out)?,
    };
    out.flush()?;
    eprintln!(
        "biax export: run {} ({:?}, {}): {n} samples",
        id.0, record.state, record.start.name
    );
    Ok(())
}
