//! `GET /analysis?runs=1,2,...`: the paper's evaluation of stored runs (rig or twin) as JSON
//! — the same numbers `biax analyze` prints (see [`crate::analysis`]).

use axum::Json;
use axum::extract::{Query, State};
use axum::http::StatusCode;
use serde::Deserialize;
use utoipa::IntoParams;

use super::AppState;
use super::responses::AuthErrors;
use crate::analysis::{
    AnalysisError, AnalysisOptions, AnalysisReport, GFamily, PressureScale, StressAxis,
    analyze_runs,
};
use crate::auth::Viewer;
use crate::http_error::{ApiError, ErrorEnvelope};
use crate::store::RunId;

/// The most runs one request may compare.
pub const MAX_RUNS: usize = 12;

/// Query of `GET /analysis`. Its constraints are the handler's own, so generated requests
/// reach the analysis rather than the parameter checks.
#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct AnalysisQuery {
    /// Comma-separated run ids, at most 12, e.g. `3,4`.
    #[param(
        value_type = String,
        required = true,
        pattern = r"^[1-9][0-9]{0,17}(,[1-9][0-9]{0,17}){0,11}$"
    )]
    pub runs: Option<String>,
    /// The stress axis: x (default), y or z.
    #[param(value_type = Option<StressAxis>)]
    pub axis: Option<String>,
    /// Kernel half-width of the smooth in decades of σ, in (0, 3]; default 0.2.
    #[param(exclusive_minimum = 0, maximum = 3)]
    pub bandwidth_decades: Option<f64>,
    /// g family of the fit: inverse (default, 1/(1+s)), rational ((1+s)^-a), exponential (e^-s).
    #[param(value_type = Option<GFamily>)]
    pub family: Option<String>,
    /// Rescale σ by this σ* (Pa, in [1e-9, 1e12]) in the collapse.
    #[param(minimum = 1e-9, maximum = 1e12)]
    pub characteristic_pressure_pa: Option<f64>,
    /// Rescale σ by σ0 = F_C/r^(d−1) per run (needs the cohesion force).
    pub sigma0: Option<bool>,
    /// Only σ ≥ this (Pa, > 0) enter the collapse score and the fit.
    #[param(exclusive_minimum = 0)]
    pub min_stress_pa: Option<f64>,
    /// d in F_C/(σ r^(d−1)): 2 or 3 (default).
    #[param(minimum = 2, maximum = 3)]
    pub dimension: Option<u8>,
    /// F_C (N, in [1e-15, 1e6]) for runs whose specimen gives none.
    #[param(minimum = 1e-15, maximum = 1e6)]
    pub cohesion_force_n: Option<f64>,
    /// Relative spread below which curves count as collapsed, in (0, 5); default 0.1.
    #[param(exclusive_minimum = 0, exclusive_maximum = 5)]
    pub collapse_threshold: Option<f64>,
}

/// The run ids of `runs=1,2,3`: positive, distinct, at most [`MAX_RUNS`].
fn parse_runs(text: Option<&str>) -> Result<Vec<RunId>, ApiError> {
    let text = text.ok_or_else(|| {
        ApiError::bad_request("`runs` is required: comma-separated run ids, e.g. runs=3,4")
            .field("runs")
    })?;
    let mut runs = Vec::new();
    for part in text.split(',') {
        let part = part.trim();
        let id = part.parse::<i64>().ok().filter(|v| *v > 0).ok_or_else(|| {
            ApiError::bad_request(format!(
                "`{part}` in `runs` is not a run id (a positive integer)"
            ))
            .field("runs")
        })?;
        if runs.contains(&RunId(id)) {
            return Err(
                ApiError::bad_request(format!("run {id} is given twice in `runs`")).field("runs"),
            );
        }
        runs.push(RunId(id));
    }
    if runs.len() > MAX_RUNS {
        return Err(ApiError::bad_request(format!(
            "{} runs given; at most {MAX_RUNS} can be compared at once",
            runs.len()
        ))
        .field("runs"));
    }
    Ok(runs)
}

/// The options a query asks for; a bad one is a 400 naming it.
fn options(q: &AnalysisQuery) -> Result<AnalysisOptions, ApiError> {
    let defaults = AnalysisOptions::default();
    if q.characteristic_pressure_pa.is_some() && q.sigma0 == Some(true) {
        return Err(ApiError::bad_request(
            "give `characteristic_pressure_pa` or `sigma0=true`, not both",
        )
        .field("sigma0"));
    }
    let pressure_scale = match (q.characteristic_pressure_pa, q.sigma0) {
        (Some(stress_pa), _) => PressureScale::Fixed { stress_pa },
        (None, Some(true)) => PressureScale::Sigma0,
        _ => PressureScale::None,
    };
    let options = AnalysisOptions {
        axis: match &q.axis {
            Some(a) => a.parse::<StressAxis>().map_err(from_analysis)?,
            None => defaults.axis,
        },
        bandwidth_decades: q.bandwidth_decades.unwrap_or(defaults.bandwidth_decades),
        family: match &q.family {
            Some(f) => f.parse::<GFamily>().map_err(from_analysis)?,
            None => defaults.family,
        },
        pressure_scale,
        min_stress_pa: q.min_stress_pa,
        dimension: q.dimension.unwrap_or(defaults.dimension),
        cohesion_force_n: q.cohesion_force_n,
        collapse_threshold: q.collapse_threshold.unwrap_or(defaults.collapse_threshold),
        ..defaults
    };
    options.validate().map_err(from_analysis)?;
    Ok(options)
}

/// 400 for a bad parameter (naming it), 404 for an unknown run, 422 for a run that cannot be
/// analysed (no mass or density, too few loading points), 503 for a failing store.
fn from_analysis(e: AnalysisError) -> ApiError {
    let message = e.to_string();
    match e {
        AnalysisError::InvalidParameter { name, .. } => ApiError::bad_request(message).field(name),
        AnalysisError::Store(store) => ApiError::from(store),
        AnalysisError::Figure { .. } => ApiError::internal(message),
        AnalysisError::NoVoidRatio { .. }
        | AnalysisError::MissingRadius { .. }
        | AnalysisError::TooFewPoints { .. }
        | AnalysisError::NonMonotone { .. }
        | AnalysisError::BadPoint { .. }
        | AnalysisError::FitFailed(_) => {
            ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "not_analysable", message).field("runs")
        }
    }
}

/// `GET /analysis`.
#[utoipa::path(
    get,
    path = "/analysis",
    tag = "analysis",
    params(AnalysisQuery),
    responses(
        (
            status = 200,
            description = "The analysis: per run the loading branch (E, porosity against σ), the smoothed E and dE/dσ with standard errors, the rescaled r·(−dE/dσ); the collapse score of the raw and rescaled derivatives; the fit of −dE/dσ = λ/(r σ_l)·g(σ/σ_l) with 95 % intervals; the history offsets",
            body = AnalysisReport,
        ),
        (
            status = 400,
            description = "Bad query: a malformed or missing `runs`, an unknown parameter, an option out of range (the `field` names it)",
            body = ErrorEnvelope,
        ),
        AuthErrors,
        (
            status = 404,
            description = "A run does not exist (the message names it)",
            body = ErrorEnvelope,
        ),
        (
            status = 422,
            description = "A run cannot be analysed: no specimen mass or particle density, too few loading points (the message names the run)",
            body = ErrorEnvelope,
        ),
        (status = 503, description = "Store unavailable", body = ErrorEnvelope),
    ),
    security(("token" = [])),
)]
pub async fn analysis(
    State(state): State<AppState>,
    Viewer(_): Viewer,
    q: Result<Query<AnalysisQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Json<AnalysisReport>, ApiError> {
    let Query(q) = q.map_err(|e| ApiError::bad_request(e.body_text()))?;
    let runs = parse_runs(q.runs.as_deref())?;
    let options = options(&q)?;
    let store = state.store.clone();
    let report = state
        .heavy
        .run(move || analyze_runs(&store, &runs, &options))
        .await?
        .map_err(from_analysis)?;
    Ok(Json(report))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_report_is_described_in_the_openapi_document() {
        let doc = crate::openapi::document();
        let ok = &doc["paths"]["/api/v1/analysis"]["get"]["responses"]["200"]["content"]["application/json"]
            ["schema"]["$ref"];
        assert_eq!(ok, "#/components/schemas/AnalysisReport");
        // The query's constraints are the handler's own, so generated requests reach the
        // analysis rather than the parameter checks.
        let params = doc["paths"]["/api/v1/analysis"]["get"]["parameters"]
            .as_array()
            .unwrap();
        let param =
            |name: &str| params.iter().find(|p| p["name"] == name).unwrap()["schema"].clone();
        let pattern = param("runs")["pattern"].as_str().unwrap().to_string();
        assert!(
            pattern.contains("{0,11}"),
            "at most {MAX_RUNS} ids: {pattern}"
        );
        assert_eq!(param("dimension")["minimum"], 2);
        assert!(
            param("family").to_string().contains("GFamily"),
            "{}",
            param("family")
        );
        let schemas = &doc["components"]["schemas"];
        for name in [
            "AnalysisReport",
            "CurveReport",
            "DerivativePoint",
            "Fit",
            "Estimate",
            "CollapseScore",
            "HistoryOffset",
        ] {
            assert!(
                schemas[name].is_object(),
                "{name} missing from components/schemas"
            );
        }
        // Every field a report serialises is described (and no described one is missing).
        let curves = vec![
            crate::analysis::synthetic::synthetic_curve(
                &crate::analysis::synthetic::Powder::default(),
                1,
                "a",
            )
            .unwrap(),
            crate::analysis::synthetic::synthetic_curve(
                &crate::analysis::synthetic::Powder {
                    radius_m: 2e-6,
                    ..Default::default()
                },
                2,
                "b",
            )
            .unwrap(),
        ];
        let report = crate::analysis::analyze_curves(curves, &AnalysisOptions::default()).unwrap();
        let value = serde_json::to_value(&report).unwrap();
        for (schema, object) in [
            ("AnalysisReport", &value),
            ("CurveReport", &value["curves"][0]),
            ("DerivativePoint", &value["curves"][0]["derivative"][0]),
            ("Fit", &value["fit"]),
            ("CollapseScore", &value["collapse"]),
        ] {
            let described: std::collections::BTreeSet<&str> = schemas[schema]["properties"]
                .as_object()
                .unwrap()
                .keys()
                .map(String::as_str)
                .collect();
            let present: std::collections::BTreeSet<&str> = object
                .as_object()
                .unwrap()
                .keys()
                .map(String::as_str)
                .collect();
            assert_eq!(described, present, "{schema}");
        }
    }
}
