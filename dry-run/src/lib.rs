//! biax-dry-run: a protocol run on a simulated rig (the kinematic simulator or the DEM twin)
//! on a stepped clock, through the safety supervisor, as fast as the CPU allows. The executor
//! loop itself ([`drive`]) is `biax-protocols`'; this crate sets up the simulators it runs on,
//! so the protocols need not depend on any backend.

pub use biax_protocols::dry_run::{DryRunReport, StepReport, drive, ready, sim_powder_for};

use biax_protocols::executor::{Executor, ExecutorConfig, TickOutput};
use biax_protocols::plan::{Plan, RigContext};
use biax_protocols::spec::PrecompactionZ;
use biax_rig::supervisor::SupervisedRig;
use biax_rig::{Clock, Rig, Sample, SpecimenMass, ValidRig};
use biax_sim::specimen::SpecimenModel;
use biax_sim::{KinematicRig, SimHandle, kinematic_rig};
use biax_twin::{
    PreparationReport, TwinConfig, TwinPrecompaction, TwinRecipe, prepare_specimen, recipe_at,
    twin_rig,
};

/// A simulated rig set up for a plan: the kinematic simulator under the supervisor, filled with
/// the plan's specimen, on a stepped clock.
pub fn simulated_rig(
    rig: &ValidRig,
    plan: &Plan,
) -> Result<(SupervisedRig<KinematicRig>, SimHandle, Clock), biax_rig::Error> {
    let clock = Clock::stepped();
    let (mut sim, handle) = kinematic_rig(rig.clone(), clock.clone())?;
    handle.refill(sim_powder_for(plan, &rig.description.sim.powder));
    sim.set_specimen(Some(SpecimenMass {
        mass_kg: plan.protocol.specimen.mass_kg,
        particle_density_kg_per_m3: plan.protocol.specimen.particle_density_kg_per_m3,
    }));
    let supervised = SupervisedRig::new(sim, rig.description.control.supervisor);
    Ok((supervised, handle, clock))
}

/// The twin recipe for a plan's specimen, filled into a box at `positions_m`.
pub fn twin_recipe_for(rig: &ValidRig, plan: &Plan, positions_m: [f64; 4]) -> TwinRecipe {
    let sp = &plan.protocol.specimen;
    let precompaction = match sp.preparation.precompaction_z {
        PrecompactionZ::None => TwinPrecompaction::None,
        PrecompactionZ::Stress { stress_pa, .. } => TwinPrecompaction::Stress { stress_pa },
        PrecompactionZ::Displacement { displacement_m } => {
            TwinPrecompaction::Displacement { displacement_m }
        }
    };
    recipe_at(
        rig,
        positions_m,
        sp.median_diameter_m,
        sp.particle_density_kg_per_m3,
        Some(sp.mass_kg),
        precompaction,
    )
}

/// The twin set up for a plan on a stepped clock: the DEM slice prepared from its specimen
/// (inline, so the run does not depend on thread timing), under the supervisor.
pub fn simulated_twin(
    rig: &ValidRig,
    plan: &Plan,
) -> Result<
    (
        SupervisedRig<KinematicRig>,
        SimHandle,
        Clock,
        PreparationReport,
    ),
    biax_rig::Error,
> {
    let clock = Clock::stepped();
    let (mut sim, handle) = twin_rig(rig.clone(), clock.clone())?;
    let recipe = twin_recipe_for(rig, plan, handle.true_positions_m());
    let config = TwinConfig::of(rig)
        .map_err(|e| biax_rig::Error::new(biax_rig::ErrorKind::Other, e.to_string()))?;
    let prepared = prepare_specimen(&config, &recipe)
        .map_err(|e| biax_rig::Error::new(biax_rig::ErrorKind::Other, e))?;
    let report = prepared.specimen.report().clone();
    sim.set_specimen(prepared.specimen.specimen_mass());
    handle.install(Box::new(prepared.specimen));
    let supervised = SupervisedRig::new(sim, rig.description.control.supervisor);
    Ok((supervised, handle, clock, report))
}

/// A dry run on the twin: like [`dry_run`], with the DEM specimen (slice or cell).
pub fn dry_run_twin(
    rig: &ValidRig,
    plan: Plan,
    max_duration_s: f64,
) -> Result<(DryRunReport, PreparationReport), biax_rig::Error> {
    dry_run_twin_watched(rig, plan, max_duration_s, |_| {}, |_, _| {})
}

/// [`dry_run_twin`], telling `prepared` what the preparation made before the run starts and
/// `on_tick` every sample (a twin run takes minutes: the command line shows its progress).
pub fn dry_run_twin_watched(
    rig: &ValidRig,
    plan: Plan,
    max_duration_s: f64,
    prepared: impl FnOnce(&PreparationReport),
    on_tick: impl FnMut(&Sample, &TickOutput),
) -> Result<(DryRunReport, PreparationReport), biax_rig::Error> {
    let (mut sim, _handle, clock, prep) = simulated_twin(rig, &plan)?;
    prepared(&prep);
    let report = run_to_end(rig, &mut sim, &clock, plan, max_duration_s, on_tick)?;
    Ok((report, prep))
}

/// Dry-run a validated plan on the kinematic simulator of a rig description.
pub fn dry_run(
    rig: &ValidRig,
    plan: Plan,
    max_duration_s: f64,
) -> Result<DryRunReport, biax_rig::Error> {
    let (mut sim, _handle, clock) = simulated_rig(rig, &plan)?;
    run_to_end(rig, &mut sim, &clock, plan, max_duration_s, |_, _| {})
}

/// Run `plan` on a simulated rig on its stepped clock, as fast as the CPU allows.
fn run_to_end(
    rig: &ValidRig,
    sim: &mut SupervisedRig<KinematicRig>,
    clock: &Clock,
    plan: Plan,
    max_duration_s: f64,
    on_tick: impl FnMut(&Sample, &TickOutput),
) -> Result<DryRunReport, biax_rig::Error> {
    let ctx = RigContext::from_rig(rig);
    let period = 1.0 / ctx.control_rate_hz;
    let mut exec = Executor::new(plan, ctx, ExecutorConfig::default());
    drive(
        sim,
        &mut exec,
        period,
        max_duration_s,
        |dt| clock.advance(dt),
        on_tick,
    )
}
