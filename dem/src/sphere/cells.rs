//! Neighbour search of the 3D core: a cell list (cells at least as wide as the candidate reach),
//! periodic in x and/or y with the minimal image. Its cell order is also the solver's body
//! order (spatially sorted: neighbours sit close in memory).

use crate::sphere::boundary::Periodicity;

/// Scratch and result of one neighbour search.
#[derive(Debug, Default, Clone)]
pub(crate) struct CellList3 {
    /// Solver index → sphere index.
    pub order: Vec<u32>,
    /// Sphere index → solver index.
    pub rank: Vec<u32>,
    /// Start of each cell in `order` (cells + 1 entries).
    cell_start: Vec<u32>,
    /// Scratch: cell of each sphere, then the fill pointers.
    cell_of: Vec<u32>,
    dims: [usize; 3],
}

/// One candidate pair (solver indices `a < b` in no particular sense), with the minimal-image
/// separation `b − a` and its length.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Candidate3 {
    pub a: u32,
    pub b: u32,
    pub d: [f64; 3],
    pub dist: f64,
}

/// Cells per axis and their origin and width along one axis.
fn axis_cells(
    lo: f64,
    hi: f64,
    cell: f64,
    period: Option<crate::sphere::Period>,
) -> (usize, f64, f64) {
    match period {
        Some(p) => {
            let mut k = (p.length / cell).floor().max(1.0) as usize;
            // Fewer than 3 cells would make the neighbours left and right the same cell.
            if k < 3 {
                k = 1;
            }
            (k, p.min, p.length / k as f64)
        }
        None => (((hi - lo) / cell).floor() as usize + 1, lo, cell),
    }
}

impl CellList3 {
    /// Sort the spheres into cells of side ≥ `cell` (doubled while there would be more than
    /// 4 n + 64 cells).
    pub fn build(&mut self, pos: [&[f64]; 3], cell: f64, period: &Periodicity) {
        let n = pos[0].len();
        let mut lo = [0.0; 3];
        let mut hi = [0.0; 3];
        for k in 0..3 {
            let (a, b) = pos[k]
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                    (a.min(v), b.max(v))
                });
            if n > 0 {
                (lo[k], hi[k]) = (a, b);
            }
        }
        let mut cell = cell;
        let (dims, origin, width) = loop {
            let mut dims = [0; 3];
            let mut origin = [0.0; 3];
            let mut width = [0.0; 3];
            for k in 0..3 {
                (dims[k], origin[k], width[k]) = axis_cells(lo[k], hi[k], cell, period.axis(k));
            }
            let total = dims[0].saturating_mul(dims[1]).saturating_mul(dims[2]);
            if total <= 4 * n + 64 {
                break (dims, origin, width);
            }
            cell *= 2.0;
        };
        self.dims = dims;
        let cells = dims[0] * dims[1] * dims[2];
        self.cell_start.clear();
        self.cell_start.resize(cells + 1, 0);
        self.cell_of.clear();
        for i in 0..n {
            let mut idx = [0usize; 3];
            for k in 0..3 {
                let u = ((pos[k][i] - origin[k]) / width[k]).floor().max(0.0) as usize;
                idx[k] = u.min(dims[k] - 1);
            }
            let c = ((idx[0] * dims[1] + idx[1]) * dims[2] + idx[2]) as u32;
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
        for i in 0..n {
            let c = self.cell_of[i] as usize;
            // cell_start[c] is used as the fill pointer, restored below.
            let s = self.cell_start[c];
            self.order[s as usize] = i as u32;
            self.rank[i] = s;
            self.cell_start[c] += 1;
        }
        for c in (1..=cells).rev() {
            self.cell_start[c] = self.cell_start[c - 1];
        }
        self.cell_start[0] = 0;
    }

    /// The distinct cells next to cell `(i, j, k)` (itself included), wrapping periodic axes.
    fn neighbours(&self, at: [usize; 3], period: &Periodicity, out: &mut Vec<usize>) {
        out.clear();
        let d = self.dims;
        let mut range = [[usize::MAX; 3]; 3];
        for k in 0..3 {
            for (s, off) in [-1i64, 0, 1].iter().enumerate() {
                let v = at[k] as i64 + off;
                range[k][s] = if v >= 0 && (v as usize) < d[k] {
                    v as usize
                } else if period.axis(k).is_some() && d[k] > 1 {
                    v.rem_euclid(d[k] as i64) as usize
                } else {
                    usize::MAX
                };
            }
        }
        for &a in &range[0] {
            for &b in &range[1] {
                for &c in &range[2] {
                    if a != usize::MAX && b != usize::MAX && c != usize::MAX {
                        out.push((a * d[1] + b) * d[2] + c);
                    }
                }
            }
        }
        out.sort_unstable();
        out.dedup();
    }

    /// Call `f` once for every pair with a minimal-image centre distance below `reach`, cell
    /// by cell in solver order.
    pub fn for_each_pair(
        &self,
        pos: [&[f64]; 3],
        reach: f64,
        period: &Periodicity,
        f: impl FnMut(Candidate3),
    ) {
        self.pairs_from_columns(pos, reach, period, 0..self.dims[0], false, f);
    }

    /// The pairs found from the cells of `columns` (x indices), each with the cells after it.
    /// With `wrap_forward` the pairs across a periodic x wrap are found from the last column
    /// (its next column is column 0) instead of from column 0: a split step's strip then finds
    /// only pairs with itself and with the next strip. The union over all columns is every
    /// pair once either way.
    pub fn pairs_from_columns(
        &self,
        pos: [&[f64]; 3],
        reach: f64,
        period: &Periodicity,
        columns: std::ops::Range<usize>,
        wrap_forward: bool,
        mut f: impl FnMut(Candidate3),
    ) {
        let d = self.dims;
        let column = d[1] * d[2];
        let reach2 = reach * reach;
        let mut near = Vec::with_capacity(27);
        for ci in columns {
            for cj in 0..d[1] {
                for ck in 0..d[2] {
                    let c = (ci * d[1] + cj) * d[2] + ck;
                    let (s0, s1) = (self.cell_start[c] as usize, self.cell_start[c + 1] as usize);
                    if s0 == s1 {
                        continue;
                    }
                    self.neighbours([ci, cj, ck], period, &mut near);
                    let after = |o: usize| {
                        if !wrap_forward || d[0] < 3 {
                            return o >= c;
                        }
                        let oi = o / column;
                        match (ci, oi) {
                            (0, x) if x == d[0] - 1 => false,
                            (x, 0) if x == d[0] - 1 => true,
                            _ => o >= c,
                        }
                    };
                    for &o in near.iter().filter(|&&o| after(o)) {
                        let (t0, t1) =
                            (self.cell_start[o] as usize, self.cell_start[o + 1] as usize);
                        for sa in s0..s1 {
                            let ia = self.order[sa] as usize;
                            let pa = [pos[0][ia], pos[1][ia], pos[2][ia]];
                            let from = if o == c { sa + 1 } else { t0 };
                            for sb in from..t1 {
                                let ib = self.order[sb] as usize;
                                let mut dv =
                                    [pos[0][ib] - pa[0], pos[1][ib] - pa[1], pos[2][ib] - pa[2]];
                                period.minimal_image(&mut dv);
                                let d2 = dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2];
                                if d2 < reach2 {
                                    f(Candidate3 {
                                        a: sa as u32,
                                        b: sb as u32,
                                        d: dv,
                                        dist: d2.sqrt(),
                                    });
                                }
                            }
                        }
                    }
                }
            }
        }
    }

    /// Cell columns along x (the strips of a split step are made of whole columns).
    pub fn columns(&self) -> usize {
        self.dims[0]
    }

    /// First solver body of column `c` (`c = columns()` gives the body count): the order is
    /// x-major, so a block of columns is a contiguous range of bodies.
    pub fn column_start(&self, c: usize) -> usize {
        self.cell_start[c * self.dims[1] * self.dims[2]] as usize
    }

    /// Heap bytes (from the capacities).
    pub fn bytes(&self) -> usize {
        (self.order.capacity()
            + self.rank.capacity()
            + self.cell_start.capacity()
            + self.cell_of.capacity())
            * 4
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sphere::Period;
    use rand::{Rng, SeedableRng};

    #[test]
    fn cell_list_finds_exactly_the_brute_force_pairs() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let reach = 2.1;
        for &(l, px, py) in &[
            (12.0, true, true),
            (12.0, false, false),
            (12.0, true, false),
            (5.0, true, true),
            (7.0, false, true),
        ] {
            let n = 400;
            let mut p: [Vec<f64>; 3] = Default::default();
            for _ in 0..n {
                p[0].push(rng.random::<f64>() * l);
                p[1].push(rng.random::<f64>() * l);
                p[2].push(rng.random::<f64>() * 9.0);
            }
            let per = |on: bool| {
                on.then_some(Period {
                    min: 0.0,
                    length: l,
                })
            };
            let period = Periodicity {
                x: per(px),
                y: per(py),
            };
            let pos = [&p[0][..], &p[1][..], &p[2][..]];
            let mut cl = CellList3::default();
            cl.build(pos, reach, &period);
            let mut got = Vec::new();
            cl.for_each_pair(pos, reach, &period, |c| {
                let (i, j) = (cl.order[c.a as usize], cl.order[c.b as usize]);
                got.push((i.min(j), i.max(j)));
            });
            got.sort_unstable();
            let before = got.len();
            got.dedup();
            assert_eq!(before, got.len(), "duplicates (l={l}, {px}, {py})");
            let mut want = Vec::new();
            for i in 0..n {
                for j in i + 1..n {
                    let mut d = [p[0][j] - p[0][i], p[1][j] - p[1][i], p[2][j] - p[2][i]];
                    period.minimal_image(&mut d);
                    if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < reach * reach {
                        want.push((i as u32, j as u32));
                    }
                }
            }
            assert_eq!(got, want, "l={l}, {px}, {py}");
            // Column blocks (a split step's strips) with the wrap found forward: the same
            // pairs, once.
            let d0 = cl.columns();
            let mut split = Vec::new();
            for (c0, c1) in [(0, d0 / 3), (d0 / 3, d0 - 1), (d0 - 1, d0)] {
                cl.pairs_from_columns(pos, reach, &period, c0..c1, px, |c| {
                    let (i, j) = (cl.order[c.a as usize], cl.order[c.b as usize]);
                    split.push((i.min(j), i.max(j)));
                });
            }
            split.sort_unstable();
            assert_eq!(split, want, "split: l={l}, {px}, {py}");
        }
    }
}
