//! `biax analyze RUN_ID... [--sweep sweep.csv]`: the paper's evaluation of stored runs (rig or
//! twin) and DEM sweeps: prints a table and writes the figures (SVG and PNG) like the paper's
//! Fig. 4 and Fig. 5. Reads the data directory read-only, so it works while the daemon runs.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use crate::analysis::figures::write_figures;
use crate::analysis::sweep::curves_from_sweep_csv;
use crate::analysis::{
    AnalysisOptions, AnalysisReport, GFamily, PressureScale, StressAxis, analyze_curves,
    curve_from_run,
};
use crate::store::{RunId, Store};

/// Options of `biax analyze`.
#[derive(Debug, Args)]
pub struct AnalyzeArgs {
    /// The run ids (as in GET /api/v1/runs); curves of one powder are compared for the
    /// history offset against the first given.
    #[arg(required_unless_present = "sweep")]
    pub runs: Vec<i64>,
    /// A DEM sweep (`biax dem sweep`'s sweep.csv): each series is a curve, analysed with the
    /// runs (use --dimension 2 for the 2D simulation). Repeatable.
    #[arg(long)]
    pub sweep: Vec<PathBuf>,
    /// Data directory of the daemon.
    #[arg(long, default_value = "biax-data", env = "BIAX_DATA_DIR")]
    pub data_dir: PathBuf,
    /// Write the figures (fig4-left, fig4-right, fig5-left, fig5-right; .svg and .png) here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also write the whole report as JSON (the API's answer) to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// The axis whose normal stress is the abscissa: x, y or z.
    #[arg(long, default_value = "x")]
    pub axis: String,
    /// Kernel half-width of the smooth, in decades of stress (0.05–0.5 typical; wider is
    /// smoother and more biased).
    #[arg(long, default_value_t = crate::analysis::smooth::DEFAULT_BANDWIDTH_DECADES)]
    pub bandwidth_decades: f64,
    /// The g family of the fit: inverse (1/(1+s)), rational ((1+s)^-a) or exponential (e^-s).
    #[arg(long, default_value = "inverse")]
    pub family: String,
    /// Rescale σ by this characteristic pressure σ* (Pa) in the collapse.
    #[arg(long, conflicts_with = "sigma0")]
    pub characteristic_pressure_pa: Option<f64>,
    /// Rescale σ by σ0 = F_C/r^(d−1) per curve (needs the cohesion force).
    #[arg(long)]
    pub sigma0: bool,
    /// Only stresses at or above this (Pa) enter the collapse score and the fit.
    #[arg(long)]
    pub min_stress_pa: Option<f64>,
    /// Space dimension d of F_C/(σ r^(d−1)): 3 (rig), 2 (2D twin).
    #[arg(long, default_value_t = 3)]
    pub dimension: u8,
    /// Cohesion force F_C (N) for runs whose specimen does not give `cohesion_force_n`.
    #[arg(long)]
    pub cohesion_force_n: Option<f64>,
}

impl AnalyzeArgs {
    /// The analysis options these arguments ask for.
    pub fn options(&self) -> anyhow::Result<AnalysisOptions> {
        let pressure_scale = match (self.characteristic_pressure_pa, self.sigma0) {
            (Some(stress_pa), _) => PressureScale::Fixed { stress_pa },
            (None, true) => PressureScale::Sigma0,
            (None, false) => PressureScale::None,
        };
        let options = AnalysisOptions {
            axis: self.axis.parse::<StressAxis>()?,
            bandwidth_decades: self.bandwidth_decades,
            family: self.family.parse::<GFamily>()?,
            pressure_scale,
            min_stress_pa: self.min_stress_pa,
            dimension: self.dimension,
            cohesion_force_n: self.cohesion_force_n,
            ..AnalysisOptions::default()
        };
        options.validate()?;
        Ok(options)
    }
}

/// Run `biax analyze`.
pub fn run(args: AnalyzeArgs) -> anyhow::Result<()> {
    let options = args.options()?;
    let mut curves = Vec::new();
    if !args.runs.is_empty() {
        let store = Store::open_read_only(&args.data_dir)
            .with_context(|| format!("opening the run store in {}", args.data_dir.display()))?;
        for &run in &args.runs {
            curves.push(curve_from_run(&store, RunId(run), options.axis)?);
        }
    }
    for path in &args.sweep {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading the sweep {}", path.display()))?;
        curves.extend(curves_from_sweep_csv(&path.display().to_string(), &text)?);
    }
    let report = analyze_curves(curves, &options)?;
    print!("{}", table(&report));
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&report)?;
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    if let Some(dir) = &args.out {
        let written = write_figures(&report, dir)?;
        for path in written {
            println!("wrote {}", path.display());
        }
    }
    Ok(())
}

fn opt(v: Option<f64>, unit: &str) -> String {
    v.map_or("—".to_string(), |v| format!("{v:.4e}{unit}"))
}

/// The report as text: one line per curve, then the collapse, the fit and the offsets.
pub fn table(report: &AnalysisReport) -> String {
    let mut out = String::new();
    let axis = report.options.axis.key();
    let _ = writeln!(
        out,
        "{:<10} {:<9} {:>11} {:>8} {:>23} {:>8} {:>9} {:>15} preparation",
        "curve",
        "backend",
        "r (m)",
        "samples",
        format!("σ{axis} range (Pa)"),
        "E(σmax)",
        "noise E",
        "r·(−dE/dσ)@max"
    );
    for c in &report.curves {
        let rescaled_at_max = c
            .derivative
            .last()
            .map(|p| -p.de_dsigma_per_pa * c.radius_m.unwrap_or(f64::NAN));
        let _ = writeln!(
            out,
            "{:<10} {:<9} {:>11} {:>8} {:>11.4e}–{:<11.4e} {:>8.4} {:>9.2e} {:>15} {}",
            c.label,
            c.backend.as_deref().unwrap_or("—"),
            opt(c.radius_m, ""),
            c.samples,
            c.stress_range_pa.0,
            c.stress_range_pa.1,
            c.final_void_ratio,
            c.noise_sd,
            opt(rescaled_at_max, ""),
            c.preparation.as_deref().unwrap_or("—"),
        );
        let d = &c.dropped;
        if d.outside_loading_steps + d.below_previous_maximum + d.non_positive_stress > 0 {
            let _ = writeln!(
                out,
                "{:<10} left out: {} outside compact steps, {} not above the previous maximum, {} with σ ≤ 0",
                "", d.outside_loading_steps, d.below_previous_maximum, d.non_positive_stress
            );
        }
    }
    let _ = writeln!(out);
    let score_line = |name: &str, s: &crate::analysis::CollapseScore| {
        format!(
            "{name}: score {:.4} (threshold {:.2}, noise floor {:.4}) → {} over {:.3e}–{:.3e} Pa\n",
            s.score,
            s.threshold,
            s.noise_floor,
            s.verdict.words(),
            s.range.0,
            s.range.1
        )
    };
    if let Some(s) = &report.raw_collapse {
        out.push_str(&score_line("collapse of −dE/dσ (raw)", s));
    }
    match (&report.collapse, &report.collapse_note) {
        (Some(s), _) => out.push_str(&score_line("collapse after rescaling", s)),
        (None, Some(note)) => {
            let _ = writeln!(out, "collapse after rescaling: none ({note})");
        }
        (None, None) => {}
    }
    match (&report.fit, &report.fit_note) {
        (Some(f), _) => {
            let _ = writeln!(
                out,
                "fit −dE/dσ = λ/(r σ_l)·g(σ/σ_l), g {} over {:.3e}–{:.3e} Pa ({} points, residual sd of E {:.2e}{}):",
                f.family.key(),
                f.stress_range_pa.0,
                f.stress_range_pa.1,
                f.points,
                f.residual_sd,
                if f.converged { "" } else { ", NOT converged" }
            );
            let _ = writeln!(
                out,
                "  λ   = {:.4e} m   (95 % CI {:.4e} – {:.4e})",
                f.lambda_m.value, f.lambda_m.ci_low, f.lambda_m.ci_high
            );
            let _ = writeln!(
                out,
                "  σ_l = {:.4e} Pa  (95 % CI {:.4e} – {:.4e})",
                f.sigma_l_pa.value, f.sigma_l_pa.ci_low, f.sigma_l_pa.ci_high
            );
            if let Some(a) = f.exponent {
                let _ = writeln!(
                    out,
                    "  a   = {:.4}      (95 % CI {:.4} – {:.4})",
                    a.value, a.ci_low, a.ci_high
                );
            }
        }
        (None, Some(note)) => {
            let _ = writeln!(out, "fit: none ({note})");
        }
        (None, None) => {}
    }
    for h in &report.history {
        let _ = writeln!(
            out,
            "history offset {} − {}: ΔE = {:+.4} ± {:.4} at high pressure, constant above {}",
            h.curve,
            h.reference,
            h.offset,
            h.offset_se,
            h.constant_above_pa
                .map_or("— (not within the range)".to_string(), |s| format!(
                    "{s:.3e} Pa"
                )),
        );
    }
    out
}
