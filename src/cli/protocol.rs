//! `biax protocol ...`: check, dry-run and describe test protocols.

use std::path::PathBuf;

use anyhow::Context;
use biax_dry_run as dry_run;
use biax_protocols::plan::{Plan, RigContext, parse_and_validate};
use biax_rig::ValidRig;
use clap::Subcommand;

/// Protocol subcommands.
#[derive(Debug, Subcommand)]
pub enum ProtocolCommand {
    /// Validate a protocol (JSON) against a rig description; exits 1 and lists every problem
    /// (step, field, limit) if it is invalid.
    Check {
        /// The protocol file, e.g. protocols/examples/uniaxial_x.json.
        file: PathBuf,
        /// Rig description (TOML); the built-in Braunschweig description if omitted.
        #[arg(long)]
        rig_file: Option<PathBuf>,
    },
    /// Run a protocol against the kinematic simulator on a stepped clock and report predicted
    /// duration, peak stresses, final void ratio and any limit a step would hit.
    DryRun {
        /// The protocol file.
        file: PathBuf,
        /// Rig description (TOML); the built-in one if omitted.
        #[arg(long)]
        rig_file: Option<PathBuf>,
        /// Longest rig time to simulate before giving up (s).
        #[arg(long, default_value_t = 86_400.0)]
        max_duration_s: f64,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
        /// Run on the DEM twin instead of the kinematic simulator (slower: the specimen is a
        /// DEM slice built from the protocol's preparation history).
        #[arg(long)]
        twin: bool,
    },
    /// Print the JSON Schema of the protocol language.
    Schema,
}

fn load(
    file: &PathBuf,
    rig_file: &Option<PathBuf>,
) -> anyhow::Result<(ValidRig, Result<Plan, String>)> {
    let rig = crate::rig_file::given_or_built_in(rig_file.as_deref())?;
    let text =
        std::fs::read_to_string(file).with_context(|| format!("cannot read {}", file.display()))?;
    let plan = parse_and_validate(&text, &RigContext::from_rig(&rig)).map_err(|e| {
        format!(
            "{} is not a valid protocol for {}:\n{e}",
            file.display(),
            rig.description.rig.name
        )
    });
    Ok((rig, plan))
}

/// Run one protocol subcommand; returns the exit code.
pub fn run(command: ProtocolCommand) -> anyhow::Result<i32> {
    match command {
        ProtocolCommand::Check { file, rig_file } => {
            let (_, plan) = load(&file, &rig_file)?;
            match plan {
                Ok(plan) => {
                    println!(
                        "{}: valid protocol \"{}\", {} step(s) ({} after expanding repeats)",
                        file.display(),
                        plan.protocol.metadata.name,
                        plan.protocol.steps.len(),
                        plan.steps.len()
                    );
                    Ok(0)
                }
                Err(e) => {
                    eprintln!("{e}");
                    Ok(1)
                }
            }
        }
        ProtocolCommand::DryRun {
            file,
            rig_file,
            max_duration_s,
            json,
            twin,
        } => {
            let (rig, plan) = load(&file, &rig_file)?;
            let plan = match plan {
                Ok(p) => p,
                Err(e) => {
                    eprintln!("{e}");
                    return Ok(1);
                }
            };
            let (report, prep) = if twin {
                let (r, p) = twin_dry_run(&rig, plan, max_duration_s)?;
                (r, Some(p))
            } else {
                (dry_run::dry_run(&rig, plan, max_duration_s)?, None)
            };
            if json {
                let v = serde_json::json!({ "report": report, "twin_preparation": prep });
                println!(
                    "{}",
                    serde_json::to_string_pretty(if twin { &v } else { &v["report"] })?
                );
            } else {
                if let Some(p) = &prep {
                    println!(
                        "twin: {}, {}; solid fraction {:.3}, σ0 = {:.4e} Pa",
                        p.specimen_text(),
                        p.configuration,
                        p.solid_fraction,
                        p.units.sigma0_pa
                    );
                    for w in &p.warnings {
                        println!("twin: note: {w}");
                    }
                }
                print!(
                    "{}",
                    text_report(
                        &report,
                        if twin {
                            "the twin"
                        } else {
                            "the kinematic simulator"
                        }
                    )
                );
            }
            Ok(
                if report.final_state == biax_protocols::executor::ExecState::Done {
                    0
                } else {
                    2
                },
            )
        }
        ProtocolCommand::Schema => {
            println!(
                "{}",
                serde_json::to_string_pretty(&biax_protocols::spec::json_schema())?
            );
            Ok(0)
        }
    }
}

/// The human-readable dry-run report.
pub fn text_report(r: &dry_run::DryRunReport, on: &str) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let _ = writeln!(out, "dry run on {on}: {:?}", r.final_state);
    if let Some(f) = &r.fault {
        let _ = writeln!(out, "  fault: {f}");
    }
    let _ = writeln!(
        out,
        "  predicted duration: {:.1} s ({:.1} min)",
        r.duration_s,
        r.duration_s / 60.0
    );
    let _ = writeln!(
        out,
        "  peak stresses: σx {:.2} kPa, σy {:.2} kPa, σz {:.2} kPa",
        r.peak_stress_pa[0] / 1e3,
        r.peak_stress_pa[1] / 1e3,
        r.peak_stress_pa[2] / 1e3
    );
    let _ = writeln!(
        out,
        "  void ratio: {:.4} at the start, {:.4} at the end",
        r.initial_void_ratio, r.final_void_ratio
    );
    let _ = writeln!(
        out,
        "  samples recorded: {} of {} control ticks",
        r.samples_recorded, r.ticks
    );
    for s in &r.steps {
        let _ = writeln!(
            out,
            "  step {:>3} {:<40} {:>8.1} s → {:>8.1} s  {}",
            s.index, s.label, s.start_s, s.end_s, s.reason
        );
    }
    if r.limit_hits.is_empty() {
        let _ = writeln!(out, "  limits: none hit");
    }
    for (t, why) in &r.limit_hits {
        let _ = writeln!(out, "  limit hit at {t:.1} s: {why}");
    }
    out
}

/// A dry run on the twin with its progress on stderr: the preparation when it is done, then
/// every 5 s of wall time the rig time reached, σx, σy, σz, the void ratio and the pace.
fn twin_dry_run(
    rig: &ValidRig,
    plan: Plan,
    max_duration_s: f64,
) -> anyhow::Result<(dry_run::DryRunReport, biax_twin::PreparationReport)> {
    let start = std::time::Instant::now();
    let mut last = start;
    eprintln!("twin: preparing the specimen ...");
    let run_start = std::cell::Cell::new(start);
    let (r, p) = dry_run::dry_run_twin_watched(
        rig,
        plan,
        max_duration_s,
        |p| {
            eprintln!(
                "twin: {} prepared in {:.1} s; running the protocol",
                p.specimen_text(),
                p.wall_time_s
            );
            run_start.set(std::time::Instant::now());
        },
        |s, _| {
            let now = std::time::Instant::now();
            if now.duration_since(last).as_secs_f64() >= 5.0 {
                last = now;
                let wall = now.duration_since(run_start.get()).as_secs_f64();
                let d = &s.derived;
                eprintln!(
                    "twin: rig time {:.1} s after {wall:.0} s ({:.2} rig s per wall s): σx {:.2} kPa, σy {:.2} kPa, σz {:.2} kPa, void ratio {:.3}",
                    s.time_s,
                    s.time_s / wall.max(1e-9),
                    d.stress_x_pa / 1e3,
                    d.stress_y_pa / 1e3,
                    d.stress_z_pa / 1e3,
                    d.void_ratio.unwrap_or(f64::NAN)
                );
            }
        },
    )?;
    Ok((r, p))
}
