//! Dry run: a protocol executed against the kinematic simulator (or the twin) on a stepped clock, through
//! the safety supervisor, as fast as the CPU allows. It predicts the duration, the peak
//! stresses, the final void ratio and any limit a step would hit — before anything real moves.

use std::future::Future;
use std::pin::pin;
use std::task::{Context, Poll, Waker};

use biax_hardware::description::SimPowder;
use biax_hardware::sim::specimen::SpecimenModel;
use biax_hardware::sim::twin::{
    PreparationReport, TwinPrecompaction, TwinRecipe, prepare_specimen, recipe_at, twin_rig,
};
use biax_hardware::sim::{SimHandle, kinematic_rig};
use biax_hardware::supervisor::SupervisedRig;
use biax_hardware::{Clock, LoadCellId, Rig, Sample, SpecimenMass, ValidRig};
use serde::Serialize;

use crate::executor::{ExecEvent, ExecState, Executor, ExecutorConfig, RigRequest};
use crate::plan::{Plan, RigContext};
use crate::spec::PrecompactionZ;

/// What a dry run predicts.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DryRunReport {
    /// How the run ended.
    pub final_state: ExecState,
    /// Why, if it faulted.
    pub fault: Option<String>,
    /// Predicted duration on the rig (s).
    pub duration_s: f64,
    /// Largest σx, σy, σz seen (Pa).
    pub peak_stress_pa: [f64; 3],
    /// Void ratio at the end.
    pub final_void_ratio: f64,
    /// Void ratio at the start.
    pub initial_void_ratio: f64,
    /// Limits that refused a command or stopped the rig, with the time (s) and the reason.
    pub limit_hits: Vec<(f64, String)>,
    /// Steps started, with their start time (s), label and why they ended.
    pub steps: Vec<StepReport>,
    /// Samples the run would record.
    pub samples_recorded: u64,
    /// Control ticks simulated.
    pub ticks: u64,
}

/// One step of a dry run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StepReport {
    /// Index in the plan.
    pub index: usize,
    /// Label.
    pub label: String,
    /// Start time (s).
    pub start_s: f64,
    /// End time (s).
    pub end_s: f64,
    /// Why it ended.
    pub reason: String,
}

/// Most polls [`ready`] gives a future before it calls it stuck. The simulators' futures are
/// ready at the first poll; a few more allow one that yields, and no number is enough for one
/// that waits on something else: nothing here wakes it, and the stepped clock stands still
/// while it waits.
pub const MAX_READY_POLLS: u32 = 1000;

/// Poll a future that completes without waiting (the simulator's): the dry run needs no
/// runtime. A future still pending after [`MAX_READY_POLLS`] polls is a bug in a simulator
/// and becomes an error saying so, instead of a loop that never ends.
pub fn ready<F, T>(f: F) -> Result<T, biax_hardware::Error>
where
    F: Future<Output = Result<T, biax_hardware::Error>>,
{
    let mut f = pin!(f);
    let mut cx = Context::from_waker(Waker::noop());
    for _ in 0..MAX_READY_POLLS {
        if let Poll::Ready(v) = f.as_mut().poll(&mut cx) {
            return v;
        }
        std::thread::yield_now();
    }
    Err(biax_hardware::Error::new(
        biax_hardware::ErrorKind::Other,
        format!(
            "a simulated rig operation was still pending after {MAX_READY_POLLS} polls: a dry run steps its own clock and cannot wait for one that does not complete at once"
        ),
    ))
}

/// The simulated powder for a specimen: its mass and particle density, and a preconsolidation
/// pressure raised by a precompaction in z.
pub fn sim_powder_for(plan: &Plan, base: &SimPowder) -> SimPowder {
    let sp = &plan.protocol.specimen;
    let mut powder = base.clone();
    powder.mass_kg = sp.mass_kg;
    powder.particle_density_kg_per_m3 = sp.particle_density_kg_per_m3;
    if let PrecompactionZ::Stress { stress_pa, .. } = sp.preparation.precompaction_z {
        powder.preconsolidation_pa = powder.preconsolidation_pa.max(stress_pa);
    }
    powder
}

/// A simulated rig set up for a plan: the kinematic simulator under the supervisor, filled with
/// the plan's specimen, on a stepped clock.
pub fn simulated_rig(
    rig: &ValidRig,
    plan: &Plan,
) -> Result<
    (
        SupervisedRig<biax_hardware::sim::KinematicRig>,
        SimHandle,
        Clock,
    ),
    biax_hardware::Error,
> {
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
        SupervisedRig<biax_hardware::sim::KinematicRig>,
        SimHandle,
        Clock,
        PreparationReport,
    ),
    biax_hardware::Error,
> {
    let clock = Clock::stepped();
    let (mut sim, handle) = twin_rig(rig.clone(), clock.clone())?;
    let recipe = twin_recipe_for(rig, plan, handle.true_positions_m());
    let prepared = prepare_specimen(&rig.description.twin, &recipe)
        .map_err(|e| biax_hardware::Error::new(biax_hardware::ErrorKind::Other, e))?;
    let report = prepared.specimen.report().clone();
    sim.set_specimen(prepared.specimen.specimen_mass());
    handle.install(Box::new(prepared.specimen));
    let supervised = SupervisedRig::new(sim, rig.description.control.supervisor);
    Ok((supervised, handle, clock, report))
}

/// A dry run on the twin: like [`dry_run`], with the DEM slice as the specimen.
pub fn dry_run_twin(
    rig: &ValidRig,
    plan: Plan,
    max_duration_s: f64,
) -> Result<(DryRunReport, PreparationReport), biax_hardware::Error> {
    let (mut sim, _handle, clock, prep) = simulated_twin(rig, &plan)?;
    let report = run_to_end(rig, &mut sim, &clock, plan, max_duration_s)?;
    Ok((report, prep))
}

/// Run the executor against a rig whose clock the caller advances in `advance`, until the run
/// ends or `max_duration_s` of rig time pass. `on_tick` sees every sample and tick output.
pub fn drive<R: Rig>(
    rig: &mut SupervisedRig<R>,
    exec: &mut Executor,
    period_s: f64,
    max_duration_s: f64,
    mut advance: impl FnMut(f64),
    mut on_tick: impl FnMut(&Sample, &crate::executor::TickOutput),
) -> Result<DryRunReport, biax_hardware::Error> {
    let mut report = DryRunReport {
        final_state: ExecState::Idle,
        fault: None,
        duration_s: 0.0,
        peak_stress_pa: [0.0; 3],
        final_void_ratio: f64::NAN,
        initial_void_ratio: f64::NAN,
        limit_hits: Vec::new(),
        steps: Vec::new(),
        samples_recorded: 0,
        ticks: 0,
    };
    exec.start();
    let mut t_start = None;
    loop {
        let sample = ready(rig.sample())?;
        let t0 = *t_start.get_or_insert(sample.time_s);
        for ev in rig.take_events() {
            report.limit_hits.push((ev.time_s - t0, ev.reason.clone()));
            if ev.kind.stops_the_rig() {
                exec.fault(format!("safety supervisor: {}", ev.reason));
            }
        }
        let d = &sample.derived;
        if report.initial_void_ratio.is_nan() {
            report.initial_void_ratio = d.void_ratio.unwrap_or(f64::NAN);
        }
        let out = exec.tick(&sample);
        report.ticks += 1;
        if out.record {
            report.samples_recorded += 1;
        }
        for (k, s) in [d.stress_x_pa, d.stress_y_pa, d.stress_z_pa]
            .into_iter()
            .enumerate()
        {
            report.peak_stress_pa[k] = report.peak_stress_pa[k].max(s);
        }
        report.final_void_ratio = d.void_ratio.unwrap_or(f64::NAN);
        for ev in &out.events {
            match ev {
                ExecEvent::StepStarted {
                    time_s,
                    index,
                    label,
                    ..
                } => report.steps.push(StepReport {
                    index: *index,
                    label: label.clone(),
                    start_s: time_s - t0,
                    end_s: f64::NAN,
                    reason: String::new(),
                }),
                ExecEvent::StepFinished {
                    time_s,
                    index,
                    reason,
                } => {
                    if let Some(s) = report.steps.iter_mut().rev().find(|s| s.index == *index) {
                        s.end_s = time_s - t0;
                        s.reason.clone_from(reason);
                    }
                }
                _ => {}
            }
        }
        on_tick(&sample, &out);
        for request in &out.rig_requests {
            // The simulator was filled with the plan's specimen when it was made, at home,
            // where a `new_specimen` step leaves the plates: filling is done already.
            let answer = match request {
                // Its specimen at home reads no load: taring with it in is taring empty.
                RigRequest::EmptyBox => Ok(()),
                RigRequest::TareLoadCells => ready(rig.tare(&LoadCellId::ALL))
                    .map(|_| ())
                    .map_err(|e| e.message().to_string()),
                RigRequest::FillSpecimen => Ok(()),
            };
            exec.rig_request_done(answer);
        }
        if out.emergency_stop {
            ready(rig.emergency_stop())?;
        }
        if !out.commands.is_empty()
            && let Err(e) = ready(rig.apply(&out.commands))
        {
            // A refused command ends the run: the executor must never believe it moved.
            report
                .limit_hits
                .push((sample.time_s - t0, e.message().to_string()));
            exec.fault(format!("command refused: {}", e.message()));
        }
        report.duration_s = sample.time_s - t0;
        if exec.state().is_final() && out.commands.is_empty() {
            break;
        }
        if sample.time_s - t0 >= max_duration_s {
            exec.abort(format!(
                "dry run stopped after {max_duration_s} s of rig time"
            ));
        }
        advance(period_s);
    }
    report.final_state = exec.state();
    report.fault = exec.fault_reason().map(str::to_string);
    Ok(report)
}

/// Dry-run a validated plan on the kinematic simulator of a rig description.
pub fn dry_run(
    rig: &ValidRig,
    plan: Plan,
    max_duration_s: f64,
) -> Result<DryRunReport, biax_hardware::Error> {
    let (mut sim, _handle, clock) = simulated_rig(rig, &plan)?;
    run_to_end(rig, &mut sim, &clock, plan, max_duration_s)
}

/// Run `plan` on a simulated rig on its stepped clock, as fast as the CPU allows.
fn run_to_end(
    rig: &ValidRig,
    sim: &mut SupervisedRig<biax_hardware::sim::KinematicRig>,
    clock: &Clock,
    plan: Plan,
    max_duration_s: f64,
) -> Result<DryRunReport, biax_hardware::Error> {
    let ctx = RigContext::from_rig(rig);
    let period = 1.0 / ctx.control_rate_hz;
    let mut exec = Executor::new(plan, ctx, ExecutorConfig::default());
    drive(
        sim,
        &mut exec,
        period,
        max_duration_s,
        |dt| clock.advance(dt),
        |_, _| {},
    )
}
