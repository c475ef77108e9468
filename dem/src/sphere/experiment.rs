//! The 3D compaction experiment (DEM.md sections 7 and 9): a sphere configuration under a
//! pressure-controlled piston on the top face, run to static for each `x₃ = F_C / (σ r²)`
//! (the paper's 3D reading σ0 = F_C / r², section 4), by independent runs or a ramp.

use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{DemError, Result, positive};
use crate::experiment::{DEFAULT_MAX_ITERATIONS, SweepMode, converged, csv_records};
use crate::measure::StaticCriteria;
use crate::params::SolverParams;
use crate::sphere::boundary::{Face, SphereWall};
use crate::sphere::generators::{SphereConfiguration, sphere_mass};
use crate::sphere::law::{SphereLaw, SphereWallLaw};
use crate::sphere::measure::{box_packing, contact_stats};
use crate::sphere::world::SphereWorld;
use crate::wall::WallKind;

/// Parameters of one 3D compaction (everything except σ).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SphereCompactionParams {
    /// Sphere–sphere law; its `cohesion_force` is F_C.
    pub law: SphereLaw,
    /// Sphere–wall law (frictionless, non-cohesive by default).
    pub wall_law: SphereWallLaw,
    /// Solver parameters; `time_step` and C2's `velocity_floor` are overwritten from
    /// [`Self::time_step_factor`] and [`Self::velocity_floor_factor`]. Default:
    /// it_max [`DEFAULT_MAX_ITERATIONS`] and the 2D compaction's [`converged`] criteria.
    pub solver: SolverParams,
    /// Δt = factor × √(m r / F_ref) with F_ref = max(F_C, σ r²) (dimensionless). Default 0.02.
    pub time_step_factor: f64,
    /// Piston mass per box area, in sphere masses per r² (dimensionless). Default 0.25, one
    /// square layer of spheres.
    pub piston_mass_per_area: f64,
    /// Duration of the linear rise of σ from its previous value (0 for a fresh run), in units
    /// of √(m r / F_ref) (dimensionless). Default 20, as in 2D.
    pub load_rise_time: f64,
    /// Step budget per run (or per ramp stage).
    pub max_steps: u64,
    /// Multiplies the three thresholds of [`StaticCriteria::scaled`] (dimensionless).
    pub static_tolerance_factor: f64,
    /// Static window in steps. Default 200.
    pub static_window_steps: u32,
    /// C2's velocity floor as a multiple of v_ref = √(F_ref r / m) (dimensionless); overwrites
    /// `solver.convergence.velocity_floor`. Default 1e-6, a hundred times below the static
    /// detector's speeds (1e-4 v_ref). The 2D solver's absolute floor of 1e-9 made a resting
    /// 84-sphere fractal stop 83 % of its steps at the iteration cap (1e-6: none; same ε).
    pub velocity_floor_factor: f64,
}

impl Default for SphereCompactionParams {
    fn default() -> Self {
        Self {
            law: SphereLaw::default(),
            wall_law: SphereWallLaw::default(),
            solver: SolverParams {
                max_iterations: DEFAULT_MAX_ITERATIONS,
                convergence: converged(),
                ..Default::default()
            },
            time_step_factor: 0.02,
            piston_mass_per_area: 0.25,
            load_rise_time: 20.0,
            max_steps: 200_000,
            static_tolerance_factor: 1.0,
            static_window_steps: 200,
            velocity_floor_factor: 1e-6,
        }
    }
}

impl SphereCompactionParams {
    /// Check the parameters.
    pub fn validate(&self) -> Result<()> {
        self.law.validate()?;
        self.wall_law.validate()?;
        self.solver.validate()?;
        positive("compaction.time_step_factor", self.time_step_factor)?;
        positive("compaction.piston_mass_per_area", self.piston_mass_per_area)?;
        positive(
            "compaction.static_tolerance_factor",
            self.static_tolerance_factor,
        )?;
        crate::error::non_negative("compaction.load_rise_time", self.load_rise_time)?;
        positive(
            "compaction.velocity_floor_factor",
            self.velocity_floor_factor,
        )?;
        if self.law.cohesion_force <= 0.0 {
            return Err(DemError::InvalidParameter {
                name: "sphere_law.cohesion_force",
                value: self.law.cohesion_force,
                requirement: "must be > 0: the experiment is parametrised by x₃ = F_C / (σ r²)",
            });
        }
        Ok(())
    }

    fn reference_force(&self, stress: f64, radius: f64) -> f64 {
        self.law.cohesion_force.max(stress * radius * radius)
    }

    fn time_step(&self, stress: f64, radius: f64) -> f64 {
        let f_ref = self.reference_force(stress, radius);
        self.time_step_factor * (sphere_mass(radius) * radius / f_ref).sqrt()
    }

    fn velocity_floor(&self, stress: f64, radius: f64) -> f64 {
        let f_ref = self.reference_force(stress, radius);
        self.velocity_floor_factor * (f_ref * radius / sphere_mass(radius)).sqrt()
    }

    /// The static criteria at `stress` for spheres of `radius` (F_ref = max(F_C, σ r²)).
    pub fn criteria(&self, stress: f64, radius: f64) -> StaticCriteria {
        let f_ref = self.reference_force(stress, radius);
        let mut c = StaticCriteria::scaled(f_ref, radius, sphere_mass(radius));
        c.kinetic_energy_per_disc *= self.static_tolerance_factor;
        c.piston_speed *= self.static_tolerance_factor;
        c.height_change *= self.static_tolerance_factor;
        c.window_steps = self.static_window_steps;
        c
    }
}

/// One point of the 3D curve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SphereCompactionResult {
    /// x₃ = F_C / (σ r²) (dimensionless).
    pub x: f64,
    /// σ (force per area).
    pub stress: f64,
    /// F_C (force).
    pub cohesion_force: f64,
    /// Box porosity ε = 1 − Σ (4/3) π r³ / (L_x L_y H), H from the floor to the piston.
    pub porosity: f64,
    /// Void ratio e (dimensionless).
    pub void_ratio: f64,
    /// Mean coordination number (contacts within d_c; wall contacts count once).
    pub coordination: f64,
    /// Fraction of contacts at the Coulomb bound.
    pub sliding_fraction: f64,
    /// Fraction of contacts at the rolling bound.
    pub rolling_fraction: f64,
    /// Fraction of contacts at the torsion bound.
    pub twisting_fraction: f64,
    /// Piston height above the floor (length).
    pub height: f64,
    /// Steps of this run (or ramp stage).
    pub steps: u64,
    /// Mean Gauss–Seidel sweeps per step.
    pub mean_iterations: f64,
    /// Local solves done.
    pub contact_updates: u64,
    /// Fraction of the steps whose sweeps stopped at the iteration cap unconverged.
    pub capped_fraction: f64,
    /// Whether the static criteria were met.
    pub reached_static: bool,
    /// Wall time (s).
    pub wall_time_s: f64,
}

/// The world of a 3D compaction: the configuration plus a top piston resting on the highest
/// sphere.
pub fn compaction_world(
    config: &SphereConfiguration,
    stress: f64,
    params: &SphereCompactionParams,
) -> Result<SphereWorld> {
    params.validate()?;
    positive("compaction.stress", stress)?;
    config.validate()?;
    let r = config.mean_radius();
    let mass = params.piston_mass_per_area * config.lx * config.ly * sphere_mass(r) / (r * r);
    let piston = SphereWall::piston(Face::Top, config.top(), mass, stress);
    let mut solver = params.solver;
    solver.time_step = params.time_step(stress, r);
    solver.convergence.velocity_floor = params.velocity_floor(stress, r);
    config.to_world(params.law, params.wall_law, solver, vec![piston])
}

/// Set σ on the world's piston with the matching time step (rising linearly from its previous
/// value, or from 0 on a fresh world), run to static, and measure.
pub fn compact_world(
    world: &mut SphereWorld,
    stress: f64,
    params: &SphereCompactionParams,
) -> Result<SphereCompactionResult> {
    positive("compaction.stress", stress)?;
    let k = world
        .wall_on(Face::Top)
        .ok_or_else(|| DemError::InvalidConfiguration("no top piston".into()))?;
    let n = world.spheres.len().max(1);
    let r = world.spheres.radius.iter().sum::<f64>() / n as f64;
    let (mass, previous) = match world.walls[k].kind {
        WallKind::Piston { mass, stress } => (mass, stress),
        _ => {
            return Err(DemError::InvalidConfiguration(
                "the top wall is not a piston".into(),
            ));
        }
    };
    let start = Instant::now();
    let from = if world.steps == 0 { 0.0 } else { previous };
    world.solver.time_step = params.time_step(stress, r);
    world.solver.convergence.velocity_floor = params.velocity_floor(stress, r);
    let rise_steps =
        ((params.load_rise_time / params.time_step_factor).ceil() as u64).min(params.max_steps);
    let (mut updates, mut iterations, mut capped) = (0u64, 0u64, 0u64);
    for s in 1..=rise_steps {
        let f = s as f64 / rise_steps as f64;
        world.walls[k].kind = WallKind::Piston {
            mass,
            stress: from + f * (stress - from),
        };
        let st = world.step()?;
        updates += st.contact_updates;
        iterations += st.iterations as u64;
        capped += u64::from(!st.converged);
    }
    world.walls[k].kind = WallKind::Piston { mass, stress };
    let budget = params.max_steps.saturating_sub(rise_steps).max(1);
    let rep = world.run_until_static(&params.criteria(stress, r), budget)?;
    let steps = rep.steps + rise_steps;
    let packing = box_packing(world)?;
    let cs = contact_stats(world);
    let fc = world.law.cohesion_force;
    Ok(SphereCompactionResult {
        x: fc / (stress * r * r),
        stress,
        cohesion_force: fc,
        porosity: packing.porosity,
        void_ratio: packing.void_ratio,
        coordination: cs.coordination,
        sliding_fraction: cs.sliding_fraction,
        rolling_fraction: cs.rolling_fraction,
        twisting_fraction: cs.twisting_fraction,
        height: world.box_height().unwrap_or(0.0),
        steps,
        mean_iterations: (rep.iterations + iterations) as f64 / steps.max(1) as f64,
        contact_updates: rep.contact_updates + updates,
        capped_fraction: (rep.capped_steps + capped) as f64 / steps.max(1) as f64,
        reached_static: rep.reached_static,
        wall_time_s: start.elapsed().as_secs_f64(),
    })
}

/// One independent 3D compaction of `config` under σ.
pub fn compact(
    config: &SphereConfiguration,
    stress: f64,
    params: &SphereCompactionParams,
) -> Result<(SphereCompactionResult, SphereWorld)> {
    let mut w = compaction_world(config, stress, params)?;
    let res = compact_world(&mut w, stress, params)?;
    Ok((res, w))
}

/// σ of `x₃` for `config` with `params`' F_C: σ = F_C / (x₃ r²).
pub fn stress_of(config: &SphereConfiguration, x3: f64, params: &SphereCompactionParams) -> f64 {
    let r = config.mean_radius();
    params.law.cohesion_force / (x3 * r * r)
}

/// Run the whole 3D curve for `config`; `progress` is called once per finished point.
pub fn sweep(
    config: &SphereConfiguration,
    xs: &[f64],
    mode: SweepMode,
    params: &SphereCompactionParams,
    progress: &(dyn Fn(&SphereCompactionResult) + Sync),
) -> Result<Vec<SphereCompactionResult>> {
    params.validate()?;
    for &x in xs {
        positive("sweep.x", x)?;
    }
    match mode {
        SweepMode::Independent => xs
            .par_iter()
            .map(|&x| {
                let (res, _) = compact(config, stress_of(config, x, params), params)?;
                progress(&res);
                Ok(res)
            })
            .collect(),
        SweepMode::Ramp => {
            let mut sorted = xs.to_vec();
            sorted.sort_by(|a, b| b.total_cmp(a));
            let mut out = Vec::with_capacity(sorted.len());
            let Some(&first) = sorted.first() else {
                return Ok(out);
            };
            let mut w = compaction_world(config, stress_of(config, first, params), params)?;
            for &x in &sorted {
                let res = compact_world(&mut w, stress_of(config, x, params), params)?;
                progress(&res);
                out.push(res);
            }
            Ok(out)
        }
    }
}

/// Header of [`csv_rows`]: the 2D sweep's columns with `x3` for `x` and the twisting fraction.
pub const CSV_HEADER: &str = "series,x3,stress,cohesion_force,porosity,void_ratio,coordination,sliding_fraction,rolling_fraction,twisting_fraction,height,steps,mean_iterations,contact_updates,reached_static,wall_time_s,capped_fraction";

/// CSV rows (no header) of one 3D series.
pub fn csv_rows(series: &str, results: &[SphereCompactionResult]) -> String {
    csv_records(results.iter().map(|r| {
        vec![
            series.to_string(),
            format!("{:.6e}", r.x),
            format!("{:.6e}", r.stress),
            format!("{:.6e}", r.cohesion_force),
            format!("{:.6}", r.porosity),
            format!("{:.6}", r.void_ratio),
            format!("{:.4}", r.coordination),
            format!("{:.4}", r.sliding_fraction),
            format!("{:.4}", r.rolling_fraction),
            format!("{:.4}", r.twisting_fraction),
            format!("{:.4}", r.height),
            r.steps.to_string(),
            format!("{:.2}", r.mean_iterations),
            r.contact_updates.to_string(),
            r.reached_static.to_string(),
            format!("{:.3}", r.wall_time_s),
            format!("{:.4}", r.capped_fraction),
        ]
    }))
}
