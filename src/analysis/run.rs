//! A stored run (rig or twin) as a [`Curve`]: its loading branch, void ratio from the box
//! volume and the specimen, the radius from the specimen's median diameter.
//!
//! **Loading branch.** A sample belongs to it when (1) it was recorded during a `compact`
//! step (found from the run's `step_started` events and the protocol it ran; holds, unloads,
//! approaches, moves and paths are left out), and (2) its stress exceeds every stress the run
//! reached since its first `compact` step began (the virgin-loading envelope: creep at a stress level, relaxation and
//! reloading after an unload are left out, since they retrace a denser state at a stress
//! already seen). A run without step events (imported, synthetic) keeps rule (2) only.
//! Noise on σ during a stress level held inside a `compact` step (stress steps) still sets a
//! few new maxima — records of the noise, about ln n of n samples — and those few are kept;
//! binning in ln σ averages them into one point.
//! What was left out, and why, is counted in [`Dropped`].
//!
//! **Twin runs** are stored runs like any other. Where the run has a `twin` event (the twin
//! records the specimen it built: `report.mass_kg`, `report.units.radius_m`,
//! `report.units.cohesion_force_n`), those numbers are used for V_s, r and F_C in place of the
//! protocol's nominal specimen.

use biax_rig::types::Sample;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::curve::{Curve, CurvePoint, Dropped};
use super::error::AnalysisError;
use crate::store::{RunEvent, RunId, SampleRange, Store};

/// Which axis's normal stress is the abscissa.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum StressAxis {
    /// σx: the x plates (the paper's compaction axis).
    #[default]
    X,
    /// σy.
    Y,
    /// σz: the bottom plate.
    Z,
}

impl StressAxis {
    /// The API/CLI key.
    pub fn key(self) -> &'static str {
        match self {
            StressAxis::X => "x",
            StressAxis::Y => "y",
            StressAxis::Z => "z",
        }
    }

    fn stress_pa(self, s: &Sample) -> f64 {
        match self {
            StressAxis::X => s.derived.stress_x_pa,
            StressAxis::Y => s.derived.stress_y_pa,
            StressAxis::Z => s.derived.stress_z_pa,
        }
    }
}

impl std::str::FromStr for StressAxis {
    type Err = AnalysisError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "x" => Ok(StressAxis::X),
            "y" => Ok(StressAxis::Y),
            "z" => Ok(StressAxis::Z),
            other => Err(AnalysisError::parameter(
                "axis",
                format!("unknown axis `{other}`: expected x, y or z"),
            )),
        }
    }
}

/// A time interval of a step, and whether it loads.
#[derive(Debug, Clone, Copy)]
struct Span {
    start_s: f64,
    loading: bool,
}

/// The JSON value at a plan path such as `steps[2].repeat.steps[0]` in the protocol.
fn at_path<'a>(protocol: &'a Value, path: &str) -> Option<&'a Value> {
    let mut v = protocol;
    for segment in path.split('.') {
        match segment.split_once('[') {
            Some((name, rest)) => {
                let index: usize = rest.strip_suffix(']')?.parse().ok()?;
                v = v.get(name)?.get(index)?;
            }
            None => v = v.get(segment)?,
        }
    }
    Some(v)
}

fn specimen_number(specimen: &Value, field: &str) -> Option<f64> {
    specimen.get(field).and_then(Value::as_f64)
}

/// A short text for the preparation history: the z precompaction, if any.
fn preparation_summary(specimen: &Value) -> Option<String> {
    let p = specimen.get("preparation")?;
    let pre = p.get("precompaction_z")?;
    Some(match pre.get("kind").and_then(Value::as_str) {
        Some("stress") => format!(
            "precompacted in z by {} Pa",
            pre.get("stress_pa")
                .and_then(Value::as_f64)
                .unwrap_or(f64::NAN)
        ),
        Some("displacement") => format!(
            "precompacted in z by {} m",
            pre.get("displacement_m")
                .and_then(Value::as_f64)
                .unwrap_or(f64::NAN)
        ),
        Some("none") => "not precompacted".to_string(),
        _ => return None,
    })
}

/// When each step (or state change) began and whether samples from then on are loading:
/// those of a `compact` step while running. Events are stored in time order; a pause (or any
/// state but running) interrupts the step in progress, a resume returns to it.
fn loading_spans(events: &[RunEvent], protocol: &Value) -> Vec<Span> {
    let mut spans: Vec<Span> = Vec::new();
    let mut step_loading = false;
    for e in events {
        match e.kind.as_str() {
            "step_started" => {
                let path = e.data.get("path").and_then(Value::as_str).unwrap_or("");
                step_loading =
                    at_path(protocol, path).is_some_and(|step| step.get("compact").is_some());
                spans.push(Span {
                    start_s: e.time_s,
                    loading: step_loading,
                });
            }
            "state" => {
                let running = e.data.get("to").and_then(Value::as_str) == Some("running");
                spans.push(Span {
                    start_s: e.time_s,
                    loading: running && step_loading,
                });
            }
            _ => {}
        }
    }
    spans
}

/// The run's loading branch on `axis` as a curve.
pub fn curve_from_run(store: &Store, run: RunId, axis: StressAxis) -> Result<Curve, AnalysisError> {
    let record = store.get_run(run)?;
    let specimen = &record.start.specimen;
    let events = store.events(run)?;
    // A twin run records the specimen it built in a `twin` event: the mass in its box, and
    // the F_C and r of its units. Those describe what was simulated, so they win over the
    // protocol's nominal specimen.
    let twin = events
        .iter()
        .find(|e| e.kind == "twin")
        .and_then(|e| e.data.get("report"));
    let twin_number = |path: &str| {
        twin.and_then(|r| r.pointer(path))
            .and_then(Value::as_f64)
            .filter(|v| v.is_finite() && *v > 0.0)
    };
    let mass_kg = twin_number("/mass_kg").or_else(|| specimen_number(specimen, "mass_kg"));
    let density = specimen_number(specimen, "particle_density_kg_per_m3");
    // V_s = m/ρ_s. Without both, fall back on the void ratio the rig derived (a twin may
    // store it), else refuse.
    let solid_m3 = match (mass_kg, density) {
        (Some(m), Some(rho)) if m > 0.0 && rho > 0.0 && (m / rho).is_finite() => Some(m / rho),
        (Some(m), Some(rho)) => {
            return Err(AnalysisError::NoVoidRatio {
                run,
                detail: format!(
                    "specimen mass {m} kg and particle density {rho} kg/m³ must be > 0"
                ),
            });
        }
        (None, _) => None,
        (_, None) => None,
    };
    let missing = match (mass_kg, density) {
        (None, None) => "the specimen has neither `mass_kg` nor `particle_density_kg_per_m3`",
        (None, _) => "the specimen has no `mass_kg`",
        _ => "the specimen has no `particle_density_kg_per_m3`",
    };
    let radius_m = twin_number("/units/radius_m").or_else(|| {
        specimen_number(specimen, "median_diameter_m")
            .filter(|d| d.is_finite() && *d > 0.0)
            .map(|d| d / 2.0)
    });

    let spans = loading_spans(&events, &record.start.protocol);
    let use_steps = events.iter().any(|e| e.kind == "step_started");

    let mut dropped = Dropped::default();
    let mut points = Vec::new();
    let mut max_stress = f64::NEG_INFINITY;
    let mut no_void_ratio = 0u64;
    let mut span_index = 0usize;
    let mut current_loading = !use_steps;
    let mut loading_began = false;
    store.for_each_sample(run, SampleRange::ALL, 1, |s| {
        while span_index < spans.len() && spans[span_index].start_s <= s.time_s {
            current_loading = spans[span_index].loading;
            span_index += 1;
        }
        let stress = axis.stress_pa(s);
        if !current_loading {
            dropped.outside_loading_steps += 1;
            // Holds and unloads after loading began count towards the maximum (reloading
            // below it is not virgin loading); what happened before the first compact step
            // (approach, moves, a freshly filled box settling) does not.
            if loading_began {
                max_stress = max_stress.max(stress);
            }
            return Ok::<(), AnalysisError>(());
        }
        loading_began = true;
        if !(stress.is_finite() && stress > 0.0) {
            dropped.non_positive_stress += 1;
            return Ok(());
        }
        if stress <= max_stress {
            dropped.below_previous_maximum += 1;
            return Ok(());
        }
        let void_ratio = match solid_m3 {
            Some(vs) => s.derived.volume_m3 / vs - 1.0,
            None => match s.derived.void_ratio {
                Some(e) => e,
                None => {
                    no_void_ratio += 1;
                    return Ok(());
                }
            },
        };
        if !(void_ratio.is_finite() && void_ratio > -1.0) {
            dropped.non_positive_stress += 1;
            return Ok(());
        }
        max_stress = stress;
        points.push(CurvePoint {
            stress_pa: stress,
            void_ratio,
            weight: 1.0,
        });
        Ok(())
    })?;
    if no_void_ratio > 0 && points.is_empty() {
        return Err(AnalysisError::NoVoidRatio {
            run,
            detail: format!("{missing}, and its samples carry no void ratio"),
        });
    }
    let label = format!("run {run}");
    let curve = Curve {
        label: label.clone(),
        run: Some(run),
        backend: Some(record.start.backend.clone()),
        powder: specimen
            .get("powder")
            .and_then(Value::as_str)
            .map(str::to_string),
        preparation: preparation_summary(specimen),
        radius_m,
        cohesion_force_n: twin_number("/units/cohesion_force_n")
            .or_else(|| specimen_number(specimen, "cohesion_force_n")),
        points,
        dropped,
    };
    curve.check_enough(&format!(
        "{} samples in all: {} outside compact steps, {} not above the previous maximum \
         stress, {} with σ{} ≤ 0",
        record.sample_count,
        dropped.outside_loading_steps,
        dropped.below_previous_maximum,
        dropped.non_positive_stress,
        axis.key()
    ))?;
    Ok(curve)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn plan_paths_resolve_in_the_protocol() {
        let p = json!({"steps": [{"approach": {}}, {"repeat": {"steps": [{"hold": {}}, {"compact": {}}]}}]});
        assert!(at_path(&p, "steps[0]").unwrap().get("approach").is_some());
        assert!(
            at_path(&p, "steps[1].repeat.steps[1]")
                .unwrap()
                .get("compact")
                .is_some()
        );
        assert!(at_path(&p, "steps[7]").is_none());
        assert!(at_path(&p, "steps[x]").is_none());
    }
}
