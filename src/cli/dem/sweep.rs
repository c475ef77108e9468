//! `biax dem sweep`: the compaction experiment over x for each configuration, its table, CSV
//! and figure (with the caption a reader needs: which porosity, the parameters).

use anyhow::{Context, bail};
use biax_dem::VelocityNorm;
use biax_dem::experiment::{self, CSV_HEADER, CompactionParams, SweepMode, csv_rows, log_spaced};
use biax_dem::generators::{BallisticDeposition, Configuration, Fractal, Precompaction};

use super::points::{self, Plan};
use super::{ModeArg, SweepArgs, bulk_solid_fraction, read_config, write_config, write_png};
use crate::analysis::figures::{SweepCaption, SweepCurve, SweepPoint, scientific, sweep_svg};

pub(super) fn sweep(a: SweepArgs) -> anyhow::Result<()> {
    // Each configuration with the vertical period of its structure, where it has one.
    let mut configs: Vec<(String, Configuration, Option<f64>)> = Vec::new();
    for path in &a.config {
        configs.push((label_of(path), read_config(path)?, None));
    }
    std::fs::create_dir_all(&a.out_dir)
        .with_context(|| format!("creating {}", a.out_dir.display()))?;
    let params = a.compaction.params();
    if a.standard {
        let dep = |rc: f64| BallisticDeposition {
            count: a.count,
            width: a.width.unwrap_or(60.0),
            radius: 1.0,
            capture_radius: rc,
            seed: a.seed,
        };
        for rc in [2.0, 2.5, 3.0, 4.0] {
            configs.push((format!("r_capt = {rc}"), dep(rc).generate()?, None));
        }
        println!("precompacting the r_capt = 2.5 deposit to 75 % of its width ...");
        let p = Precompaction {
            contact_law: params.contact_law,
            ..Default::default()
        };
        let (pre, rep) = p.run(&dep(2.5).generate()?)?;
        println!(
            "  {} + {} steps (static: {})",
            rep.squeeze_steps, rep.relax_steps, rep.reached_static
        );
        configs.push(("r_capt = 2.5, precompacted 75 %".into(), pre, None));
        let f = Fractal {
            hierarchies: a.hierarchies.unwrap_or(4),
            grains_per_row: 1,
            rows: a.fractal_rows,
            ..Default::default()
        };
        let period = Some(f.row_spacing());
        configs.push((
            format!("fractal H = {}", a.hierarchies.unwrap_or(4)),
            f.generate()?,
            period,
        ));
    }
    if configs.is_empty() {
        bail!("nothing to sweep: give --config FILE (repeatable) or --standard");
    }
    let xs = log_spaced(a.x_min, a.x_max, a.per_decade)?;
    let modes = sweep_modes(a.mode);
    let mut table = table_header("discs");
    for (k, (label, c, period)) in configs.iter().enumerate() {
        let bulk = bulk_solid_fraction(c, *period);
        table.push_str(&table_row(label, c.len(), c.box_solid_fraction(), bulk));
        write_config(&a.out_dir.join(format!("config_{k}.json")), c)?;
    }
    std::fs::write(a.out_dir.join("initial_solid_fractions.md"), &table)?;
    print!("{table}");
    let caption = sweep_caption(&a, &params, &configs);
    let mut files = SweepFiles::new(&a.out_dir, CSV_HEADER, caption);
    let series = points::series(&configs, Configuration::to_json)?;
    let plan = Plan {
        out_dir: &a.out_dir,
        resume: a.resume,
        dim: 2,
        xs: &xs,
        modes: &modes,
        params_json: serde_json::to_string(&params)?,
    };
    let run = |c: &Configuration, xs: &[f64], mode, progress: &(dyn Fn(&_) + Sync)| {
        experiment::sweep(c, xs, mode, &params, progress)
    };
    for curve in points::run(&plan, &series, &run)? {
        let rows = csv_rows(&curve.name, &curve.results);
        let as_built = configs[curve.series].1.box_solid_fraction();
        files.add(&curve.name, &rows, curve.points(), as_built)?;
    }
    files.finish();
    Ok(())
}

/// The sweep figure's title and notes: the parameters a reader needs and which porosity.
fn sweep_caption(
    a: &SweepArgs,
    params: &CompactionParams,
    configs: &[(String, Configuration, Option<f64>)],
) -> SweepCaption {
    let law = &params.contact_law;
    let s = &params.solver;
    let counts: Vec<String> = configs
        .iter()
        .map(|(_, c, _)| c.len().to_string())
        .collect();
    let c2 = velocity_criterion(s);
    let mode = mode_text(a.mode);
    SweepCaption {
        title: "Porosity after uniaxial compaction (2D contact dynamics)".into(),
        x_label: "Fc/(σ r)".into(),
        notes: vec![
            "ε: box porosity, 1 − Σπr²/(L H), H from the floor to the piston (rough top included)"
                .into(),
            format!(
                "discs per configuration: {}; μ = {}, μ_r = {}, d_c = {} r, F_C = {}; {mode}",
                counts.join(", "),
                law.friction,
                law.rolling_friction,
                law.cohesion_range,
                law.cohesion_force
            ),
            format!(
                "Δt = {} √(m r / max(F_C, σ r)), it_max = {}, C1: ΔP/P < {}, C2: {}; piston mass {} m/r per width",
                params.time_step_factor,
                s.max_iterations,
                scientific(s.convergence.impulse_tolerance, 1),
                c2,
                params.piston_mass_per_width
            ),
        ],
    }
}

/// The caption's words for the velocity criterion C2 of `s`.
pub(super) fn velocity_criterion(s: &biax_dem::SolverParams) -> String {
    match s.convergence.velocity_norm {
        VelocityNorm::Off => "off".to_string(),
        VelocityNorm::Quad => format!("Quad < {}", scientific(s.convergence.velocity_tolerance, 1)),
        VelocityNorm::Maxm => format!("Maxm < {}", scientific(s.convergence.velocity_tolerance, 1)),
    }
}

/// The caption's words for the sweep mode.
pub(super) fn mode_text(mode: ModeArg) -> &'static str {
    match mode {
        ModeArg::Independent => "independent runs from the as-built packing",
        ModeArg::Ramp => "one ramp of σ, each stage to static",
        ModeArg::Both => "independent runs and a ramp of σ",
    }
}

/// The sweep modes of `--mode`.
pub(super) fn sweep_modes(mode: ModeArg) -> Vec<SweepMode> {
    match mode {
        ModeArg::Independent => vec![SweepMode::Independent],
        ModeArg::Ramp => vec![SweepMode::Ramp],
        ModeArg::Both => vec![SweepMode::Independent, SweepMode::Ramp],
    }
}

/// A configuration file's series label: its stem.
pub(super) fn label_of(path: &std::path::Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Header of the table of as-built solid fractions; `grains` is "discs" or "spheres".
pub(super) fn table_header(grains: &str) -> String {
    format!(
        "| configuration | {grains} | box solid fraction | bulk solid fraction |\n|---|---|---|---|\n"
    )
}

/// One row of that table: the bulk value, or why there is none.
pub(super) fn table_row(
    label: &str,
    count: usize,
    box_solid_fraction: f64,
    bulk: anyhow::Result<(f64, (f64, f64))>,
) -> String {
    let bulk = bulk
        .map(|(p, _)| format!("{p:.4}"))
        .unwrap_or_else(|e| format!("— ({e})"));
    format!("| {label} | {count} | {box_solid_fraction:.4} | {bulk} |\n")
}

/// What a sweep writes as it goes: the CSV and the SVG rewritten after each series (a long
/// sweep stopped part-way keeps every finished series), the PNG at the end.
pub(super) struct SweepFiles {
    dir: std::path::PathBuf,
    csv: String,
    series: Vec<SweepCurve>,
    caption: SweepCaption,
}

impl SweepFiles {
    pub(super) fn new(dir: &std::path::Path, header: &str, caption: SweepCaption) -> Self {
        Self {
            dir: dir.to_path_buf(),
            csv: format!("{header}\n"),
            series: Vec::new(),
            caption,
        }
    }

    /// Add one series: its CSV rows and its points (x, ε, static), drawn with the
    /// configuration's as-built porosity.
    pub(super) fn add(
        &mut self,
        label: &str,
        rows: &str,
        points: impl Iterator<Item = (f64, f64, bool)>,
        as_built_solid_fraction: f64,
    ) -> anyhow::Result<()> {
        self.csv.push_str(rows);
        std::fs::write(self.dir.join("sweep.csv"), &self.csv)?;
        self.series.push(SweepCurve {
            label: label.to_string(),
            points: points
                .map(|(x, porosity, reached_static)| SweepPoint {
                    x,
                    porosity,
                    reached_static,
                })
                .collect(),
            as_built: Some(1.0 - as_built_solid_fraction),
        });
        std::fs::write(
            self.dir.join("sweep.svg"),
            sweep_svg(&self.series, &self.caption)?,
        )?;
        Ok(())
    }

    /// Say what was written, and rasterise the figure.
    pub(super) fn finish(&self) {
        println!(
            "wrote {} and {}",
            self.dir.join("sweep.csv").display(),
            self.dir.join("sweep.svg").display()
        );
        // The PNG needs a system font; without one the SVG and CSV stand, with a note.
        match write_png(&self.dir.join("sweep.svg"), None) {
            Ok(p) => println!("wrote {}", p.display()),
            Err(e) => eprintln!("biax dem sweep: no PNG: {e:#}"),
        }
    }
}
