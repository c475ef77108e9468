//! Neighbour search: a cell list sorted column-major, which also gives the solver's body order
//! (spatially sorted, strips contiguous).

/// Scratch and result of one neighbour search.
#[derive(Debug, Default, Clone)]
pub(crate) struct CellList {
    /// Solver index → disc index.
    pub order: Vec<u32>,
    /// Disc index → solver index.
    pub rank: Vec<u32>,
    /// Start of each cell in `order` (length cells + 1).
    pub cell_start: Vec<u32>,
    /// Scratch: cell of each disc.
    cell_of: Vec<u32>,
    pub nx: usize,
    pub ny: usize,
}

/// Periodicity of the x direction as seen by the search.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Period {
    pub x_min: f64,
    pub length: f64,
}

/// One candidate disc pair (solver indices), with the minimal-image separation `b − a`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Candidate {
    pub a: u32,
    pub b: u32,
    pub dx: f64,
    pub dy: f64,
    pub dist: f64,
}

impl CellList {
    /// Sort discs into cells of side ≥ `cell`.
    pub fn build(&mut self, x: &[f64], y: &[f64], cell: f64, period: Option<Period>) {
        let n = x.len();
        let (mut ymin, mut ymax) = (f64::INFINITY, f64::NEG_INFINITY);
        let (mut xmin, mut xmax) = (f64::INFINITY, f64::NEG_INFINITY);
        for i in 0..n {
            ymin = ymin.min(y[i]);
            ymax = ymax.max(y[i]);
            xmin = xmin.min(x[i]);
            xmax = xmax.max(x[i]);
        }
        if n == 0 {
            (xmin, xmax, ymin, ymax) = (0.0, 0.0, 0.0, 0.0);
        }
        let mut cell = cell;
        let (nx, ny, x0, cw) = loop {
            let (nx, x0, cw) = match period {
                Some(p) => {
                    let mut nx = (p.length / cell).floor().max(1.0) as usize;
                    if nx < 3 {
                        nx = 1;
                    }
                    (nx, p.x_min, p.length / nx as f64)
                }
                None => (((xmax - xmin) / cell).floor() as usize + 1, xmin, cell),
            };
            let ny = ((ymax - ymin) / cell).floor() as usize + 1;
            if nx.saturating_mul(ny) <= 4 * n + 64 {
                break (nx, ny, x0, cw);
            }
            cell *= 2.0;
        };
        self.nx = nx;
        self.ny = ny;
        let cells = nx * ny;
        self.cell_start.clear();
        self.cell_start.resize(cells + 1, 0);
        self.cell_of.clear();
        self.cell_of.reserve(n);
        for i in 0..n {
            let cx = (((x[i] - x0) / cw).floor().max(0.0) as usize).min(nx - 1);
            let cy = (((y[i] - ymin) / cell).floor().max(0.0) as usize).min(ny - 1);
            let c = (cx * ny + cy) as u32;
            self.cell_of.push(c);
            self.cell_start[c as usize + 1] += 1;
        }
        for c in 0..cells {
            self.cell_start[c + 1] += self.cell_start[c];
        }
        self.order.clear();
        self.order.resize(n, 0);
        self.rank.clear();
        self.rank.resize(n, 0);
        let mut fill: Vec<u32> = self.cell_start[..cells].to_vec();
        for i in 0..n {
            let c = self.cell_of[i] as usize;
            let s = fill[c];
            self.order[s as usize] = i as u32;
            self.rank[i] = s;
            fill[c] += 1;
        }
    }

    /// Call `f` once for every pair with centre distance below `reach` (a radius-aware cut is the
    /// caller's). Pairs come column by column, in solver order.
    pub fn for_each_pair(
        &self,
        x: &[f64],
        y: &[f64],
        reach: f64,
        period: Option<Period>,
        f: impl FnMut(Candidate),
    ) {
        self.for_each_pair_in_columns(0, self.nx, x, y, reach, period, f);
    }

    /// The pairs whose first disc (`a`) lies in cell columns `[c0, c1)`: those within the
    /// columns and those with the next column to the right (across the periodic wrap too).
    /// Over all columns, every pair exactly once.
    #[allow(clippy::too_many_arguments)]
    pub fn for_each_pair_in_columns(
        &self,
        c0: usize,
        c1: usize,
        x: &[f64],
        y: &[f64],
        reach: f64,
        period: Option<Period>,
        mut f: impl FnMut(Candidate),
    ) {
        let (nx, ny) = (self.nx, self.ny);
        let reach2 = reach * reach;
        let wrap = period.map(|p| p.length);
        let mut test = |sa: usize, sb: usize| {
            let ia = self.order[sa] as usize;
            let ib = self.order[sb] as usize;
            let mut dx = x[ib] - x[ia];
            if let Some(l) = wrap {
                dx -= l * (dx / l).round();
            }
            let dy = y[ib] - y[ia];
            let d2 = dx * dx + dy * dy;
            if d2 < reach2 {
                f(Candidate {
                    a: sa as u32,
                    b: sb as u32,
                    dx,
                    dy,
                    dist: d2.sqrt(),
                });
            }
        };
        for cx in c0..c1.min(nx) {
            let right = if cx + 1 < nx {
                Some(cx + 1)
            } else if period.is_some() && nx >= 3 {
                Some(0)
            } else {
                None
            };
            for cy in 0..ny {
                let c = cx * ny + cy;
                let (s0, s1) = (self.cell_start[c] as usize, self.cell_start[c + 1] as usize);
                for sa in s0..s1 {
                    for sb in sa + 1..s1 {
                        test(sa, sb);
                    }
                    let mut others = [usize::MAX; 4];
                    if cy + 1 < ny {
                        others[0] = cx * ny + cy + 1;
                    }
                    if let Some(rx) = right {
                        if cy >= 1 {
                            others[1] = rx * ny + cy - 1;
                        }
                        others[2] = rx * ny + cy;
                        if cy + 1 < ny {
                            others[3] = rx * ny + cy + 1;
                        }
                    }
                    for &o in &others {
                        if o == usize::MAX {
                            continue;
                        }
                        let (t0, t1) =
                            (self.cell_start[o] as usize, self.cell_start[o + 1] as usize);
                        for sb in t0..t1 {
                            test(sa, sb);
                        }
                    }
                }
            }
        }
    }

    /// Heap bytes of the private scratch.
    pub fn scratch_bytes(&self) -> usize {
        self.cell_of.capacity() * 4
    }

    /// Solver-index range of the bodies in columns `[c0, c1)`.
    pub fn column_range(&self, c0: usize, c1: usize) -> (usize, usize) {
        (
            self.cell_start[c0 * self.ny] as usize,
            self.cell_start[c1 * self.ny] as usize,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn brute(x: &[f64], y: &[f64], reach: f64, period: Option<Period>) -> Vec<(u32, u32)> {
        let mut v = Vec::new();
        for i in 0..x.len() {
            for j in i + 1..x.len() {
                let mut dx = x[j] - x[i];
                if let Some(p) = period {
                    dx -= p.length * (dx / p.length).round();
                }
                let dy = y[j] - y[i];
                if dx * dx + dy * dy < reach * reach {
                    v.push((i as u32, j as u32));
                }
            }
        }
        v
    }

    #[test]
    fn cell_list_finds_exactly_the_brute_force_pairs() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for &(l, periodic) in &[(40.0, true), (40.0, false), (5.0, true), (9.0, true)] {
            let n = 300;
            let x: Vec<f64> = (0..n).map(|_| rng.random::<f64>() * l).collect();
            let y: Vec<f64> = (0..n).map(|_| rng.random::<f64>() * 30.0).collect();
            let period = periodic.then_some(Period {
                x_min: 0.0,
                length: l,
            });
            let mut cl = CellList::default();
            cl.build(&x, &y, 2.1, period);
            let mut got = Vec::new();
            cl.for_each_pair(&x, &y, 2.1, period, |c| {
                let (i, j) = (cl.order[c.a as usize], cl.order[c.b as usize]);
                got.push((i.min(j), i.max(j)));
            });
            got.sort_unstable();
            let before = got.len();
            got.dedup();
            assert_eq!(
                before,
                got.len(),
                "duplicate pairs (l={l}, periodic={periodic})"
            );
            assert_eq!(
                got,
                brute(&x, &y, 2.1, period),
                "l={l}, periodic={periodic}"
            );
        }
    }
}
