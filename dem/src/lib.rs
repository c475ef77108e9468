//! biax-dem: contact dynamics (Moreau–Jean, non-smooth DEM) for cohesive rigid discs, the physics
//! core of the biax digital twin. The specification is `docs/DEM.md`.
//!
//! * [`World`] holds the state (discs as a structure of arrays, axis-aligned [`Wall`]s, optional
//!   x periodicity, parameters, warm-start impulses); [`World::step`] runs one implicit step:
//!   neighbour search → contact update (warm start) → nonlinear Gauss–Seidel → integration.
//! * [`generators`] build initial configurations (ballistic deposition with a capture radius,
//!   lateral precompaction, hierarchical fractals).
//! * [`measure`] reads solid fraction, coordination, sliding/rolling fractions, stresses and
//!   decides when a packing is static.
//! * [`experiment`] runs the compaction experiment of Fig. 4 of the paper and writes CSV / SVG.
//! * [`sphere`] is the 3D core for rigid spheres ([`sphere::SphereWorld`]): six unknowns per
//!   contact (normal with cohesion, tangential, rolling, torsion), walls on the six faces of the
//!   box, x/y periodicity; the sweeps split into strips along x on a team of threads like 2D.
//!
//! Units: DEM units, i.e. lengths in disc radii `r`, forces in units of the cohesion force scale,
//! masses in disc masses (a disc of radius 1 has mass 1 in the generators). In 2D a stress is a
//! force per length, so the control parameter `x = F_C / (σ r)` is dimensionless.
//! The crate is pure and deterministic for a given seed, whatever the number of threads.
//!
//! ```
//! use biax_dem::{ContactLaw, Side, SolverParams, Wall, WallLaw, World};
//! use biax_dem::measure::StaticCriteria;
//!
//! // A box with a fixed floor, a fixed lid and two kinematic side plates (the twin's layout).
//! let walls = vec![
//!     Wall::fixed(Side::Bottom, 0.0),
//!     Wall::fixed(Side::Top, 4.0),
//!     Wall::kinematic(Side::Left, 0.0, 0.0),
//!     Wall::kinematic(Side::Right, 8.0, 0.0),
//! ];
//! let solver = SolverParams { gravity: 1.0, ..Default::default() };
//! let mut world = World::new(None, walls, ContactLaw::default(), WallLaw::default(), solver)?;
//! world.add_disc(3.0, 1.0, 1.0, 1.0)?;
//! world.add_disc(5.0, 1.0, 1.0, 1.0)?;
//! world.set_wall_velocity(2, 0.1)?; // the left plate moves in, from the next step
//! for _ in 0..100 {
//!     world.step()?;
//! }
//! let floor = world.wall_forces(0);
//! assert!((floor.normal_force - 2.0).abs() < 1e-6); // carries the weight of both discs
//! let _moment = floor.moment_about([4.0, 0.0]); // first moment about any point
//! world.set_wall_velocity(2, 0.0)?;
//! let report = world.run_until_static(&StaticCriteria::scaled(1.0, 1.0, 1.0), 10_000)?;
//! assert!(report.reached_static);
//! # Ok::<(), biax_dem::DemError>(())
//! ```

// Index loops over several parallel arrays (structure of arrays) read better than zipped iterators.
#![allow(clippy::needless_range_loop)]
#![warn(missing_docs)]

pub mod bench;
pub(crate) mod broadphase;
pub(crate) mod candidates;
pub(crate) mod commands;
pub(crate) mod contact;
pub(crate) mod discs;
pub mod error;
pub mod experiment;
pub mod generators;
pub mod measure;
pub mod params;
pub(crate) mod pipeline;
pub(crate) mod settle;
pub mod sphere;
pub(crate) mod stats;
pub(crate) mod team;
pub mod wall;
pub mod world;

pub use contact::StoredImpulse;
pub use error::{DemError, Result};
pub use params::{
    ContactLaw, Convergence, RollingLever, RollingLoad, SolverParams, SweepOrder, VelocityNorm,
    WallLaw,
};
pub use wall::{Side, Wall, WallContactForce, WallForces, WallKind};
pub use world::{ContactRecord, Discs, PeriodicX, RunReport, StepStats, StepTotals, World};
