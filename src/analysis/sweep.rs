//! A DEM compaction sweep (`biax dem sweep`'s `sweep.csv`) as curves, one per series, so the
//! simulations' ε against F_C/(σ r^(d−1)) goes through the same analysis as the runs.
//!
//! The file gives, per point, x = F_C/(σ r), the stress σ and the cohesion force F_C (in the
//! simulation's units, 2D) and the porosity; r follows as F_C/(σ x). Each series becomes a
//! [`Curve`] with that radius and cohesion force, σ increasing (x decreasing), E = ε/(1 − ε).

use super::curve::Curve;
use super::error::AnalysisError;

/// One point of a series: (σ, ε, F_C, r).
type SweepPoint = (f64, f64, f64, f64);

/// The columns this reader needs (the sweep writes more).
const NEEDED: [&str; 5] = ["series", "x", "stress", "cohesion_force", "porosity"];

/// Every series of a sweep CSV as a curve (labelled by its series name).
pub fn curves_from_sweep_csv(name: &str, text: &str) -> Result<Vec<Curve>, AnalysisError> {
    let bad = |message: String| AnalysisError::parameter("sweep", format!("{name}: {message}"));
    let mut reader = csv::Reader::from_reader(text.as_bytes());
    let headers = reader
        .headers()
        .map_err(|e| bad(format!("no header row: {e}")))?
        .clone();
    let mut column = [0usize; 5];
    for (k, want) in NEEDED.iter().enumerate() {
        column[k] = headers.iter().position(|h| h == *want).ok_or_else(|| {
            bad(format!(
                "no `{want}` column (a `biax dem sweep` sweep.csv has {})",
                NEEDED.join(", ")
            ))
        })?;
    }
    // (series, [(σ, ε, F_C, r)]) in the order series first appear.
    let mut series: Vec<(String, Vec<SweepPoint>)> = Vec::new();
    for (line, record) in reader.records().enumerate() {
        let row = line + 2;
        let record = record.map_err(|e| bad(format!("row {row}: {e}")))?;
        let field = |k: usize| -> Result<f64, AnalysisError> {
            let text = record.get(column[k]).unwrap_or("");
            text.trim().parse::<f64>().map_err(|_| {
                bad(format!(
                    "row {row}: `{}` = `{text}` is not a number",
                    NEEDED[k]
                ))
            })
        };
        let label = record.get(column[0]).unwrap_or("").to_string();
        let (x, stress, force, porosity) = (field(1)?, field(2)?, field(3)?, field(4)?);
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !(positive(x) && positive(stress) && positive(force)) {
            return Err(bad(format!(
                "row {row}: x, stress and cohesion_force must be finite and > 0"
            )));
        }
        let radius = force / (stress * x);
        match series.iter_mut().find(|(l, _)| *l == label) {
            Some((_, points)) => points.push((stress, porosity, force, radius)),
            None => series.push((label, vec![(stress, porosity, force, radius)])),
        }
    }
    if series.is_empty() {
        return Err(bad("no data rows".into()));
    }
    let mut curves = Vec::with_capacity(series.len());
    for (label, mut points) in series {
        points.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (force, radius) = (points[0].2, points[0].3);
        for p in &points {
            if (p.2 - force).abs() > 1e-9 * force || (p.3 - radius).abs() > 1e-6 * radius {
                return Err(bad(format!(
                    "series `{label}` mixes cohesion forces or radii; give one per series"
                )));
            }
        }
        let stress: Vec<f64> = points.iter().map(|p| p.0).collect();
        let porosity: Vec<f64> = points.iter().map(|p| p.1).collect();
        if let Some(i) = porosity.iter().position(|e| !(*e > 0.0 && *e < 1.0)) {
            return Err(AnalysisError::BadPoint {
                curve: label,
                index: i,
                message: format!("porosity {}: must lie in (0, 1)", porosity[i]),
            });
        }
        let void: Vec<f64> = porosity.iter().map(|e| e / (1.0 - e)).collect();
        let mut curve = Curve::from_points(label, &stress, &void)?;
        curve.radius_m = Some(radius);
        curve.cohesion_force_n = Some(force);
        curve.backend = Some("dem".into());
        curves.push(curve);
    }
    Ok(curves)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sweep(series: &[(&str, f64)], points: usize) -> String {
        let mut s = String::from("series,x,stress,cohesion_force,porosity,void_ratio\n");
        for (name, radius) in series {
            for i in 0..points {
                let stress = 10f64.powf(-2.0 + 3.0 * i as f64 / (points - 1) as f64);
                let x = 1.0 / (stress * radius);
                let eps = 0.2 + 0.05 * x.ln().max(-4.0);
                s.push_str(&format!(
                    "{name},{x:e},{stress:e},1,{eps},{}\n",
                    eps / (1.0 - eps)
                ));
            }
        }
        s
    }

    #[test]
    fn series_become_curves_with_their_radius() {
        let curves = curves_from_sweep_csv("s.csv", &sweep(&[("a", 1.0), ("b", 2.0)], 20)).unwrap();
        assert_eq!(curves.len(), 2);
        assert!((curves[1].radius_m.unwrap() - 2.0).abs() < 1e-9);
        assert_eq!(curves[0].cohesion_force_n, Some(1.0));
        assert!(
            curves[0]
                .points
                .windows(2)
                .all(|w| w[1].stress_pa > w[0].stress_pa)
        );
    }

    #[test]
    fn bad_sweeps_say_what_is_wrong() {
        let err = curves_from_sweep_csv("s.csv", "series,x\n").unwrap_err();
        assert!(err.to_string().contains("no `stress` column"), "{err}");
        let text = sweep(&[("a", 1.0)], 20).replace(",1,0.", ",oops,0.");
        let err = curves_from_sweep_csv("s.csv", &text).unwrap_err();
        assert!(
            err.to_string().contains("row 2") && err.to_string().contains("cohesion_force"),
            "{err}"
        );
        let err = curves_from_sweep_csv("s.csv", &sweep(&[("a", 1.0)], 5)).unwrap_err();
        assert!(err.to_string().contains("5 usable loading points"), "{err}");
    }
}
