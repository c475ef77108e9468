//! Helpers for the protocol tests.
#![allow(dead_code)]

use biax_protocols::plan::{Plan, RigContext, parse_and_validate};
use biax_rig::ValidRig;

/// The built-in rig description.
pub fn rig() -> ValidRig {
    ValidRig::braunschweig()
}

/// An example protocol's text.
pub fn example(name: &str) -> String {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples")
        .join(name);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Validate protocol JSON against the built-in rig, panicking with the errors.
pub fn plan(json: &str) -> Plan {
    parse_and_validate(json, &RigContext::from_rig(&rig()))
        .unwrap_or_else(|e| panic!("invalid protocol:\n{e}"))
}

/// A minimal valid protocol with these steps (JSON array text).
pub fn with_steps(steps: &str) -> String {
    format!(
        r#"{{
  "metadata": {{ "name": "test" }},
  "specimen": {{
    "powder": "carbonyl iron", "mass_kg": 1.35, "particle_density_kg_per_m3": 7800.0,
    "median_diameter_m": 1.94e-6,
    "preparation": {{
      "sieving": {{ "mesh_m": 0.0005, "method": "by hand" }},
      "precompaction_z": {{ "kind": "none" }}, "grease": true, "membranes": true
    }}
  }},
  "steps": {steps}
}}"#
    )
}
pub mod errors;
