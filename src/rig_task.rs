//! The one task that owns the rig: it samples at the control rate, publishes the latest
//! snapshot, and carries out requests (commands, e-stop, reset, tare) between samples. Nothing
//! else touches the hardware, so there is never a question of who moved a plate.

use std::sync::Arc;
use std::time::Duration;

use biax_hardware::calibration::TareRecord;
use biax_hardware::{Error, LoadCellId, PlateCommand, Rig, Sample};
use serde::Serialize;
use tokio::sync::{mpsc, oneshot, watch};
use tracing::{info, warn};

/// What the rig task publishes after every sample.
#[derive(Debug, Clone, Default, Serialize)]
pub struct RigSnapshot {
    /// The latest sample; `None` until the first one.
    pub sample: Option<Arc<Sample>>,
    /// True while emergency-stopped.
    pub estopped: bool,
    /// The last sampling error, if the latest attempt failed.
    pub last_error: Option<String>,
    /// Samples taken since start.
    pub samples_taken: u64,
}

/// A request to the rig task, answered on its oneshot.
#[derive(Debug)]
pub enum RigRequest {
    /// Check and send plate commands.
    Apply(Vec<PlateCommand>, oneshot::Sender<Result<(), Error>>),
    /// Stop everything now and refuse motion until reset.
    EmergencyStop(oneshot::Sender<Result<(), Error>>),
    /// Clear an emergency stop.
    Reset(oneshot::Sender<Result<(), Error>>),
    /// Tare load cells.
    Tare(Vec<LoadCellId>, oneshot::Sender<Result<Vec<(LoadCellId, TareRecord)>, Error>>),
}

/// Handles to a running rig task.
#[derive(Debug, Clone)]
pub struct RigHandle {
    /// The latest snapshot.
    pub snapshot: watch::Receiver<RigSnapshot>,
    /// Where requests go.
    pub requests: mpsc::Sender<RigRequest>,
}

/// Start the rig task on the current runtime. It ends when `shutdown` fires (after stopping
/// all motion) or when every request sender is gone.
pub fn spawn<R: Rig + 'static>(
    mut rig: R,
    rate_hz: f64,
    mut shutdown: oneshot::Receiver<()>,
) -> (RigHandle, tokio::task::JoinHandle<()>) {
    let (snap_tx, snap_rx) = watch::channel(RigSnapshot::default());
    let (req_tx, mut req_rx) = mpsc::channel::<RigRequest>(64);
    let period = Duration::from_secs_f64(1.0 / rate_hz);
    let task = tokio::spawn(async move {
        let mut tick = tokio::time::interval(period);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut estopped = false;
        let mut taken = 0u64;
        info!(message = "Rig task started.", rate_hz);
        loop {
            tokio::select! {
                biased;
                _ = &mut shutdown => {
                    if let Err(error) = rig.emergency_stop().await {
                        warn!(message = "Stopping the rig at shutdown failed.", %error);
                    }
                    info!(message = "Rig task stopped; motion halted.");
                    break;
                }
                req = req_rx.recv() => {
                    let Some(req) = req else { break };
                    match req {
                        RigRequest::Apply(cmds, reply) => { let _ = reply.send(rig.apply(&cmds).await); }
                        RigRequest::EmergencyStop(reply) => {
                            estopped = true;
                            let r = rig.emergency_stop().await;
                            warn!(message = "Emergency stop.", ok = r.is_ok());
                            let _ = reply.send(r);
                        }
                        RigRequest::Reset(reply) => {
                            let r = rig.reset().await;
                            if r.is_ok() { estopped = false; }
                            let _ = reply.send(r);
                        }
                        RigRequest::Tare(cells, reply) => { let _ = reply.send(rig.tare(&cells).await); }
                    }
                }
                _ = tick.tick() => {
                    match rig.sample().await {
                        Ok(s) => {
                            taken += 1;
                            snap_tx.send_replace(RigSnapshot { sample: Some(Arc::new(s)), estopped, last_error: None, samples_taken: taken });
                        }
                        Err(e) => {
                            warn!(message = "Sampling the rig failed.", error = %e);
                            snap_tx.send_modify(|s| { s.last_error = Some(e.to_string()); s.estopped = estopped; });
                        }
                    }
                }
            }
        }
    });
    (
        RigHandle {
            snapshot: snap_rx,
            requests: req_tx,
        },
        task,
    )
}
