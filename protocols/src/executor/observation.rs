//! What the executor reads from a sample: positions, box lengths, stresses, forces and the
//! strains and void ratio it derives from them.

use biax_rig::{BoxAxis, LoadCellId, Sample};

use super::Executor;

/// One sample as the executor sees it. Per-axis arrays are x first, then y.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Observation {
    /// The sample's time (s, rig clock).
    pub time_s: f64,
    /// Face position of each plate (m), in [`biax_rig::PlateId::index`] order.
    pub position_m: [f64; 4],
    /// Velocity of each plate (m/s).
    pub velocity_m_per_s: [f64; 4],
    /// Box lengths Lx, Ly (m).
    pub length_m: [f64; 2],
    /// Normal stresses σx, σy (Pa).
    pub stress_pa: [f64; 2],
    /// Normal force of LC2 (x) and LC3 (y) (N).
    pub force_n: [f64; 2],
    /// True strain of x and y since the run's start (or since its new specimen was filled).
    pub strain: [f64; 2],
    /// Void ratio (NaN without a specimen's solid volume).
    pub void_ratio: f64,
}

/// Index of an axis in the per-axis arrays: x 0, y 1.
pub(super) fn axis_index(axis: BoxAxis) -> usize {
    match axis {
        BoxAxis::X => 0,
        BoxAxis::Y => 1,
    }
}

impl Executor {
    /// The sample as the executor sees it; the first one fixes the lengths strains count from.
    pub(super) fn observe(&mut self, s: &Sample) -> Observation {
        let d = &s.derived;
        let l = [d.lx_m, d.ly_m];
        let l0 = *self.run_start_length_m.get_or_insert(l);
        let strain = [0, 1].map(|i| {
            if l[i] > 0.0 && l0[i] > 0.0 {
                (l0[i] / l[i]).ln()
            } else {
                0.0
            }
        });
        let void_ratio = if self.plan.solid_volume_m3 > 0.0 {
            d.volume_m3 / self.plan.solid_volume_m3 - 1.0
        } else {
            f64::NAN
        };
        Observation {
            time_s: s.time_s,
            position_m: s.axes.map(|a| a.position_m),
            velocity_m_per_s: s.axes.map(|a| a.velocity_m_per_s),
            length_m: l,
            stress_pa: [d.stress_x_pa, d.stress_y_pa],
            force_n: [
                s.load_cell(LoadCellId::Lc2).wrench.normal_force_n,
                s.load_cell(LoadCellId::Lc3).wrench.normal_force_n,
            ],
            strain,
            void_ratio,
        }
    }
}
