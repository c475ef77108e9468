//! A new specimen's rig requests, which a protocol's `new_specimen` step makes: empty the box,
//! tare the load cells with it empty, fill it (the simulators at once; on the real rig the
//! operator, while the run waits for Resume).

use std::sync::Arc;

use biax_protocols::executor::RigRequest;
use biax_rig::supervisor::SupervisedRig;
use biax_rig::{LoadCellId, Rig};
use serde_json::json;

use super::run::ActiveRun;
use super::snapshot::Publisher;
use super::specimen::{SpecimenInBox, announce_specimen, install_specimen};
use crate::store::RunEvent;
use crate::stream::StreamBody;

/// Carry out a step's [`RigRequest`] (a new specimen's tare and fill).
pub(super) async fn rig_request<R: Rig>(
    (request, empty): (RigRequest, Option<&(dyn Fn() + Send + Sync)>),
    rig: &mut SupervisedRig<R>,
    run: &mut ActiveRun,
    (specimen, stream): (&mut Option<SpecimenInBox>, &mut Publisher),
    t: f64,
) -> Result<(), String> {
    match request {
        RigRequest::EmptyBox => {
            let message = match empty {
                Some(empty) => {
                    empty();
                    "the old specimen is out, the box is empty (new specimen)".to_string()
                }
                None => {
                    // The real rig: the operator empties the box; the run waits for Resume.
                    let why = "empty the box (take the old specimen out, clean the plates and membranes), then press Resume: the load cells are tared next";
                    run.exec
                        .pause_for(format!("waiting for the operator: {why}"));
                    format!("waiting for the operator to {why}")
                }
            };
            if specimen.take().is_some() {
                stream.send(StreamBody::Event(
                    "specimen",
                    Arc::new(json!({ "message": message, "specimen": null })),
                ));
            }
            let _ = run.writer.push_event(RunEvent::now(
                t,
                "specimen",
                &message,
                serde_json::Value::Null,
            ));
            Ok(())
        }
        RigRequest::TareLoadCells => {
            let records = rig
                .tare(&LoadCellId::ALL)
                .await
                .map_err(|e| e.message().to_string())?;
            let _ = run.writer.push_event(RunEvent::now(
                t,
                "tare",
                "tared lc1, lc2, lc3 with the box empty (new specimen)",
                super::event_details("the tare records", &records),
            ));
            Ok(())
        }
        RigRequest::FillSpecimen => {
            if let Some(p) = run.fill.take() {
                let mass = p.mass.unwrap_or(run.stated_mass);
                install_specimen(
                    p,
                    (run.id, run.exec.plan()),
                    mass,
                    &run.writer,
                    t,
                    specimen,
                    stream,
                );
                rig.set_specimen(Some(mass));
                return Ok(());
            }
            // The real rig: the operator fills the box; the run waits for Resume.
            let sp = &run.exec.plan().protocol.specimen;
            let why = format!(
                "fill the box with {} ({} kg) as the protocol's preparation says, then press Resume",
                sp.powder, sp.mass_kg
            );
            let mut now = SpecimenInBox::filled(run.id, run.exec.plan(), run.stated_mass);
            now.summary = format!("{} (filled by hand)", now.summary);
            rig.set_specimen(Some(run.stated_mass));
            announce_specimen(now, &run.writer, t, specimen, stream);
            run.exec
                .pause_for(format!("waiting for the operator: {why}"));
            Ok(())
        }
    }
}
