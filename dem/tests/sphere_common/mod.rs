//! What the 3D integration tests share.

use biax_dem::sphere::generators::{SphereConfiguration, SphereDeposition};

/// A ballistic deposit of unit spheres in a square periodic box of `side`.
pub fn deposit(count: usize, side: f64, capture: f64, seed: u64) -> SphereConfiguration {
    SphereDeposition {
        count,
        lx: side,
        ly: side,
        radius: 1.0,
        capture_radius: capture,
        seed,
    }
    .generate()
    .unwrap()
}
