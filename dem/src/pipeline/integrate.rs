//! Stage 5 of a step: the discs move with the velocities the solve left in their solver bodies
//! (implicit Euler on positions), and wrap into the periodic cell.

use rayon::prelude::*;

use crate::broadphase::Period;
use crate::contact::SolverBody;
use crate::discs::Discs;

/// Move every disc by `dt` with its solved velocity; `rank` maps a disc to its solver body.
/// `parallel` spreads the discs over rayon's pool (each disc is independent, so the result is
/// the same).
pub(crate) fn discs(
    discs: &mut Discs,
    bodies: &[SolverBody],
    rank: &[u32],
    dt: f64,
    period: Option<Period>,
    parallel: bool,
) {
    let integrate = |i: usize,
                     (x, y, vx, vy, angle, omega): (
        &mut f64,
        &mut f64,
        &mut f64,
        &mut f64,
        &mut f64,
        &mut f64,
    )| {
        let (bvx, bvy, bw) = bodies[rank[i] as usize].velocity();
        *vx = bvx;
        *vy = bvy;
        *omega = bw;
        *x += dt * bvx;
        *y += dt * bvy;
        *angle += dt * bw;
        if let Some(p) = period {
            let u = *x - p.x_min;
            if !(0.0..p.length).contains(&u) {
                *x = p.x_min + u.rem_euclid(p.length);
            }
        }
    };
    let d = discs;
    if parallel {
        (
            d.x.par_iter_mut(),
            d.y.par_iter_mut(),
            d.vx.par_iter_mut(),
            d.vy.par_iter_mut(),
            d.angle.par_iter_mut(),
            d.omega.par_iter_mut(),
        )
            .into_par_iter()
            .enumerate()
            .for_each(|(i, arrays)| integrate(i, arrays));
    } else {
        let arrays =
            d.x.iter_mut()
                .zip(d.y.iter_mut())
                .zip(d.vx.iter_mut())
                .zip(d.vy.iter_mut())
                .zip(d.angle.iter_mut())
                .zip(d.omega.iter_mut());
        for (i, (((((x, y), vx), vy), angle), omega)) in arrays.enumerate() {
            integrate(i, (x, y, vx, vy, angle, omega));
        }
    }
}
