//! The compaction experiment of Fig. 4 of the paper (DEM.md section 7): a configuration under a
//! pressure-controlled piston, run to static for each `x = F_C / (σ r)`, by independent runs or
//! an incremental ramp; CSV output (the figure is drawn by the `biax` crate's figures).

use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{DemError, Result, positive};
use crate::generators::{Configuration, disc_mass};
use crate::measure::{StaticCriteria, box_packing, contact_stats};
use crate::params::{ContactLaw, Convergence, SolverParams, VelocityNorm, WallLaw};
use crate::wall::{Side, Wall, WallKind};
use crate::world::World;

/// Parameters of one compaction run (everything except σ).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CompactionParams {
    /// Disc–disc contact law; its `cohesion_force` is F_C.
    pub contact_law: ContactLaw,
    /// Disc–wall law (frictionless, non-cohesive by default).
    pub wall_law: WallLaw,
    /// Solver parameters; `time_step` is overwritten from [`Self::time_step_factor`]. Default:
    /// it_max [`DEFAULT_MAX_ITERATIONS`] and the criteria of [`converged`].
    pub solver: SolverParams,
    /// Δt = factor × √(m r / F_ref) with F_ref = max(F_C, σ r) (dimensionless). Default 0.02;
    /// halving it must not change ε (S5).
    pub time_step_factor: f64,
    /// Piston mass per box width, in disc masses per radius (dimensionless). Default 0.5, one
    /// layer of discs.
    pub piston_mass_per_width: f64,
    /// Duration of the linear rise of σ from its previous value (0 for a fresh run) to its
    /// target, in units of √(m r / F_ref) (dimensionless). 0 applies σ at once (a sudden load,
    /// a dynamic collapse); a slow rise keeps the loading quasi-static. Default 20.
    pub load_rise_time: f64,
    /// Step budget per run (or per ramp stage).
    pub max_steps: u64,
    /// Multiplies the three thresholds of [`StaticCriteria::scaled`] (dimensionless). Default 1.
    pub static_tolerance_factor: f64,
    /// Static window in steps. Default 200.
    pub static_window_steps: u32,
}

/// The iteration cap of a compaction: a safety net, not the normal exit. With the default
/// criteria, a 500-disc deposit at x = 10 needs 147 sweeps a step on average and 2 % of its
/// steps reach 1000 (issue 18; at the old cap of 100, 81 % of them stopped there unconverged).
pub const DEFAULT_MAX_ITERATIONS: u32 = 1000;

/// The convergence criteria of a compaction (DEM.md section 4: C1 and C2): C1 with
/// ε_P = 1e-4 and a mean new overlap below 1e-6 r, and C2 with LMGC90's Quad norm below 1e-3.
/// Tighter settings cost sweeps without moving ε beyond the shuffle-seed scatter of a
/// 500-disc sample (0.285–0.297 over six settings at x = 10; see dem/README.md).
pub fn converged() -> Convergence {
    Convergence {
        impulse_tolerance: 1e-4,
        overlap_tolerance: 1e-6,
        velocity_norm: VelocityNorm::Quad,
        velocity_tolerance: 1e-3,
        ..Convergence::default()
    }
}

impl Default for CompactionParams {
    fn default() -> Self {
        Self {
            contact_law: ContactLaw::default(),
            wall_law: WallLaw::default(),
            solver: SolverParams {
                max_iterations: DEFAULT_MAX_ITERATIONS,
                convergence: converged(),
                ..Default::default()
            },
            time_step_factor: 0.02,
            piston_mass_per_width: 0.5,
            load_rise_time: 20.0,
            max_steps: 200_000,
            static_tolerance_factor: 1.0,
            static_window_steps: 200,
        }
    }
}

impl CompactionParams {
    /// Check the parameters.
    pub fn validate(&self) -> Result<()> {
        self.contact_law.validate()?;
        self.wall_law.validate()?;
        self.solver.validate()?;
        positive("compaction.time_step_factor", self.time_step_factor)?;
        positive(
            "compaction.piston_mass_per_width",
            self.piston_mass_per_width,
        )?;
        positive(
            "compaction.static_tolerance_factor",
            self.static_tolerance_factor,
        )?;
        crate::error::non_negative("compaction.load_rise_time", self.load_rise_time)?;
        if self.contact_law.cohesion_force <= 0.0 {
            return Err(DemError::InvalidParameter {
                name: "contact.cohesion_force",
                value: self.contact_law.cohesion_force,
                requirement: "must be > 0: the experiment is parametrised by x = F_C / (σ r)",
            });
        }
        Ok(())
    }

    fn time_step(&self, stress: f64, radius: f64) -> f64 {
        let f_ref = self.contact_law.cohesion_force.max(stress * radius);
        self.time_step_factor * (disc_mass(radius) * radius / f_ref).sqrt()
    }

    /// The static criteria of a compaction at `stress` of discs of `radius` (F_ref = max(F_C, σ r)).
    pub fn criteria(&self, stress: f64, radius: f64) -> StaticCriteria {
        let f_ref = self.contact_law.cohesion_force.max(stress * radius);
        let mut c = StaticCriteria::scaled(f_ref, radius, disc_mass(radius));
        c.kinetic_energy_per_disc *= self.static_tolerance_factor;
        c.piston_speed *= self.static_tolerance_factor;
        c.height_change *= self.static_tolerance_factor;
        c.window_steps = self.static_window_steps;
        c
    }
}

/// One point of the curve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CompactionResult {
    /// x = F_C / (σ r) (dimensionless).
    pub x: f64,
    /// σ (force per length).
    pub stress: f64,
    /// F_C (force).
    pub cohesion_force: f64,
    /// Porosity ε = 1 − N π r² / (L H) (dimensionless).
    pub porosity: f64,
    /// Void ratio e (dimensionless).
    pub void_ratio: f64,
    /// Mean coordination number (contacts within d_c; wall contacts count once).
    pub coordination: f64,
    /// Fraction of contacts at the Coulomb bound.
    pub sliding_fraction: f64,
    /// Fraction of contacts at the rolling bound.
    pub rolling_fraction: f64,
    /// Piston height above the floor (length).
    pub height: f64,
    /// Steps of this run (or ramp stage).
    pub steps: u64,
    /// Mean Gauss–Seidel sweeps per step.
    pub mean_iterations: f64,
    /// Local solves done.
    pub contact_updates: u64,
    /// Fraction of the steps whose sweeps stopped at the iteration cap unconverged
    /// (dimensionless; 0 when every step converged).
    pub capped_fraction: f64,
    /// Whether the static criteria were met.
    pub reached_static: bool,
    /// Wall time (s).
    pub wall_time_s: f64,
}

/// Mean radius of a configuration (length): the r of x = F_C / (σ r).
pub fn mean_radius(config: &Configuration) -> f64 {
    config.radius.iter().sum::<f64>() / config.len().max(1) as f64
}

/// The world of a compaction: the configuration plus a top piston resting on the highest disc.
pub fn compaction_world(
    config: &Configuration,
    stress: f64,
    params: &CompactionParams,
) -> Result<World> {
    params.validate()?;
    positive("compaction.stress", stress)?;
    config.validate()?;
    let r = mean_radius(config);
    let top = (0..config.len())
        .map(|i| config.y[i] + config.radius[i])
        .fold(config.floor, f64::max);
    let mass = params.piston_mass_per_width * config.width * disc_mass(r) / r;
    let piston = Wall::piston(Side::Top, top, mass, stress);
    let mut solver = params.solver;
    solver.time_step = params.time_step(stress, r);
    config.to_world(params.contact_law, params.wall_law, solver, vec![piston])
}

/// Set σ on the world's piston and the matching time step, run to static, and measure.
pub fn compact_world(
    world: &mut World,
    stress: f64,
    params: &CompactionParams,
) -> Result<CompactionResult> {
    positive("compaction.stress", stress)?;
    let k = world
        .wall_on(Side::Top)
        .ok_or_else(|| DemError::InvalidConfiguration("no top piston".into()))?;
    let n = world.discs.len().max(1);
    let r = world.discs.radius.iter().sum::<f64>() / n as f64;
    let (mass, previous) = match world.walls[k].kind {
        WallKind::Piston { mass, stress } => (mass, stress),
        _ => {
            return Err(DemError::InvalidConfiguration(
                "the top wall is not a piston".into(),
            ));
        }
    };
    let start = Instant::now();
    // Rise from the previous stress (a fresh world starts from 0) with the final time step.
    let from = if world.steps == 0 { 0.0 } else { previous };
    world.solver.time_step = params.time_step(stress, r);
    let rise_steps = (params.load_rise_time / params.time_step_factor).ceil() as u64;
    let rise_steps = rise_steps.min(params.max_steps);
    let mut rise_updates = 0u64;
    let mut rise_iterations = 0u64;
    let mut rise_capped = 0u64;
    for s in 1..=rise_steps {
        let f = s as f64 / rise_steps as f64;
        world.walls[k].kind = WallKind::Piston {
            mass,
            stress: from + f * (stress - from),
        };
        let st = world.step()?;
        rise_updates += st.contact_updates;
        rise_iterations += st.iterations as u64;
        rise_capped += u64::from(!st.converged);
    }
    world.walls[k].kind = WallKind::Piston { mass, stress };
    let budget = params.max_steps.saturating_sub(rise_steps).max(1);
    let mut rep = world.run_until_static(&params.criteria(stress, r), budget)?;
    rep.steps += rise_steps;
    rep.iterations += rise_iterations;
    rep.contact_updates += rise_updates;
    rep.capped_steps += rise_capped;
    let packing = box_packing(world)?;
    let cs = contact_stats(world);
    let fc = world.contact_law.cohesion_force;
    Ok(CompactionResult {
        x: fc / (stress * r),
        stress,
        cohesion_force: fc,
        porosity: packing.porosity,
        void_ratio: packing.void_ratio,
        coordination: cs.coordination,
        sliding_fraction: cs.sliding_fraction,
        rolling_fraction: cs.rolling_fraction,
        height: world.box_height().unwrap_or(0.0),
        steps: rep.steps,
        mean_iterations: rep.iterations as f64 / rep.steps.max(1) as f64,
        contact_updates: rep.contact_updates,
        capped_fraction: rep.capped_steps as f64 / rep.steps.max(1) as f64,
        reached_static: rep.reached_static,
        wall_time_s: start.elapsed().as_secs_f64(),
    })
}

/// One independent compaction of `config` under σ.
pub fn compact(
    config: &Configuration,
    stress: f64,
    params: &CompactionParams,
) -> Result<(CompactionResult, World)> {
    let mut w = compaction_world(config, stress, params)?;
    let res = compact_world(&mut w, stress, params)?;
    Ok((res, w))
}

/// How the sweep visits the x values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum SweepMode {
    /// Each x from the same as-built configuration (runs in parallel; deterministic).
    Independent,
    /// One world; σ raised stage by stage (x from large to small), each stage run to static.
    Ramp,
}

/// `points_per_decade` log-spaced x values from `x_min` to `x_max` (both included), descending.
pub fn log_spaced(x_min: f64, x_max: f64, points_per_decade: u32) -> Result<Vec<f64>> {
    positive("sweep.x_min", x_min)?;
    positive("sweep.x_max", x_max)?;
    if x_max < x_min || points_per_decade == 0 {
        return Err(DemError::InvalidConfiguration(format!(
            "sweep range [{x_min}, {x_max}] with {points_per_decade} points per decade is empty"
        )));
    }
    let decades = (x_max / x_min).log10();
    let n = (decades * points_per_decade as f64).round() as usize;
    Ok((0..=n)
        .map(|k| x_max * 10f64.powf(-(k as f64) / points_per_decade as f64))
        .collect())
}

/// Run the whole curve for `config`; `progress` is called once per finished point.
pub fn sweep(
    config: &Configuration,
    xs: &[f64],
    mode: SweepMode,
    params: &CompactionParams,
    progress: &(dyn Fn(&CompactionResult) + Sync),
) -> Result<Vec<CompactionResult>> {
    params.validate()?;
    let r = mean_radius(config);
    let fc = params.contact_law.cohesion_force;
    for &x in xs {
        positive("sweep.x", x)?;
    }
    match mode {
        SweepMode::Independent => xs
            .par_iter()
            .map(|&x| {
                let (res, _) = compact(config, fc / (x * r), params)?;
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
            let mut w = compaction_world(config, fc / (first * r), params)?;
            for &x in &sorted {
                let res = compact_world(&mut w, fc / (x * r), params)?;
                progress(&res);
                out.push(res);
            }
            Ok(out)
        }
    }
}

/// Header of [`csv_rows`].
pub const CSV_HEADER: &str = "series,x,stress,cohesion_force,porosity,void_ratio,coordination,sliding_fraction,rolling_fraction,height,steps,mean_iterations,contact_updates,reached_static,wall_time_s,capped_fraction";

/// CSV rows (no header) of one series. The label is quoted where CSV needs it (a comma, a
/// quote or a line break in it); the numbers keep their fixed formats.
pub fn csv_rows(series: &str, results: &[CompactionResult]) -> String {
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

/// Records as CSV text without a header, `\n`-terminated, fields quoted where CSV needs it
/// (shared by the 2D and 3D sweeps).
pub(crate) fn csv_records(records: impl Iterator<Item = Vec<String>>) -> String {
    let mut out = csv::WriterBuilder::new()
        .has_headers(false)
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::new());
    for r in records {
        out.write_record(&r)
            .expect("writing CSV to memory cannot fail");
    }
    let bytes = out
        .into_inner()
        .expect("flushing CSV to memory cannot fail");
    String::from_utf8(bytes).expect("CSV of UTF-8 fields is UTF-8")
}
