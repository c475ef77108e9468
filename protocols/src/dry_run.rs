//! Dry run: a protocol executed against a rig on a stepped clock, through the safety
//! supervisor, as fast as the CPU allows. It predicts the duration, the peak stresses, the
//! final void ratio and any limit a step would hit — before anything real moves. [`drive`]
//! works with any [`Rig`]; the simulated rigs it is run on (the kinematic simulator, the twin)
//! are set up by the `biax-dry-run` crate, so this crate depends on the rig model alone.

use std::future::Future;
use std::pin::pin;
use std::task::{Context, Poll, Waker};

use biax_rig::description::SimPowder;
use biax_rig::supervisor::SupervisedRig;
use biax_rig::{LoadCellId, Rig, Sample};
use serde::Serialize;

use crate::executor::{ExecEvent, ExecState, Executor, RigRequest};
use crate::plan::Plan;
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
pub fn ready<F, T>(f: F) -> Result<T, biax_rig::Error>
where
    F: Future<Output = Result<T, biax_rig::Error>>,
{
    let mut f = pin!(f);
    let mut cx = Context::from_waker(Waker::noop());
    for _ in 0..MAX_READY_POLLS {
        if let Poll::Ready(v) = f.as_mut().poll(&mut cx) {
            return v;
        }
        std::thread::yield_now();
    }
    Err(biax_rig::Error::new(
        biax_rig::ErrorKind::Other,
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

/// Run the executor against a rig whose clock the caller advances in `advance`, until the run
/// ends or `max_duration_s` of rig time pass. `on_tick` sees every sample and tick output.
pub fn drive<R: Rig>(
    rig: &mut SupervisedRig<R>,
    exec: &mut Executor,
    period_s: f64,
    max_duration_s: f64,
    mut advance: impl FnMut(f64),
    mut on_tick: impl FnMut(&Sample, &crate::executor::TickOutput),
) -> Result<DryRunReport, biax_rig::Error> {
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
