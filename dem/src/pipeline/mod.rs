//! The stages of one [`World::step`](crate::World::step), each a module with one entry point, in
//! the order the step calls them (the shape of rapier's `PhysicsPipeline::step`):
//!
//! 1. [`neighbours::find`]: the alert distance, the cell list (which also gives the solver's body
//!    order) and the split of the domain into strips.
//! 2. [`contacts::prepare`]: the walls as the solver sees them (a piston's predicted velocity),
//!    the index of the last step's impulses and the buffers; it hands out the
//!    [`ContactBuild`](crate::candidates::ContactBuild) the solve reads.
//! 3. [`solve::run`]: the contact update, the warm start and the nonlinear Gauss–Seidel sweeps,
//!    on one thread or, for a split domain, on a team of threads; [`convergence`] judges each
//!    sweep.
//! 4. [`impulses::store`]: this step's impulses, kept (sorted by key) for the next warm start.
//! 5. [`integrate::discs`]: the discs move with their solved velocities (periodic wrap in x).
//! 6. [`walls::update`]: the reactions on the walls, then the walls move.
//!
//! Each stage borrows only what it reads and writes only its own buffers of [`Scratch`]; none
//! depends on the plane beyond the disc arrays it is given, so the 3D world can run the same
//! sequence with its own bodies. The floating-point operations and their order are those of the
//! original single function: the golden hashes pin them.

pub(crate) mod contacts;
pub(crate) mod convergence;
pub(crate) mod impulses;
pub(crate) mod integrate;
pub(crate) mod neighbours;
pub(crate) mod solve;
pub(crate) mod walls;

use crate::candidates::StripContacts;
use crate::contact::{SolverWall, StoredImpulse, WallContact};
use crate::team::TeamPolicy;

/// The buffers a step reuses from one step to the next (not saved with the world).
#[derive(Debug, Default, Clone)]
pub(crate) struct Scratch {
    /// Written by [`neighbours::find`].
    pub grid: neighbours::Grid,
    /// Written by [`contacts::prepare`].
    pub contacts: contacts::Buffers,
    /// Each strip's contacts (one strip when the domain is not split), written by the solve.
    pub strip_contacts: Vec<StripContacts>,
    /// Contacts with pistons when the domain is split (swept on one thread).
    pub pistons: Vec<WallContact>,
    /// The walls as the solver moves them (pistons take impulses during the sweeps).
    pub solver_walls: Vec<SolverWall>,
    /// Scatter buffer of the impulse sort.
    pub sort_buffer: Vec<StoredImpulse>,
    /// Time step of the last step (the contact records turn its impulses into forces).
    pub last_dt: f64,
    /// When the split step uses a team of threads.
    pub policy: TeamPolicy,
}
