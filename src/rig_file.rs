//! Rig description files as the daemon and the CLI read them: the rig model's own checks and
//! every backend's own section (`[twin]` by biax-twin, `[real]` by biax-modbus) in one pass,
//! so `biax rig check` and a starting daemon report every problem of a file together.

use std::path::Path;

use biax_modbus::config::RealConfig;
use biax_rig::ValidRig;
use biax_rig::description::DescriptionError;
use biax_rig::section::{SectionCheck, check};
use biax_twin::TwinConfig;

/// The checks of the backends' sections, in the order their problems are reported.
pub const SECTIONS: &[SectionCheck] = &[check::<TwinConfig>, check::<RealConfig>];

/// Read, parse and check a rig description file, its backends' sections included.
pub fn from_file(path: &Path) -> Result<ValidRig, DescriptionError> {
    ValidRig::from_file_with(path, SECTIONS)
}

/// Parse and check a rig description's text, its backends' sections included.
pub fn from_toml(text: &str, source_name: &str) -> Result<ValidRig, DescriptionError> {
    ValidRig::from_toml_with(text, source_name, SECTIONS)
}

/// The file named, or the built-in description of the Braunschweig tester.
pub fn given_or_built_in(path: Option<&Path>) -> Result<ValidRig, DescriptionError> {
    match path {
        Some(p) => from_file(p),
        None => from_toml(
            biax_rig::description::BRAUNSCHWEIG_TOML,
            "braunschweig.toml (built in)",
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use biax_rig::description::BRAUNSCHWEIG_TOML;

    #[test]
    fn the_built_in_description_passes_every_sections_checks() {
        given_or_built_in(None).unwrap_or_else(|e| panic!("{e}"));
    }

    #[test]
    fn problems_of_the_core_and_of_both_sections_are_reported_together() {
        let text = BRAUNSCHWEIG_TOML
            .replace("backend = \"kinematic\"", "backend = \"real\"")
            .replace("control_rate_hz = 100.0", "control_rate_hz = 0.0")
            + "\n[twin]\ndisc_count = 3\n";
        let e = from_toml(&text, "test.toml").unwrap_err().to_string();
        assert!(e.contains("control.control_rate_hz = 0 Hz"), "{e}");
        assert!(
            e.contains("twin.disc_count = 3 must be in [100, 50000]"),
            "{e}"
        );
        assert!(e.contains("real is missing"), "{e}");
        // Core first, then the sections in the order of SECTIONS.
        let (core, twin, real) = (
            e.find("control.control_rate_hz").unwrap(),
            e.find("twin.disc_count").unwrap(),
            e.find("real is missing").unwrap(),
        );
        assert!(core < twin && twin < real, "{e}");
    }

    #[test]
    fn a_section_syntax_error_names_its_line() {
        let text = format!("{BRAUNSCHWEIG_TOML}\n[twin]\ndisc_count = \"many\"\n");
        let line = text.lines().count();
        let e = from_toml(&text, "test.toml").unwrap_err().to_string();
        assert!(
            e.contains(&format!("(line {line}) invalid type: string \"many\"")),
            "{e}"
        );
        let e = from_toml(
            &format!("{BRAUNSCHWEIG_TOML}\n[twin]\ndisc_cont = 400\n"),
            "t",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("unknown field `disc_cont`"), "{e}");
    }
}
