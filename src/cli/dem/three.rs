//! `biax dem … --dim 3`: the sphere generators, one compaction and the benchmark from the
//! command line. Units as in 2D, except that a 3D stress σ is a force per area and the control
//! parameter is x₃ = F_C / (σ r²).

use std::path::Path;

use anyhow::{Context, bail};
use biax_dem::SolverParams;
use biax_dem::generators::PrecompactTarget;
use biax_dem::measure::SlabRules;
use biax_dem::sphere::SphereLaw;
use biax_dem::sphere::deposit_bench::SphereDepositBench;
use biax_dem::sphere::experiment::{self, SphereCompactionParams};
use biax_dem::sphere::generators::{
    SphereConfiguration, SphereDeposition, SphereFractal, SpherePrecompaction, Squeeze,
};

use super::{
    BenchArgs, CompactArgs, CompactionArgs, DepositArgs, FractalArgs, LawArgs, PrecompactArgs,
    SqueezeArg, TargetKind, print_cpu, print_speed_up,
};

/// Default box width of a 3D deposit (length, in radii).
pub(super) const DEFAULT_WIDTH_3D: f64 = 16.0;
/// Default hierarchies of a 3D fractal.
pub(super) const DEFAULT_HIERARCHIES_3D: u32 = 2;

impl LawArgs {
    pub(super) fn sphere_law(&self) -> SphereLaw {
        SphereLaw {
            friction: self.friction,
            rolling_friction: self.rolling_friction,
            torsion_friction: self.torsion_friction,
            cohesion_force: self.cohesion_force,
            cohesion_range: self.cohesion_range,
            ..Default::default()
        }
    }
}

impl CompactionArgs {
    /// The 3D compaction parameters: the 2D ones' solver settings with the sphere law.
    pub(super) fn sphere_params(&self) -> SphereCompactionParams {
        let flat = self.params();
        let mut p = SphereCompactionParams {
            law: self.law.sphere_law(),
            solver: flat.solver,
            time_step_factor: flat.time_step_factor,
            max_steps: flat.max_steps,
            ..Default::default()
        };
        p.piston_mass_per_area = self.piston_mass.unwrap_or(p.piston_mass_per_area);
        p
    }
}

pub(super) fn deposit(a: DepositArgs) -> anyhow::Result<()> {
    let width = a.width.unwrap_or(DEFAULT_WIDTH_3D);
    let c = SphereDeposition {
        count: a.count,
        lx: width,
        ly: a.depth.unwrap_or(width),
        radius: a.radius,
        capture_radius: a.capture_radius,
        seed: a.seed,
    }
    .generate()?;
    report_structure(&c, None);
    write_config(&a.out, &c)
}

pub(super) fn fractal(a: FractalArgs) -> anyhow::Result<()> {
    let f = SphereFractal {
        hierarchies: a.hierarchies.unwrap_or(DEFAULT_HIERARCHIES_3D),
        radius: a.radius,
        grains_per_side: a.grains_per_row,
        layers: a.rows,
    };
    let c = f.generate()?;
    println!(
        "{} spheres ({} per grain), analytic solid fraction of the tiling (π/6)(7/27)^H = {:.5}",
        c.len(),
        f.spheres_per_grain(),
        f.analytic_solid_fraction()
    );
    report_structure(&c, Some(f.lattice_spacing()));
    write_config(&a.out, &c)
}

pub(super) fn precompact(a: PrecompactArgs) -> anyhow::Result<()> {
    let c = read_config(&a.input)?;
    let target = match a.target {
        TargetKind::Width => PrecompactTarget::Width(a.fraction),
        TargetKind::Volume => PrecompactTarget::Volume(a.fraction),
    };
    let p = SpherePrecompaction {
        squeeze: match a.squeeze {
            SqueezeArg::X => Squeeze::X,
            SqueezeArg::Y => Squeeze::Y,
            SqueezeArg::Both => Squeeze::Both,
        },
        target,
        wall_speed: a.wall_speed,
        law: a.law.sphere_law(),
        solver: SolverParams {
            time_step: a.time_step,
            max_iterations: 100,
            ..Default::default()
        },
        ..Default::default()
    };
    let (out, rep) = p.run(&c)?;
    let [b, e] = rep.extents;
    println!(
        "squeezed {:.3} x {:.3} -> {:.3} x {:.3} in {} steps, relaxed {} steps (static: {})",
        b[0], b[1], e[0], e[1], rep.squeeze_steps, rep.relax_steps, rep.reached_static
    );
    report_structure(&out, None);
    write_config(&a.out, &out)
}

pub(super) fn compact(a: CompactArgs) -> anyhow::Result<()> {
    let c = read_config(&a.input)?;
    let p = a.compaction.sphere_params();
    let (res, world) = experiment::compact(&c, experiment::stress_of(&c, a.x, &p), &p)?;
    println!("{}", serde_json::to_string_pretty(&res)?);
    if let Some(path) = a.world_out {
        std::fs::write(&path, world.to_json()?)
            .with_context(|| format!("writing the world to {}", path.display()))?;
    }
    Ok(())
}

/// `biax dem bench --dim 3`: a plain 3D ballistic deposit compacted at x₃ to static with the
/// 2D benchmark's pinned solver settings (it_max as given, C1 1e-5, no C2), so the figures
/// compare with the 2D ones; on one thread and on all, with the speed-up and whether both gave
/// the same result.
pub(super) fn bench(a: BenchArgs) -> anyhow::Result<()> {
    let mut b = SphereDepositBench::default();
    b.deposit.count = a.count;
    let width = a.width.unwrap_or(b.deposit.lx);
    (b.deposit.lx, b.deposit.ly) = (width, width);
    b.x = a.x;
    b.params.solver.max_iterations = a.max_iterations;
    b.params.solver.strips = a.strips;
    b.params.max_steps = a.max_steps;
    let all = a.threads.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    println!(
        "bench --dim 3: {} spheres, box {width} x {width}, plain ballistic deposit, x₃ = {}, it_max {}, C1 1e-5, strips {}",
        a.count, a.x, a.max_iterations, a.strips
    );
    let mut reports = Vec::new();
    for threads in [1, all] {
        let r = b.run(threads)?;
        let c = &r.result;
        println!(
            "threads {:2}: wall {:8.2} s, steps {:7}, static {}, mean iterations {:6.1} ({:.1} % of steps capped), updates {:.3e}, \
             updates/s (solver) {:.3e}, updates/s (total) {:.3e}, ε {:.4} (as built {:.4}), {:.0} B/sphere (peak {:.0}), hash {}",
            r.threads,
            r.wall_time_s,
            c.steps,
            c.reached_static,
            c.mean_iterations,
            100.0 * c.capped_fraction,
            c.contact_updates as f64,
            r.updates_per_s_solver,
            r.updates_per_s_total,
            c.porosity,
            1.0 - r.as_built_solid_fraction,
            r.bytes_per_sphere,
            r.peak_bytes_per_sphere,
            &r.state_hash[..16]
        );
        let [ns, cu, so, it] = r.stage_times_s;
        println!(
            "            stages: neighbour search {ns:.2} s, contact update {cu:.2} s, solve {so:.2} s, integrate {it:.2} s; \
             {} of {} steps on the team",
            r.team_steps, c.steps
        );
        print_cpu(r.cpu_time_s, c.contact_updates);
        reports.push(r);
        if all == 1 {
            break;
        }
    }
    if let [one, many] = &reports[..] {
        print_speed_up(
            one.wall_time_s,
            many.wall_time_s,
            many.threads,
            one.state_hash == many.state_hash,
        );
    }
    Ok(())
}

/// The configuration's solid fractions; `period` is the vertical period of a regular
/// structure (the fractal's lattice spacing), which a bulk slab must span to mean anything.
pub(super) fn report_structure(c: &SphereConfiguration, period: Option<f64>) {
    print!(
        "{}: {} spheres, box solid fraction {:.4}",
        c.description,
        c.len(),
        c.box_solid_fraction()
    );
    match bulk_solid_fraction(c, period) {
        Ok((phi, slab)) => println!(", bulk {phi:.4} in slab [{:.1}, {:.1}]", slab.0, slab.1),
        Err(e) => println!(" (no bulk: {e})"),
    }
}

/// The bulk solid fraction and its slab, or why there is none. A regular structure of vertical
/// `period` (the fractal's lattice spacing) has empty columns, so the surface rule of a deposit
/// does not apply: its slab is the whole periods between the first and the last (at least one).
pub(super) fn bulk_solid_fraction(
    c: &SphereConfiguration,
    period: Option<f64>,
) -> anyhow::Result<(f64, (f64, f64))> {
    let Some(p) = period else {
        return Ok(c.bulk_solid_fraction(&SlabRules::default())?);
    };
    // Rounding: the top of a tiled fractal is a whole number of periods up to 1e-9.
    let periods = ((c.top() - c.floor) / p + 1e-9).floor() as i64;
    if periods < 3 {
        bail!(
            "{periods} layer(s) of grains: the bulk slab leaves out the first and the last, \
             so it needs at least 3 (--rows)"
        );
    }
    let slab = (c.floor + p, c.floor + (periods - 1) as f64 * p);
    Ok((c.slab_solid_fraction(slab.0, slab.1)?, slab))
}

pub(super) fn read_config(path: &Path) -> anyhow::Result<SphereConfiguration> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading the configuration {}", path.display()))?;
    SphereConfiguration::from_json(&text).with_context(|| {
        format!(
            "parsing {} as a 3D (sphere) configuration (a 2D one needs no --dim 3)",
            path.display()
        )
    })
}

pub(super) fn write_config(path: &Path, c: &SphereConfiguration) -> anyhow::Result<()> {
    std::fs::write(path, c.to_json()?).with_context(|| format!("writing {}", path.display()))?;
    println!("wrote {}", path.display());
    Ok(())
}
