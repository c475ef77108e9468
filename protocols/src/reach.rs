//! Where the plates can be at each step of a protocol, as far as validation can know, so that
//! targets, stop positions and path points are checked against the box (opposite plates between
//! `geometry.min_opposite_distance_m` and the smaller of `max_opposite_distance_m` and
//! `plate_face_length_m`), not only against each plate's own travel.
//!
//! Each plate is a [`Span`] of positions: exact from home and after a `move`, an interval after
//! steps whose end depends on the powder (contact, stress control). A check refuses a value only
//! when *no* position the plates may have makes a legal box, so it never refuses a protocol that
//! could run; where the plates are known (from home, after moves) it is exact. The supervisor
//! still checks every command at run time, whatever validation knew.
//!
//! Validation assumes a run starts from home, as the strain limits always have (strain counts
//! from the box at the start of the run).

use biax_rig::limits::GEOMETRY_TOLERANCE_M;
use biax_rig::{BoxAxis, PlateId};

use crate::rig_context::RigContext;

/// A closed interval (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Span {
    /// Lowest value.
    pub lo: f64,
    /// Highest value.
    pub hi: f64,
}

impl Span {
    /// One value.
    pub fn exact(v: f64) -> Span {
        Span { lo: v, hi: v }
    }

    /// The interval between two values, in either order.
    pub fn between(a: f64, b: f64) -> Span {
        Span {
            lo: a.min(b),
            hi: a.max(b),
        }
    }

    /// Whether the two overlap (within the geometry tolerance the supervisor allows).
    pub fn meets(self, o: Span) -> bool {
        self.lo <= o.hi + GEOMETRY_TOLERANCE_M && o.lo <= self.hi + GEOMETRY_TOLERANCE_M
    }

    /// The common part, or `self` when there is none.
    fn clip(self, o: Span) -> Span {
        let s = Span {
            lo: self.lo.max(o.lo),
            hi: self.hi.min(o.hi),
        };
        if s.lo <= s.hi { s } else { self }
    }

    /// Scaled by a positive factor.
    pub fn scale(self, k: f64) -> Span {
        Span::between(self.lo * k, self.hi * k)
    }

    /// In millimetres, for messages: `20.0 mm` or `35.0–95.0 mm`.
    pub fn mm(self) -> String {
        if (self.hi - self.lo).abs() < 1e-7 {
            format!("{:.1} mm", self.lo * 1e3)
        } else {
            format!("{:.1}–{:.1} mm", self.lo * 1e3, self.hi * 1e3)
        }
    }
}

/// Where each plate may be, in [`PlateId::ALL`] order, with the rig's travel and box limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plates {
    at: [Span; 4],
    travel: [Span; 4],
    box_m: Span,
}

impl Plates {
    /// The plates at home.
    pub fn home(rig: &RigContext) -> Plates {
        let l = &rig.limits;
        Plates {
            at: rig.home_positions_m.map(Span::exact),
            travel: l
                .plates
                .map(|p| Span::between(p.travel_min_m, p.travel_max_m)),
            box_m: Span {
                lo: l.min_opposite_distance_m,
                hi: l.max_opposite_distance_m.min(l.plate_face_length_m),
            },
        }
    }

    /// Where a plate may be.
    pub fn at(&self, p: PlateId) -> Span {
        self.at[p.index()]
    }

    /// The box lengths the rig allows along either axis (m).
    pub fn box_limits(&self) -> Span {
        self.box_m
    }

    /// A plate's travel.
    pub fn travel(&self, p: PlateId) -> Span {
        self.travel[p.index()]
    }

    /// The plate ends at a known position (a move).
    pub fn set(&mut self, p: PlateId, to: Span) {
        self.at[p.index()] = to.clip(self.travel(p));
    }

    /// The plate may end anywhere in its travel (stress control, a strain path).
    pub fn free(&mut self, p: PlateId) {
        self.at[p.index()] = self.travel(p);
    }

    /// The plate moves inward only, by an unknown amount (contact, a constant-rate compaction).
    pub fn close(&mut self, p: PlateId) {
        let (t, a) = (self.travel(p), self.at(p));
        self.at[p.index()] = if p.outward_sign() > 0.0 {
            Span { lo: t.lo, hi: a.hi }
        } else {
            Span { lo: a.lo, hi: t.hi }
        };
    }

    /// The box length along `axis` the plates' spans make (m), legal or not.
    pub fn length(&self, axis: BoxAxis) -> Span {
        let [m, p] = RigContext::axis_plates(axis);
        Span {
            lo: self.at(p).lo - self.at(m).hi,
            hi: self.at(p).hi - self.at(m).lo,
        }
    }

    /// The box length along `axis` the plates may have at run time (m): within the limits
    /// the supervisor keeps.
    pub fn legal_length(&self, axis: BoxAxis) -> Span {
        self.length(axis).clip(self.box_m)
    }

    /// The box along the plate's axis when `plate` is at `value_m` and its opposite plate
    /// stays where it may be.
    pub fn length_with(&self, plate: PlateId, value_m: f64) -> Span {
        let q = self.at(plate.opposite());
        let s = plate.outward_sign();
        Span::between(s * (value_m - q.lo), s * (value_m - q.hi))
    }

    /// The box when `plate` reaches `value_m` while both plates of its axis move by the same
    /// amount in opposite directions (symmetric sides: the centre stays where it is).
    pub fn length_symmetric(&self, plate: PlateId, value_m: f64) -> Span {
        let [m, p] = RigContext::axis_plates(plate.axis());
        let c = Span {
            lo: (self.at(m).lo + self.at(p).lo) / 2.0,
            hi: (self.at(m).hi + self.at(p).hi) / 2.0,
        };
        let s = plate.outward_sign();
        Span::between(2.0 * s * (value_m - c.lo), 2.0 * s * (value_m - c.hi))
    }

    /// `self` with every plate that differs from `after` free: the state at the start of any
    /// pass of a repeat whose first pass went from `self` to `after`. Sound because a plate's
    /// span only ever depends on its own span before ([`Plates::set`], [`Plates::free`],
    /// [`Plates::close`]): a plate one pass leaves as it was, every pass leaves as it was.
    pub fn widened_by(&self, after: &Plates) -> Plates {
        let mut out = *self;
        for p in PlateId::ALL {
            if self.at(p) != after.at(p) {
                out.free(p);
            }
        }
        out
    }
}
