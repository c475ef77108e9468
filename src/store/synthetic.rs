//! Realistic, varying samples and scratch directories, for the store's tests and benchmark
//! (and the daemon's tests). Deterministic: a seed gives the same samples every time.

use std::path::{Path, PathBuf};

use biax_rig::types::{
    AxisSetpoint, AxisState, AxisStatus, Derived, LoadCellId, LoadCellReading, PlateId, Sample,
    Wrench5,
};

/// Makes a stream of samples like a slow biaxial compaction at 1 kHz: the x plates close at
/// 10 µm/s, the y plates hold, forces grow, and every channel carries amplifier noise (so
/// the codec sees real entropy, not constants).
#[derive(Debug, Clone)]
pub struct SampleGenerator {
    state: u64,
    sequence: u64,
    /// Sample period (s).
    pub period_s: f64,
}

impl SampleGenerator {
    /// A generator whose noise follows from `seed`.
    pub fn new(seed: u64) -> Self {
        SampleGenerator {
            state: seed ^ 0x9e37_79b9_7f4a_7c15,
            sequence: 0,
            period_s: 1e-3,
        }
    }

    /// Uniform noise in [-1, 1) (splitmix64).
    fn noise(&mut self) -> f64 {
        self.state = self.state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }

    /// The next sample (sequence numbers from 0, times `sequence × period_s`).
    pub fn next_sample(&mut self) -> Sample {
        let sequence = self.sequence;
        self.sequence += 1;
        let time_s = sequence as f64 * self.period_s;
        let closing_m = 10e-6 * time_s;
        let positions_m = [-0.05 + closing_m, 0.05 - closing_m, -0.05, 0.05];
        let velocities_m_per_s = [10e-6, -10e-6, 0.0, 0.0];
        let axes = PlateId::ALL.map(|plate| {
            let i = plate.index();
            AxisStatus {
                plate,
                position_m: positions_m[i],
                velocity_m_per_s: velocities_m_per_s[i],
                state: if i < 2 {
                    AxisState::Moving
                } else {
                    AxisState::Idle
                },
                time_s,
            }
        });
        let setpoints = PlateId::ALL.map(|plate| {
            let i = plate.index();
            AxisSetpoint {
                plate,
                target_position_m: [-0.04, 0.04, -0.05, 0.05][i],
                velocity_m_per_s: velocities_m_per_s[i],
            }
        });
        let lx_m = positions_m[1] - positions_m[0];
        let ly_m = positions_m[3] - positions_m[2];
        let lz_m = 0.1;
        let force_n = 200.0 + 50.0 * time_s;
        let [lc1, lc2, lc3] = LoadCellId::ALL.map(|cell| {
            let mut wrench = [force_n, 0.5, -0.3, 0.02, -0.01];
            let mut raw = [0.0; 5];
            for k in 0..5 {
                wrench[k] += 0.05 * self.noise();
                raw[k] = wrench[k] * 1e-3 + 1e-7 * self.noise();
            }
            LoadCellReading {
                cell,
                calibration_id: format!("{}-2026-11-30", cell.key()),
                tare_count: 1,
                raw,
                wrench: Wrench5::from_array(wrench),
                time_s: time_s - 0.0002,
            }
        });
        let volume_m3 = lx_m * ly_m * lz_m;
        let solid_m3 = 1.0 / 7800.0;
        Sample {
            sequence,
            time_s,
            axes,
            setpoints,
            derived: Derived {
                lx_m,
                ly_m,
                lz_m,
                volume_m3,
                stress_x_pa: lc2.wrench.normal_force_n / (ly_m * lz_m),
                stress_y_pa: lc3.wrench.normal_force_n / (lx_m * lz_m),
                stress_z_pa: lc1.wrench.normal_force_n / (lx_m * ly_m),
                void_ratio: Some(volume_m3 / solid_m3 - 1.0),
                porosity: Some(1.0 - solid_m3 / volume_m3),
            },
            load_cells: [lc1, lc2, lc3],
        }
    }
}

/// A fresh directory under the system temp dir, removed (with its contents) on drop.
#[derive(Debug)]
pub struct ScratchDir {
    path: PathBuf,
}

impl ScratchDir {
    /// Creates `<temp>/biax-<label>-<pid>-<nanos>-<n>`.
    pub fn new(label: &str) -> std::io::Result<Self> {
        use std::sync::atomic::{AtomicU64, Ordering};
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos())
            .unwrap_or(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let path =
            std::env::temp_dir().join(format!("biax-{label}-{}-{nanos}-{n}", std::process::id()));
        std::fs::create_dir_all(&path)?;
        Ok(ScratchDir { path })
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for ScratchDir {
    fn drop(&mut self) {
        // Best effort: a leftover temp dir is harmless.
        let _ = std::fs::remove_dir_all(&self.path);
    }
}
