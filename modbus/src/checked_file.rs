//! The files that describe devices (drive maps, amplifier maps, amplifier stream formats):
//! TOML read, parsed and checked as a whole, every problem named by its key. One error type and
//! one loader for all of them; each kind only says what it is and what its problems are.

use std::path::Path;

use serde::de::DeserializeOwned;

use biax_rig::description::{Problem, read_text};

/// A device file that cannot be used, with every problem.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{what} {source_name} is invalid:{}", .problems.iter().map(|p| format!("\n  - {p}")).collect::<String>())]
pub struct FileError {
    /// What kind of file it is ("drive map", …).
    pub what: &'static str,
    /// Where it was read from.
    pub source_name: String,
    /// Every problem.
    pub problems: Vec<Problem>,
}

/// A kind of device file.
pub(crate) trait CheckedFile: DeserializeOwned {
    /// What the file is, for messages ("drive map").
    const WHAT: &'static str;

    /// Every problem of a parsed file (empty: usable).
    fn problems(&self) -> Vec<Problem>;

    /// Parse and check TOML text read from `source_name`.
    fn parse_checked(text: &str, source_name: &str) -> Result<Self, FileError> {
        let fail = |problems| FileError {
            what: Self::WHAT,
            source_name: source_name.to_string(),
            problems,
        };
        let parsed: Self = toml::from_str(text).map_err(|e| {
            fail(vec![Problem {
                key: "(file)".into(),
                message: e.message().to_string(),
            }])
        })?;
        let problems = parsed.problems();
        if problems.is_empty() {
            Ok(parsed)
        } else {
            Err(fail(problems))
        }
    }

    /// Read, parse and check a file.
    fn read_checked(path: &Path) -> Result<Self, FileError> {
        let (name, text) = read_text(path).map_err(|(source_name, p)| FileError {
            what: Self::WHAT,
            source_name,
            problems: vec![p],
        })?;
        Self::parse_checked(&text, &name)
    }
}
