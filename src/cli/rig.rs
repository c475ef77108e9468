//! `biax rig ...`: work with rig description files.

use std::path::PathBuf;

use biax_rig::ValidRig;
use biax_rig::description::Provenance;
use clap::Subcommand;

/// Rig description subcommands.
#[derive(Debug, Subcommand)]
pub enum RigCommand {
    /// Validate a rig description file (TOML) and summarise it; exits 1 if it is invalid.
    Check {
        /// The rig description file, e.g. hardware/braunschweig.toml.
        file: PathBuf,
    },
}

/// Run one rig subcommand; returns the process exit code.
pub fn run(command: RigCommand) -> i32 {
    match command {
        RigCommand::Check { file } => match crate::rig_file::from_file(&file) {
            Ok(rig) => {
                print!("{}", summary(&rig, &file.display().to_string()));
                0
            }
            Err(e) => {
                eprintln!("{e}");
                1
            }
        },
    }
}

/// What `biax rig check` prints for a valid description.
pub fn summary(rig: &ValidRig, name: &str) -> String {
    use std::fmt::Write;
    let d = &rig.description;
    let mut out = String::new();
    let table = rig.provenance_table();
    let count = |p: Provenance| table.iter().filter(|(_, _, q, _)| *q == p).count();
    let _ = writeln!(
        out,
        "{name}: valid rig description \"{}\" (backend {:?})",
        d.rig.name, d.rig.backend
    );
    let g = &d.geometry;
    let _ = writeln!(
        out,
        "  box: Lz {:.1} mm, opposite plates {:.0}–{:.0} mm apart, plate faces {:.0} mm",
        g.lz_m.value * 1e3,
        g.min_opposite_distance_m.value * 1e3,
        g.max_opposite_distance_m.value * 1e3,
        g.plate_face_length_m.value * 1e3
    );
    for (plate, p) in biax_rig::PlateId::ALL.iter().zip(&rig.plates) {
        let _ = writeln!(
            out,
            "  plate {:<7} drive {:<8} travel [{:>6.1}, {:>6.1}] mm, ≤ {:.2} mm/s, ≤ {:.1} mm/s²",
            plate.key(),
            p.drive,
            p.travel_min_m.value * 1e3,
            p.travel_max_m.value * 1e3,
            p.max_speed_m_per_s.value * 1e3,
            p.max_acceleration_m_per_s2.value * 1e3
        );
    }
    for (id, (c, loc)) in biax_rig::LoadCellId::ALL.iter().zip(&rig.load_cells) {
        let _ = writeln!(
            out,
            "  load cell {id} at {:<7} ≤ {} N normal, calibration {} ({}, valid {} to {})",
            loc.key(),
            c.max_normal_force_n.value,
            c.calibration.id,
            c.calibration.provenance,
            c.calibration.valid_from,
            c.calibration.valid_until
        );
    }
    let _ = writeln!(
        out,
        "  control loop {} Hz; values: {} measured, {} from the paper, {} assumed",
        d.control.control_rate_hz,
        count(Provenance::Measured),
        count(Provenance::Paper),
        count(Provenance::Assumed)
    );
    for w in &rig.warnings {
        let _ = writeln!(out, "  warning: {w}");
    }
    out
}
