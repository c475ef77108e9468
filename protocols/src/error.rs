//! What validation reports: one problem per field, and the list of them. Shared by the
//! document check, the parser, the cost bound and the plan, so none of them imports another
//! for its error type.

/// One problem with a protocol.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct ValidationError {
    /// Where: `steps[2].compact.drive.target_stress_pa`, `specimen.mass_kg`, ...
    pub path: String,
    /// What is wrong and what is allowed.
    pub message: String,
}

/// Every problem found in a protocol.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error, serde::Serialize)]
pub struct ValidationErrors(pub Vec<ValidationError>);

impl ValidationErrors {
    /// A single error.
    pub fn one(path: String, message: String) -> Self {
        ValidationErrors(vec![ValidationError { path, message }])
    }
}

impl std::fmt::Display for ValidationErrors {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for (i, e) in self.0.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{} {}", e.path, e.message)?;
        }
        Ok(())
    }
}
