//! The 3D core: contact dynamics (Moreau–Jean) for cohesive rigid spheres, beside the 2D disc
//! core and built the same way (DEM.md section 9).
//!
//! * [`SphereWorld`] holds the state: [`Spheres`] as a structure of arrays, [`SphereWall`]s on
//!   the six [`Face`]s of the box (fixed, kinematic or pressure pistons), optional x/y
//!   periodicity, the laws and the warm-start impulses; [`SphereWorld::step`] runs one
//!   implicit step.
//! * Each contact has six unknowns: the shifted normal impulse `P'` (cohesion as in 2D), the
//!   tangential 2-vector on the disc `|P_t| ≤ μ P'`, the rolling 2-vector on `|M_r| ≤ μ_r r P'`
//!   and the torsion impulse on `|M_tor| ≤ μ_t r P'` (see the private `local` module for what
//!   is exact).
//! * The solver parameters, convergence criteria, step counters, run report and static
//!   criteria are the 2D core's ([`crate::SolverParams`], [`crate::StepStats`],
//!   [`crate::RunReport`], [`crate::measure::StaticCriteria`]); the hot loops are separate
//!   (no dimension switch inside them).
//!
//! * [`generators`] build initial configurations ([`generators::SphereConfiguration`]):
//!   ballistic deposition from above with a capture radius, lateral precompaction in x, y or
//!   both, and the 3D-cross hierarchical fractal; [`experiment`] runs the compaction of Fig. 4
//!   against x₃ = F_C / (σ r²).
//!
//! Deterministic for a given seed and `solver.strips` (one strip: the serial sweep; more: the
//! split sweep of the private `parallel` module on rayon's current pool, bit-identical on any
//! number of threads); a saved world continues bit-identically.

pub mod bench;
pub(crate) mod boundary;
pub(crate) mod build;
pub(crate) mod capacity;
pub(crate) mod cells;
pub mod deposit_bench;
pub mod experiment;
pub mod generators;
pub(crate) mod impulses;
pub(crate) mod law;
pub(crate) mod local;
pub mod measure;
pub(crate) mod motion;
pub(crate) mod parallel;
pub(crate) mod settle;
pub(crate) mod solve;
pub(crate) mod spheres;
pub(crate) mod world;

pub use boundary::{
    Face, Period, Periodicity, SphereWall, SphereWallContactForce, SphereWallForces,
};
pub use impulses::SphereImpulse;
pub use law::{SphereLaw, SphereWallLaw};
pub use measure::SphereContactRecord;
pub use settle::{touching_kinetic_energy_per_sphere, watched_height};
pub use spheres::Spheres;
pub use world::SphereWorld;
