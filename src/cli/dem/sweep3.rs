//! `biax dem sweep --dim 3`: the compaction experiment over x₃ = F_C/(σ r²) for sphere
//! configurations, with the same outputs as the 2D sweep (table of as-built solid fractions,
//! CSV, SVG and PNG figure with its caption).

use anyhow::{Context, bail};
use biax_dem::experiment::log_spaced;
use biax_dem::generators::Sides;
use biax_dem::sphere::experiment::{self, CSV_HEADER, SphereCompactionParams, csv_rows};
use biax_dem::sphere::generators::{
    SphereConfiguration, SphereDeposition, SphereFractal, SpherePrecompaction,
};

use super::SweepArgs;
use super::points::{self, Plan};
use super::sweep::{
    SweepFiles, label_of, mode_text, sweep_modes, table_header, table_row, velocity_criterion,
};
use super::three::{
    DEFAULT_HIERARCHIES_3D, DEFAULT_WIDTH_3D, bulk_solid_fraction, read_config, write_config,
};
use crate::analysis::figures::{SweepCaption, scientific};

/// A configuration of the sweep: its label, geometry and vertical period (the fractal's).
type Labelled = (String, SphereConfiguration, Option<f64>);

fn standard_set(a: &SweepArgs, params: &SphereCompactionParams) -> anyhow::Result<Vec<Labelled>> {
    let width = a.width.unwrap_or(DEFAULT_WIDTH_3D);
    let dep = |rc: f64| SphereDeposition {
        count: a.count,
        lx: width,
        ly: width,
        radius: 1.0,
        capture_radius: rc,
        seed: a.seed,
    };
    let mut configs = Vec::new();
    for rc in [2.0, 2.5, 3.0, 4.0] {
        configs.push((format!("r_capt = {rc}"), dep(rc).generate()?, None));
    }
    println!(
        "precompacting the r_capt = 2.5 deposit to 75 % of its extents in x and y (periodic after) ..."
    );
    // Periodic after the squeeze: four walls around a box of 7.5 r leave a wall layer that
    // kept the 500-sphere P at ε 0.513 at x₃ = 0.1 where the same packing with periodic sides
    // reaches 0.453 (the plain deposits: 0.42–0.44).
    let p = SpherePrecompaction {
        law: params.law,
        sides_after: Sides::Periodic,
        ..Default::default()
    };
    let (pre, rep) = p.run(&dep(2.5).generate()?)?;
    println!(
        "  {} + {} steps (static: {})",
        rep.squeeze_steps, rep.relax_steps, rep.reached_static
    );
    configs.push((
        "r_capt = 2.5, precompacted 75 % in x and y, periodic".into(),
        pre,
        None,
    ));
    let f = SphereFractal {
        hierarchies: a.hierarchies.unwrap_or(DEFAULT_HIERARCHIES_3D),
        grains_per_side: 1,
        layers: a.fractal_rows,
        ..Default::default()
    };
    configs.push((
        format!("3D-cross fractal H = {}", f.hierarchies),
        f.generate()?,
        Some(f.lattice_spacing()),
    ));
    Ok(configs)
}

pub(super) fn sweep(a: SweepArgs) -> anyhow::Result<()> {
    let mut configs: Vec<Labelled> = Vec::new();
    for path in &a.config {
        configs.push((label_of(path), read_config(path)?, None));
    }
    std::fs::create_dir_all(&a.out_dir)
        .with_context(|| format!("creating {}", a.out_dir.display()))?;
    let params = a.compaction.sphere_params();
    if a.standard {
        configs.extend(standard_set(&a, &params)?);
    }
    if configs.is_empty() {
        bail!("nothing to sweep: give --config FILE (repeatable) or --standard");
    }
    let xs = log_spaced(a.x_min, a.x_max, a.per_decade)?;
    let modes = sweep_modes(a.mode);
    let mut table = table_header("spheres");
    for (k, (label, c, period)) in configs.iter().enumerate() {
        let bulk = bulk_solid_fraction(c, *period);
        table.push_str(&table_row(label, c.len(), c.box_solid_fraction(), bulk));
        write_config(&a.out_dir.join(format!("config_{k}.json")), c)?;
    }
    std::fs::write(a.out_dir.join("initial_solid_fractions.md"), &table)?;
    print!("{table}");
    let mut files = SweepFiles::new(&a.out_dir, CSV_HEADER, caption(&a, &params, &configs));
    let series = points::series(&configs, SphereConfiguration::to_json)?;
    let plan = Plan {
        out_dir: &a.out_dir,
        resume: a.resume,
        dim: 3,
        xs: &xs,
        modes: &modes,
        params_json: serde_json::to_string(&params)?,
    };
    let run = |c: &SphereConfiguration, xs: &[f64], mode, progress: &(dyn Fn(&_) + Sync)| {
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

/// The 3D figure's title and notes: which porosity, the parameters.
fn caption(a: &SweepArgs, params: &SphereCompactionParams, configs: &[Labelled]) -> SweepCaption {
    let law = &params.law;
    let s = &params.solver;
    let counts: Vec<String> = configs
        .iter()
        .map(|(_, c, _)| c.len().to_string())
        .collect();
    let c2 = velocity_criterion(s);
    let mode = mode_text(a.mode);
    SweepCaption {
        title: "Porosity after uniaxial compaction (3D contact dynamics, spheres)".into(),
        x_label: "Fc/(σ r²)".into(),
        notes: vec![
            "ε: box porosity, 1 − Σ(4/3)πr³/(Lx Ly H), H from the floor to the piston (rough top included)"
                .into(),
            format!(
                "spheres per configuration: {}; μ = {}, μ_r = {}, μ_t = {}, d_c = {} r, F_C = {}; {mode}",
                counts.join(", "),
                law.friction,
                law.rolling_friction,
                law.torsion_friction,
                law.cohesion_range,
                law.cohesion_force
            ),
            format!(
                "Δt = {} √(m r / max(F_C, σ r²)), it_max = {}, C1: ΔP/P < {}, C2: {}; piston mass {} m/r² per area",
                params.time_step_factor,
                s.max_iterations,
                scientific(s.convergence.impulse_tolerance, 1),
                c2,
                params.piston_mass_per_area
            ),
        ],
    }
}
