//! Helpers shared by the integration tests of the rig model, the simulators and the twin.
#![allow(dead_code)]

use biax_rig::ValidRig;
use biax_rig::description::BRAUNSCHWEIG_TOML;

/// The built-in description with simulator noise switched off, for exact geometric checks.
pub fn quiet_rig() -> ValidRig {
    let mut rig = ValidRig::braunschweig();
    rig.description.sim.position_noise_m = 0.0;
    rig.description.sim.raw_noise = 0.0;
    rig
}

/// The built-in description's text with one line replaced (the line must exist).
pub fn edited(from: &str, to: &str) -> String {
    assert!(
        BRAUNSCHWEIG_TOML.contains(from),
        "fixture edit: `{from}` not in the default file"
    );
    BRAUNSCHWEIG_TOML.replacen(from, to, 1)
}
