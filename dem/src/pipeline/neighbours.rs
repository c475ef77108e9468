//! Stage 1 of a step: the neighbour search. The alert distance follows from the fastest body
//! and the largest disc, the cell list sorts the discs into cells that wide (its order is the
//! solver's body order), and the cell columns are split into strips balanced by disc count.

use crate::broadphase::{CellList, Period};
use crate::discs::Discs;
use crate::params::SolverParams;
use crate::wall::Wall;

/// The cell list and the strips cut from it.
#[derive(Debug, Default, Clone)]
pub(crate) struct Grid {
    pub cells: CellList,
    /// Cell-column bounds of the strips (strips + 1).
    pub strip_columns: Vec<usize>,
    /// Solver-body bounds of the strips (strips + 1).
    pub strip_bodies: Vec<usize>,
}

/// What the later stages need from the search.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Neighbourhood {
    /// Gap below which a pair is a candidate contact (length).
    pub alert: f64,
    /// Largest centre distance of a candidate pair: the cell size (length).
    pub reach: f64,
    /// Mean disc radius (length; 1 without discs): the scale of the overlap criterion.
    pub mean_radius: f64,
    /// Strips the domain is split into (at least 1, at most one per cell column).
    pub strips: usize,
}

/// Run the neighbour search for this step into `grid`.
pub(crate) fn find(
    discs: &Discs,
    walls: &[Wall],
    solver: &SolverParams,
    cohesion_range: f64,
    period: Option<Period>,
    grid: &mut Grid,
) -> Neighbourhood {
    let n = discs.len();
    let dt = solver.time_step;
    let mut vmax: f64 = 0.0;
    let mut rmax: f64 = 0.0;
    let mut rsum = 0.0;
    for i in 0..n {
        let v2 = discs.vx[i].powi(2) + discs.vy[i].powi(2);
        vmax = vmax.max(v2);
        rmax = rmax.max(discs.radius[i]);
        rsum += discs.radius[i];
    }
    let mut vmax = vmax.sqrt();
    for w in walls {
        vmax = vmax.max(w.velocity.abs());
    }
    let mean_radius = if n > 0 { rsum / n as f64 } else { 1.0 };
    let alert = solver
        .alert_distance
        .max(cohesion_range + 4.0 * vmax * dt + 1e-9 * rmax);
    let reach = 2.0 * rmax + alert;
    grid.cells.build(&discs.x, &discs.y, reach, period);
    let strips = grid.split(solver.strips as usize, n);
    Neighbourhood {
        alert,
        reach,
        mean_radius,
        strips,
    }
}

impl Grid {
    /// Cut the cell columns into `wanted` strips (see [`split_columns`]). Returns the number of
    /// strips.
    fn split(&mut self, wanted: usize, n: usize) -> usize {
        let cells = &self.cells;
        split_columns(
            cells.nx,
            wanted,
            n,
            |c| cells.column_range(c, c).0,
            &mut self.strip_columns,
            &mut self.strip_bodies,
        )
    }
}

/// Cut `nx` cell columns into `wanted` strips (fewer when there are fewer columns), balanced
/// by body count (`first_body(c)`: the first solver body of column `c`, `n` for `c = nx`): a
/// pure function of the state, so the split is the same on any number of threads. Every strip
/// keeps one column. Fills the column and body bounds (`strips + 1` each) and returns the
/// number of strips. Shared by the disc and the sphere worlds.
pub(crate) fn split_columns(
    nx: usize,
    wanted: usize,
    n: usize,
    first_body: impl Fn(usize) -> usize,
    strip_columns: &mut Vec<usize>,
    strip_bodies: &mut Vec<usize>,
) -> usize {
    let strips = wanted.min(nx).max(1);
    strip_columns.clear();
    strip_columns.push(0);
    for k in 1..strips {
        let target = k * n / strips;
        let mut c = strip_columns[k - 1] + 1;
        while c < nx - (strips - k) && first_body(c) < target {
            c += 1;
        }
        strip_columns.push(c);
    }
    strip_columns.push(nx);
    strip_bodies.clear();
    for &c in strip_columns.iter() {
        strip_bodies.push(first_body(c));
    }
    strips
}
