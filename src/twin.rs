//! The daemon's side of the twin: a run's specimen history becomes a twin recipe, the slice is
//! prepared off the control loop, its initial DEM state is saved next to the store (so a twin
//! run can be reproduced from its record), and the preparation is written to the run's events.

use std::path::PathBuf;
use std::sync::Arc;

use biax_dry_run::twin_recipe_for;
use biax_rig::SpecimenMass;
use biax_rig::ValidRig;
use biax_sim::SimHandle;
use biax_twin::{TwinConfig, prepare_specimen};
use serde_json::json;

use crate::control::{PreparedRun, RunPrepare};

/// Where the initial slice of run `id` is saved.
pub fn slice_path(data_dir: &std::path::Path, id: i64) -> PathBuf {
    data_dir
        .join("twin")
        .join(format!("run-{id}-initial-slice.json"))
}

/// The run preparation of the twin backend.
pub fn run_prepare(rig: &ValidRig, handle: SimHandle, data_dir: PathBuf) -> RunPrepare {
    let rig = rig.clone();
    Arc::new(move |id, plan| {
        let config = TwinConfig::of(&rig).map_err(|e| e.to_string())?;
        // A run with a `new_specimen` step fills the box at its filling size, after the plates
        // went home; any other run fills it where the plates are now.
        let fills_itself = plan.fills_the_box();
        let positions_m = if fills_itself {
            rig.home_positions_m()
        } else {
            handle.true_positions_m()
        };
        let recipe = twin_recipe_for(&rig, plan, positions_m);
        let prepared = prepare_specimen(&config, &recipe)?;
        let path = slice_path(&data_dir, id.0);
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| format!("creating {}: {e}", dir.display()))?;
        }
        let record = json!({
            "recipe": recipe,
            "twin": config,
            "report": prepared.specimen.report(),
            "world": serde_json::from_str::<serde_json::Value>(&prepared.initial_world_json)
                .map_err(|e| format!("twin slice JSON: {e}"))?,
        });
        std::fs::write(&path, record.to_string())
            .map_err(|e| format!("saving the twin's slice to {}: {e}", path.display()))?;
        let report = prepared.specimen.report().clone();
        let mut events = vec![(
            "twin".to_string(),
            format!(
                "twin specimen: {}, {}; solid fraction {:.3} (void ratio {:.3}), {:.4} kg in the box; σ0 = {:.4e} Pa (F_C = {:.3e} N, r = {:.3e} m); saved to {}",
                report.specimen_text(),
                report.configuration,
                report.solid_fraction,
                report.void_ratio,
                report.mass_kg,
                report.units.sigma0_pa,
                report.units.cohesion_force_n,
                report.units.radius_m,
                path.display()
            ),
            json!({ "report": report, "slice_file": path.display().to_string() }),
        )];
        for w in &report.warnings {
            events.push((
                "twin_warning".to_string(),
                w.clone(),
                serde_json::Value::Null,
            ));
        }
        let mass = SpecimenMass {
            mass_kg: report.mass_kg,
            particle_density_kg_per_m3: recipe.particle_density_kg_per_m3,
        };
        let h = handle.clone();
        // The daemon runs the twin on its own clock (rig time = simulated time, see
        // `control::LoopSettings::rig_clock`): the specimen is updated inside the control
        // loop's sample, so its loads never lag the plates; a slow update slows rig time.
        let specimen = prepared.specimen;
        Ok(PreparedRun {
            install: Box::new(move || h.install(Box::new(specimen))),
            mass: Some(mass),
            events,
        })
    })
}
