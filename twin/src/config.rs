//! The twin's settings (`[twin]` in a rig description): the slice, the material, the DEM
//! solver and how the slice follows the plates. Every field has a default; the file only needs
//! what differs.

use serde::{Deserialize, Serialize};

use biax_rig::description::{DescriptionError, Problem, RigDescription, ValidRig};
use biax_rig::section::BackendSection;

/// How the twin builds its slice.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TwinConfiguration {
    /// From the specimen's preparation: a ballistic deposit for a sieved powder (capture radius
    /// from [`TwinConfig::capture_radius`]), then the z precompaction the preparation names.
    Deposit,
    /// A deterministic hierarchical fractal (hexaflake) of [`TwinConfig::fractal_hierarchies`]
    /// levels, tiled into the slice; the z precompaction still applies.
    Fractal,
}

/// Where the cohesion force F_C comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CohesionModel {
    /// Van der Waals attraction of two equal spheres at contact (Derjaguin):
    /// F_C = A r / (12 D²), A the Hamaker constant, D the contact separation. F_C ∝ r, so
    /// σ0 = F_C / (r t) ∝ 1/r: finer powders are stiffer relative to their load.
    VanDerWaals,
    /// The paper's section 4 alternative: an average magnetic dipole attraction, F_C = k r²
    /// (moments ∝ volume, force ∝ M²/r⁴). σ0 is then independent of r.
    MagneticDipole,
    /// A fixed F_C, [`TwinConfig::cohesion_force_n`].
    Fixed,
}

/// The twin's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TwinConfig {
    /// The specimen model: 2, a slice of discs in the x–z plane (fast; σy modelled), or 3, a
    /// cell of spheres with pistons on x± and y± (σy simulated). Default 2 until the 3D cell
    /// has run every shipped protocol to done.
    pub dim: u8,
    /// Discs in the slice (100–50 000). Default 2000. Cost per DEM step grows linearly.
    pub disc_count: usize,
    /// Spheres in the 3D cell, about (100–50 000): the cell is cut from a deposit, so it holds
    /// what lies below the cut. Default 2000.
    pub sphere_count: usize,
    /// Torsion friction μ_t of the 3D cell (0–1, multiplies the radius). Default 0.1.
    pub torsion_friction: f64,
    /// 3D cell: where the protocol's stated mass asks for a denser box than the deposit, settle
    /// the deposit along z until the cell holds it (default true). A 3D ballistic deposit
    /// (φ ≈ 0.16) is far looser than a sieved powder (φ ≈ 0.28); false keeps the deposit.
    pub fill_to_stated_mass: bool,
    /// How the slice is built.
    pub configuration: TwinConfiguration,
    /// Capture radius of the deposit, centre to centre in radii (2–4; 2 is plain ballistic
    /// deposition, larger is looser). Absent: chosen so the deposit's solid fraction matches the
    /// specimen's stated one (mass / (particle density × box volume)), clamped to 2–4.
    pub capture_radius: Option<f64>,
    /// Hierarchies of the fractal configuration (1–5; 7^H discs per grain). Default 3.
    pub fractal_hierarchies: u32,
    /// Seed of the deposit and of the solver's sweep order (the same seed gives the same run).
    pub seed: u64,
    /// Where F_C comes from. Default van der Waals.
    pub cohesion: CohesionModel,
    /// Hamaker constant A (J) for [`CohesionModel::VanDerWaals`]. Default 4e-19 J, the upper end
    /// of the range for metals (1.6–4.6e-19 J): an assumption for carbonyl iron.
    pub hamaker_constant_j: f64,
    /// Contact separation D (m) for [`CohesionModel::VanDerWaals`]. Default 1.65e-10 m, the cut-off
    /// that reproduces surface energies (Israelachvili); 4e-10 m is the other common choice
    /// (7 × weaker).
    pub contact_separation_m: f64,
    /// k in F_C = k r² (N/m²) for [`CohesionModel::MagneticDipole`]. Default 1.2e6 N/m², which
    /// gives the van der Waals default's F_C (1.2 µN) at r = 1 µm.
    pub dipole_coefficient_n_per_m2: f64,
    /// F_C (N) for [`CohesionModel::Fixed`].
    pub cohesion_force_n: f64,
    /// Thickness of the 2D slice in particle radii (dimensionless, > 0). Default 2 (one
    /// diameter): a 2D stress (force per length) σ₂ becomes σ = σ₂ / t, so σ0 = F_C / (r · t).
    pub slice_thickness_radii: f64,
    /// Coulomb friction μ between particles (0–1). Default 0.3.
    pub friction: f64,
    /// Rolling friction μ_r (0–1, multiplies the radius). Default 0.1.
    pub rolling_friction: f64,
    /// Cohesion range d_c in radii (0–0.1). Default 0.01.
    pub cohesion_range_radii: f64,
    /// Gauss–Seidel iteration cap per DEM step (10–1000). Default 50.
    pub max_iterations: u32,
    /// DEM time step in units of √(m r / F_C) (0.001–0.5). Default 0.1: the twin follows the
    /// plates slowly in DEM time, so a larger step keeps the wall speed low per step.
    pub time_step_factor: f64,
    /// Largest wall travel per DEM step, in radii (1e-4–0.05). Default 0.004. With the time
    /// step this is the slice's compaction speed: 0.04 √(F_C r / m) by default, slow enough that
    /// the momentum flux ρv² stays below 1e-4 σ0.
    pub wall_step_radii: f64,
    /// DEM steps an update may add, beyond those that move the walls, while the slice is not
    /// static (0–10 000). Default 20: holds relax over a few updates.
    pub relax_steps: u32,
    /// The slice is updated at most this often, in rig time (s, 0.001–1). Default 0.05: the
    /// load cells read the latest update in between, like a 20 Hz amplifier.
    pub update_interval_s: f64,
    /// Time constant of the load cells' low-pass filter on the wall reactions (s, 0.01–10).
    /// Default 0.5: a rigid packing yields in bursts; the filter reads their mean.
    pub load_filter_s: f64,
    /// σy = ν (σx + σz) in the plane-strain slice (dimensionless, 0–0.5). Default 0.3. The slice
    /// has no y direction: σy is modelled, not simulated, until the 3D core exists.
    pub plane_strain_ratio: f64,
    /// DEM step budget of the z precompaction in the preparation. Default 200 000.
    pub precompaction_max_steps: u64,
}

impl Default for TwinConfig {
    fn default() -> Self {
        TwinConfig {
            dim: 2,
            disc_count: 2000,
            sphere_count: 2000,
            torsion_friction: 0.1,
            fill_to_stated_mass: true,
            configuration: TwinConfiguration::Deposit,
            capture_radius: None,
            fractal_hierarchies: 3,
            seed: 1,
            cohesion: CohesionModel::VanDerWaals,
            hamaker_constant_j: 4e-19,
            contact_separation_m: 1.65e-10,
            dipole_coefficient_n_per_m2: 1.2e6,
            cohesion_force_n: 1.2e-6,
            slice_thickness_radii: 2.0,
            friction: 0.3,
            rolling_friction: 0.1,
            cohesion_range_radii: 0.01,
            max_iterations: 50,
            time_step_factor: 0.1,
            wall_step_radii: 0.004,
            relax_steps: 20,
            update_interval_s: 0.05,
            load_filter_s: 0.5,
            plane_strain_ratio: 0.3,
            precompaction_max_steps: 200_000,
        }
    }
}

/// `[twin]` is the twin's own section of a rig description.
impl BackendSection for TwinConfig {
    const KEY: &'static str = "twin";

    fn problems(&self, _rig: &RigDescription) -> Vec<Problem> {
        TwinConfig::problems(self)
    }
}

impl TwinConfig {
    /// The twin's settings of `rig`: its `[twin]` section, parsed and checked, or the defaults
    /// where the file has none.
    pub fn of(rig: &ValidRig) -> Result<TwinConfig, DescriptionError> {
        Ok(rig.section::<TwinConfig>()?.unwrap_or_default())
    }

    /// Every problem with the settings, keyed `twin.<field>`.
    pub fn problems(&self) -> Vec<Problem> {
        let mut out = Vec::new();
        let mut bad = |key: &str, message: String| {
            out.push(Problem {
                key: format!("twin.{key}"),
                message,
            })
        };
        let mut range = |key: &str, v: f64, lo: f64, hi: f64, lo_open: bool| {
            let ok = v.is_finite() && v <= hi && if lo_open { v > lo } else { v >= lo };
            if !ok {
                let l = if lo_open { "(" } else { "[" };
                bad(key, format!("= {v} must be in {l}{lo}, {hi}]"));
            }
        };
        range("disc_count", self.disc_count as f64, 100.0, 50_000.0, false);
        range(
            "sphere_count",
            self.sphere_count as f64,
            100.0,
            50_000.0,
            false,
        );
        range("torsion_friction", self.torsion_friction, 0.0, 1.0, false);
        // An integer: 2 (the slice of discs) or 3 (the cell of spheres).
        range("dim", f64::from(self.dim), 2.0, 3.0, false);
        if let Some(rc) = self.capture_radius {
            range("capture_radius", rc, 2.0, 4.0, false);
        }
        range(
            "fractal_hierarchies",
            f64::from(self.fractal_hierarchies),
            1.0,
            5.0,
            false,
        );
        range(
            "hamaker_constant_j",
            self.hamaker_constant_j,
            0.0,
            1e-17,
            true,
        );
        range(
            "contact_separation_m",
            self.contact_separation_m,
            0.0,
            1e-8,
            true,
        );
        range(
            "dipole_coefficient_n_per_m2",
            self.dipole_coefficient_n_per_m2,
            0.0,
            1e12,
            true,
        );
        range("cohesion_force_n", self.cohesion_force_n, 0.0, 1.0, true);
        range(
            "slice_thickness_radii",
            self.slice_thickness_radii,
            0.0,
            100.0,
            true,
        );
        range("friction", self.friction, 0.0, 1.0, false);
        range("rolling_friction", self.rolling_friction, 0.0, 1.0, false);
        range(
            "cohesion_range_radii",
            self.cohesion_range_radii,
            0.0,
            0.1,
            false,
        );
        range(
            "max_iterations",
            f64::from(self.max_iterations),
            10.0,
            1000.0,
            false,
        );
        range("time_step_factor", self.time_step_factor, 0.001, 0.5, false);
        range("wall_step_radii", self.wall_step_radii, 1e-4, 0.05, false);
        range(
            "relax_steps",
            f64::from(self.relax_steps),
            0.0,
            10_000.0,
            false,
        );
        range(
            "update_interval_s",
            self.update_interval_s,
            0.001,
            1.0,
            false,
        );
        range("load_filter_s", self.load_filter_s, 0.01, 10.0, false);
        range(
            "plane_strain_ratio",
            self.plane_strain_ratio,
            0.0,
            0.5,
            false,
        );
        range(
            "precompaction_max_steps",
            self.precompaction_max_steps as f64,
            1000.0,
            1e8,
            false,
        );
        out
    }
}
