//! `biax dem ...`: the DEM core from the command line. Configurations and worlds are JSON files;
//! every number is in DEM units (lengths in disc radii r, forces in units of F_C, masses in disc
//! masses; a 2D stress σ is a force per length; x = F_C / (σ r) is dimensionless).

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use biax_dem::bench::{self, BenchProblem};
use biax_dem::experiment::{self, CompactionParams, mean_radius};
use biax_dem::generators::{
    BallisticDeposition, Configuration, Fractal, PrecompactTarget, Precompaction,
};
use biax_dem::measure::SlabRules;
use biax_dem::{ContactLaw, SolverParams, SweepOrder, VelocityNorm};
use clap::{Args, Subcommand, ValueEnum};

mod points;
mod sweep;
mod sweep3;
mod three;

/// DEM subcommands.
#[derive(Debug, Subcommand)]
pub enum DemCommand {
    /// Print the DEM core version.
    Version,
    /// Build a ballistic deposit with a capture radius (JSON configuration out; `--dim 3`: spheres).
    Deposit(DepositArgs),
    /// Build a tiled hierarchical fractal (JSON configuration out): the hexaflake in 2D, the
    /// 3D cross (seven spheres, scale 3) with `--dim 3`.
    Fractal(FractalArgs),
    /// Squeeze a configuration laterally between side walls (JSON in, JSON out).
    Precompact(PrecompactArgs),
    /// Compact a configuration under one stress σ with a piston, run to static, print the result.
    Compact(CompactArgs),
    /// Sweep x = F_C/(σ r) over decades for one or more configurations: CSV table, SVG and PNG figure.
    Sweep(SweepArgs),
    /// The standard benchmark: 10⁴ discs (or spheres, `--dim 3`) compacted at x = 1 to static,
    /// on one thread and on all threads.
    Bench(BenchArgs),
    /// Continue a saved world (from `compact --world-out` or a previous resume) bit-identically.
    Resume(ResumeArgs),
    /// Rasterise a figure (e.g. a sweep's `sweep.svg`) to PNG with the system's fonts.
    Png(PngArgs),
}

/// Parameters of `biax dem png`.
#[derive(Debug, Args)]
pub struct PngArgs {
    /// The SVG figure.
    svg: PathBuf,
    /// The PNG to write (default: the SVG's path with `.png`).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Write `svg`'s PNG next to it (or to `out`).
fn write_png(svg_path: &std::path::Path, out: Option<&std::path::Path>) -> anyhow::Result<PathBuf> {
    let text = std::fs::read_to_string(svg_path)
        .with_context(|| format!("cannot read {}", svg_path.display()))?;
    let renderer = crate::analysis::figures::PngRenderer::new()?;
    let png = renderer.render(&svg_path.display().to_string(), &text)?;
    let out = out.map_or_else(|| svg_path.with_extension("png"), |p| p.to_path_buf());
    std::fs::write(&out, png).with_context(|| format!("cannot write {}", out.display()))?;
    Ok(out)
}

/// Parameters of a resumed run.
#[derive(Debug, Args)]
pub struct ResumeArgs {
    /// Saved world (JSON).
    #[arg(long)]
    world: PathBuf,
    /// Steps to run.
    #[arg(long, default_value_t = 1000)]
    steps: u64,
    /// Where to write the world afterwards (JSON).
    #[arg(long, default_value = "world.json")]
    out: PathBuf,
}

/// Parameters of the deposit generator.
#[derive(Debug, Args)]
pub struct DepositArgs {
    /// Dimension: 2 (discs, the paper's simulations) or 3 (spheres).
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u8).range(2..=3))]
    dim: u8,
    /// Number of discs (spheres).
    #[arg(long, default_value_t = 2000)]
    count: usize,
    /// Width of the periodic box (length, in radii; default 60 in 2D, 16 in 3D).
    #[arg(long)]
    width: Option<f64>,
    /// 3D: extent of the periodic box in y (length, in radii; default: the width).
    #[arg(long)]
    depth: Option<f64>,
    /// Disc radius (length).
    #[arg(long, default_value_t = 1.0)]
    radius: f64,
    /// Capture radius r_capt, centre to centre (in radii, ≥ 2; 2 = plain ballistic deposition).
    #[arg(long, default_value_t = 2.0)]
    capture_radius: f64,
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output configuration (JSON).
    #[arg(long, default_value = "deposit.json")]
    out: PathBuf,
}

/// Parameters of the fractal generator.
#[derive(Debug, Args)]
pub struct FractalArgs {
    /// Dimension: 2 (discs, the paper's simulations) or 3 (spheres).
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u8).range(2..=3))]
    dim: u8,
    /// Number of hierarchies H (7^H discs or spheres per grain; default 4 in 2D, 2 in 3D).
    #[arg(long)]
    hierarchies: Option<u32>,
    /// Grains per row (sets the period: grains × 2 r 3^H); in 3D grains along x and along y.
    #[arg(long, default_value_t = 1)]
    grains_per_row: u32,
    /// Rows of grains (in 3D layers along z).
    #[arg(long, default_value_t = 2)]
    rows: u32,
    /// Disc radius (length).
    #[arg(long, default_value_t = 1.0)]
    radius: f64,
    /// Output configuration (JSON).
    #[arg(long, default_value = "fractal.json")]
    out: PathBuf,
}

/// What the precompaction fraction refers to.
#[derive(Debug, Clone, Copy, ValueEnum)]
enum TargetKind {
    /// The width of the box.
    Width,
    /// Width × height (floor to highest disc).
    Volume,
}

/// Parameters of the lateral precompaction.
#[derive(Debug, Args)]
pub struct PrecompactArgs {
    /// Dimension: 2 (discs, the paper's simulations) or 3 (spheres).
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u8).range(2..=3))]
    dim: u8,
    /// 3D: which side walls squeeze (x, y or both).
    #[arg(long, value_enum, default_value_t = SqueezeArg::Both)]
    squeeze: SqueezeArg,
    /// Input configuration (JSON).
    #[arg(long)]
    input: PathBuf,
    /// Output configuration (JSON).
    #[arg(long, default_value = "precompacted.json")]
    out: PathBuf,
    /// Target fraction of the width or volume (dimensionless, in (0, 1)).
    #[arg(long, default_value_t = 0.75)]
    fraction: f64,
    /// Whether the fraction refers to the width or the volume.
    #[arg(long, value_enum, default_value_t = TargetKind::Width)]
    target: TargetKind,
    /// Inward speed of each side wall (velocity, in √(F_C r / m)).
    #[arg(long, default_value_t = 0.05)]
    wall_speed: f64,
    /// Time step Δt (time, in √(m r / F_C)).
    #[arg(long, default_value_t = 0.01)]
    time_step: f64,
    #[command(flatten)]
    law: LawArgs,
}

/// Which side walls of a 3D box squeeze.
#[derive(Debug, Clone, Copy, ValueEnum)]
enum SqueezeArg {
    /// The x walls.
    X,
    /// The y walls.
    Y,
    /// Both pairs.
    Both,
}

/// The contact law.
#[derive(Debug, Args, Clone)]
pub struct LawArgs {
    /// Coulomb friction coefficient μ (dimensionless; typical 0.3–0.5).
    #[arg(long, default_value_t = 0.3)]
    friction: f64,
    /// Rolling-friction coefficient μ_r (dimensionless, × radius; typical 0.1).
    #[arg(long, default_value_t = 0.1)]
    rolling_friction: f64,
    /// 3D: torsion-friction coefficient μ_t (dimensionless, × radius; typical 0–0.1).
    #[arg(long, default_value_t = 0.1)]
    torsion_friction: f64,
    /// Cohesion force F_C (force; the force unit).
    #[arg(long, default_value_t = 1.0)]
    cohesion_force: f64,
    /// Cohesion range d_c (length, in radii; typical 1e-3–1e-2).
    #[arg(long, default_value_t = 0.01)]
    cohesion_range: f64,
}

impl LawArgs {
    fn law(&self) -> ContactLaw {
        ContactLaw {
            friction: self.friction,
            rolling_friction: self.rolling_friction,
            cohesion_force: self.cohesion_force,
            cohesion_range: self.cohesion_range,
            ..Default::default()
        }
    }
}

/// Sweep order of the Gauss–Seidel loop.
#[derive(Debug, Clone, Copy, ValueEnum)]
enum OrderArg {
    /// Shuffled once per step (unbiased default).
    Shuffled,
    /// Shuffled before every iteration.
    ShuffledPerIteration,
    /// Spatial (cell) order: fastest, slightly biased.
    Spatial,
}

/// The velocity criterion C2 of the Gauss–Seidel loop (DEM.md section 4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum VelocityNormArg {
    /// No C2: C1 alone decides.
    Off,
    /// LMGC90's Quad: the quadratic mean of the local velocities' change.
    Quad,
    /// LMGC90's Maxm: the largest change, against the mean velocity.
    Maxm,
}

/// Compaction and solver parameters.
#[derive(Debug, Args, Clone)]
pub struct CompactionArgs {
    #[command(flatten)]
    law: LawArgs,
    /// Time-step factor f: Δt = f √(m r / max(F_C, σ r)) (dimensionless).
    #[arg(long, default_value_t = 0.02)]
    dt_factor: f64,
    /// Iteration cap it_max per step: a safety net (the share of steps that reach it is
    /// reported per point).
    #[arg(long, default_value_t = experiment::DEFAULT_MAX_ITERATIONS)]
    max_iterations: u32,
    /// C1 tolerance on the relative impulse change per sweep (dimensionless).
    #[arg(long, default_value_t = experiment::converged().impulse_tolerance)]
    impulse_tolerance: f64,
    /// C2, the velocity criterion: off, quad or maxm.
    #[arg(long, value_enum, default_value_t = VelocityNormArg::Quad)]
    velocity_norm: VelocityNormArg,
    /// C2 tolerance on the relative change of the local velocities per sweep (dimensionless).
    #[arg(long, default_value_t = experiment::converged().velocity_tolerance)]
    velocity_tolerance: f64,
    /// Piston mass per box width in disc masses per radius (default 0.5); in 3D per box area
    /// in sphere masses per r² (default 0.25): one layer of grains.
    #[arg(long)]
    piston_mass: Option<f64>,
    /// Step budget per run (or ramp stage).
    #[arg(long, default_value_t = 200_000)]
    max_steps: u64,
    /// Sweep order.
    #[arg(long, value_enum, default_value_t = OrderArg::Shuffled)]
    sweep_order: OrderArg,
    /// Strips of the parallel domain split (results depend on it, never on the thread count).
    #[arg(long, default_value_t = 1)]
    strips: u32,
    /// Seed of the sweep-order shuffles.
    #[arg(long, default_value_t = 1)]
    solver_seed: u64,
}

impl CompactionArgs {
    fn params(&self) -> CompactionParams {
        let mut p = CompactionParams {
            contact_law: self.law.law(),
            ..Default::default()
        };
        p.time_step_factor = self.dt_factor;
        p.piston_mass_per_width = self.piston_mass.unwrap_or(p.piston_mass_per_width);
        p.max_steps = self.max_steps;
        p.solver.max_iterations = self.max_iterations;
        p.solver.convergence.impulse_tolerance = self.impulse_tolerance;
        p.solver.convergence.velocity_norm = match self.velocity_norm {
            VelocityNormArg::Off => VelocityNorm::Off,
            VelocityNormArg::Quad => VelocityNorm::Quad,
            VelocityNormArg::Maxm => VelocityNorm::Maxm,
        };
        p.solver.convergence.velocity_tolerance = self.velocity_tolerance;
        p.solver.sweep_order = match self.sweep_order {
            OrderArg::Shuffled => SweepOrder::ShuffledPerStep,
            OrderArg::ShuffledPerIteration => SweepOrder::ShuffledPerIteration,
            OrderArg::Spatial => SweepOrder::Spatial,
        };
        p.solver.strips = self.strips;
        p.solver.seed = self.solver_seed;
        p
    }
}

/// Parameters of one compaction.
#[derive(Debug, Args)]
pub struct CompactArgs {
    /// Dimension: 2 (discs, the paper's simulations) or 3 (spheres).
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u8).range(2..=3))]
    dim: u8,
    /// Input configuration (JSON).
    #[arg(long)]
    input: PathBuf,
    /// x = F_C / (σ r) (dimensionless); σ follows from it.
    #[arg(long, default_value_t = 1.0)]
    x: f64,
    /// Write the final world (JSON, continues bit-identically) here.
    #[arg(long)]
    world_out: Option<PathBuf>,
    #[command(flatten)]
    compaction: CompactionArgs,
}

/// Independent runs, a ramp, or both.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum ModeArg {
    /// Each x from the as-built configuration.
    Independent,
    /// σ raised stage by stage on one world.
    Ramp,
    /// Both (the ramp series get a "(ramp)" suffix).
    Both,
}

/// Parameters of a sweep.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// Dimension: 2 (discs, the paper's simulations) or 3 (spheres).
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u8).range(2..=3))]
    dim: u8,
    /// Configurations to sweep (JSON), one series each, labelled by file stem.
    #[arg(long)]
    config: Vec<PathBuf>,
    /// Also build and sweep the standard set of Fig. 4: deposits with r_capt 2, 2.5, 3, 4, a
    /// 2.5 deposit precompacted to 75 % of its width (in 3D in x and y), and a fractal with
    /// H = 4 (3D: the 3D cross with H = 2).
    #[arg(long)]
    standard: bool,
    /// Discs (spheres) per deposit in the standard set.
    #[arg(long, default_value_t = 2000)]
    count: usize,
    /// Box width of the standard deposits (length, in radii; default 60 in 2D, 16 in 3D, where
    /// the box is width × width).
    #[arg(long)]
    width: Option<f64>,
    /// Hierarchies of the standard fractal (default 4 in 2D, 2 in 3D).
    #[arg(long)]
    hierarchies: Option<u32>,
    /// Rows of grains of the standard fractal (one grain per row); as `biax dem fractal --rows`.
    #[arg(long, default_value_t = 2)]
    fractal_rows: u32,
    /// Seed of the standard deposits.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Smallest x = F_C / (σ r).
    #[arg(long, default_value_t = 0.01)]
    x_min: f64,
    /// Largest x.
    #[arg(long, default_value_t = 1000.0)]
    x_max: f64,
    /// Points per decade of x.
    #[arg(long, default_value_t = 3)]
    per_decade: u32,
    /// Independent runs, ramp, or both.
    #[arg(long, value_enum, default_value_t = ModeArg::Independent)]
    mode: ModeArg,
    /// Output folder (sweep.csv, sweep.svg, configurations, initial_solid_fractions.md, and
    /// points/ with one file per finished independent point).
    #[arg(long, default_value = "dem-sweep")]
    out_dir: PathBuf,
    /// Reuse the finished points an earlier run of the same sweep left in OUT_DIR/points
    /// (same configuration, parameters, x and biax version; each file is named by a SHA-256
    /// of them) instead of running them again: an interrupted sweep goes on where it stopped.
    #[arg(long)]
    resume: bool,
    #[command(flatten)]
    compaction: CompactionArgs,
}

/// Parameters of the benchmark.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Dimension: 2 (discs, the paper's simulations) or 3 (spheres).
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u8).range(2..=3))]
    dim: u8,
    /// Discs (spheres) of the plain ballistic deposit.
    #[arg(long, default_value_t = 10_000)]
    count: usize,
    /// Width of the deposit (length, in radii; default 200 in 2D, 30 in 3D, where the box is
    /// width × width).
    #[arg(long)]
    width: Option<f64>,
    /// x = F_C / (σ r) of the compaction.
    #[arg(long, default_value_t = 1.0)]
    x: f64,
    /// Threads of the parallel run (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Strips of the domain split (used by both runs, so their results are identical).
    #[arg(long, default_value_t = 4)]
    strips: u32,
    /// Iteration cap per step.
    #[arg(long, default_value_t = 100)]
    max_iterations: u32,
    /// Step budget.
    #[arg(long, default_value_t = 200_000)]
    max_steps: u64,
    /// Sweep order.
    #[arg(long, value_enum, default_value_t = OrderArg::Shuffled)]
    sweep_order: OrderArg,
}

/// Run one DEM subcommand.
pub fn run(command: DemCommand) -> anyhow::Result<()> {
    match command {
        DemCommand::Version => println!("biax-dem {}", env!("CARGO_PKG_VERSION")),
        DemCommand::Deposit(a) if a.dim == 3 => three::deposit(a)?,
        DemCommand::Fractal(a) if a.dim == 3 => three::fractal(a)?,
        DemCommand::Precompact(a) if a.dim == 3 => three::precompact(a)?,
        DemCommand::Compact(a) if a.dim == 3 => three::compact(a)?,
        DemCommand::Sweep(a) if a.dim == 3 => sweep3::sweep(a)?,
        DemCommand::Bench(a) if a.dim == 3 => three::bench(a)?,
        DemCommand::Deposit(a) => {
            if a.depth.is_some() {
                bail!("--depth is the y extent of a 3D box: give it with --dim 3");
            }
            let c = BallisticDeposition {
                count: a.count,
                width: a.width.unwrap_or(60.0),
                radius: a.radius,
                capture_radius: a.capture_radius,
                seed: a.seed,
            }
            .generate()?;
            report_structure(&c, None);
            write_config(&a.out, &c)?;
        }
        DemCommand::Fractal(a) => {
            let f = Fractal {
                hierarchies: a.hierarchies.unwrap_or(4),
                grains_per_row: a.grains_per_row,
                rows: a.rows,
                radius: a.radius,
                ..Default::default()
            };
            let c = f.generate()?;
            println!(
                "{} discs ({} per grain), analytic solid fraction of the tiling {:.4}",
                c.len(),
                f.discs_per_grain(),
                f.analytic_solid_fraction()
            );
            report_structure(&c, Some(f.row_spacing()));
            write_config(&a.out, &c)?;
        }
        DemCommand::Precompact(a) => {
            let c = read_config(&a.input)?;
            let target = match a.target {
                TargetKind::Width => PrecompactTarget::Width(a.fraction),
                TargetKind::Volume => PrecompactTarget::Volume(a.fraction),
            };
            let p = Precompaction {
                target,
                wall_speed: a.wall_speed,
                contact_law: a.law.law(),
                solver: SolverParams {
                    time_step: a.time_step,
                    max_iterations: 100,
                    ..Default::default()
                },
                ..Default::default()
            };
            let (out, rep) = p.run(&c)?;
            println!(
                "squeezed {:.3} -> {:.3} in {} steps, relaxed {} steps (static: {})",
                rep.widths[0],
                rep.widths[1],
                rep.squeeze_steps,
                rep.relax_steps,
                rep.reached_static
            );
            report_structure(&out, None);
            write_config(&a.out, &out)?;
        }
        DemCommand::Compact(a) => {
            let c = read_config(&a.input)?;
            let p = a.compaction.params();
            let stress = p.contact_law.cohesion_force / (a.x * mean_radius(&c));
            let (res, world) = experiment::compact(&c, stress, &p)?;
            println!("{}", serde_json::to_string_pretty(&res)?);
            if let Some(path) = a.world_out {
                std::fs::write(&path, world.to_json()?)
                    .with_context(|| format!("writing the world to {}", path.display()))?;
            }
        }
        DemCommand::Sweep(a) => sweep::sweep(a)?,
        DemCommand::Png(a) => {
            let out = write_png(&a.svg, a.out.as_deref())?;
            println!("wrote {}", out.display());
        }
        DemCommand::Resume(a) => {
            let text = std::fs::read_to_string(&a.world)
                .with_context(|| format!("reading the world {}", a.world.display()))?;
            let mut world = biax_dem::World::from_json(&text)
                .with_context(|| format!("parsing {}", a.world.display()))?;
            for _ in 0..a.steps {
                world.step()?;
            }
            let t = world.totals();
            println!(
                "{} steps to t = {:.6}, {} sweeps, state hash {}",
                t.steps,
                world.time,
                t.iterations,
                world.state_hash()
            );
            std::fs::write(&a.out, world.to_json()?)
                .with_context(|| format!("writing {}", a.out.display()))?;
        }
        DemCommand::Bench(a) => run_bench(a)?,
    }
    Ok(())
}

/// `biax dem bench`: the benchmark problem on one thread and on all, with the speed-up and
/// whether both gave the same result.
fn run_bench(a: BenchArgs) -> anyhow::Result<()> {
    let mut problem = BenchProblem::default();
    problem.deposit.count = a.count;
    problem.deposit.width = a.width.unwrap_or(200.0);
    problem.x = a.x;
    problem.params.solver.strips = a.strips;
    problem.params.solver.max_iterations = a.max_iterations;
    problem.params.max_steps = a.max_steps;
    problem.params.solver.sweep_order = match a.sweep_order {
        OrderArg::Shuffled => SweepOrder::ShuffledPerStep,
        OrderArg::ShuffledPerIteration => SweepOrder::ShuffledPerIteration,
        OrderArg::Spatial => SweepOrder::Spatial,
    };
    let all = a.threads.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    println!(
        "bench: {} discs, width {}, plain ballistic deposit, x = {}, strips {}, it_max {}",
        a.count, problem.deposit.width, a.x, a.strips, a.max_iterations
    );
    let mut reports = Vec::new();
    for threads in [1, all] {
        let cpu0 = biax_dem::bench::process_cpu_time_s();
        let r = bench::run(&problem, threads)?;
        let cpu = biax_dem::bench::process_cpu_time_s() - cpu0;
        println!(
            "threads {:2}: wall {:8.2} s, steps {:7}, static {}, mean iterations {:6.1} ({:.1} % of steps capped), updates {:.3e}, \
             updates/s (solver) {:.3e}, updates/s (total) {:.3e}, ε {:.4}, {:.0} B/disc, hash {}",
            r.threads,
            r.wall_time_s,
            r.steps,
            r.reached_static,
            r.mean_iterations,
            100.0 * r.capped_fraction,
            r.contact_updates as f64,
            r.updates_per_s_solver,
            r.updates_per_s_total,
            r.porosity,
            r.bytes_per_disc,
            &r.state_hash[..16]
        );
        let [ns, cu, so, it] = r.stage_times_s;
        println!(
            "            stages: neighbour search {ns:.2} s, contact update {cu:.2} s, solve {so:.2} s, integrate {it:.2} s; \
             {} of {} steps on {} threads",
            r.team_steps, r.steps, r.threads
        );
        print_cpu(cpu, r.contact_updates);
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

/// The CPU line of a benchmark run (CPU time is robust against other load on a shared
/// machine; wall time is not). Nothing where `/proc` gave no CPU time.
fn print_cpu(cpu_s: f64, contact_updates: u64) {
    if cpu_s.is_finite() {
        println!(
            "            process CPU {cpu_s:8.2} s, updates per CPU-second {:.3e}",
            contact_updates as f64 / cpu_s.max(1e-9)
        );
    }
}

/// The last line of a benchmark on one thread and on `threads`: speed-up and whether the two
/// final states are the same.
fn print_speed_up(one_wall_s: f64, many_wall_s: f64, threads: usize, identical: bool) {
    println!(
        "speed-up {:.2}x on {threads} threads; identical results: {identical}",
        one_wall_s / many_wall_s
    );
}

/// The configuration's solid fractions; `period` is the vertical period of a regular
/// structure (a fractal's row spacing), which a bulk slab must span to mean anything.
fn report_structure(c: &Configuration, period: Option<f64>) {
    print!(
        "{}: {} discs, box solid fraction {:.4}",
        c.description,
        c.len(),
        c.box_solid_fraction()
    );
    match bulk_solid_fraction(c, period) {
        Ok((phi, slab)) => println!(", bulk {phi:.4} in slab [{:.1}, {:.1}]", slab.0, slab.1),
        Err(e) => println!(" (no bulk: {e})"),
    }
}

/// The bulk solid fraction and its slab, or why there is none: no slab fits (a thin
/// sample), or the slab is shorter than one `period` of a regular structure (one row of
/// fractal grains: the slab would cut through a single grain, whose density it is not).
fn bulk_solid_fraction(
    c: &Configuration,
    period: Option<f64>,
) -> anyhow::Result<(f64, (f64, f64))> {
    let (phi, slab) = c.bulk_solid_fraction(&SlabRules::default())?;
    if let Some(p) = period
        && slab.1 - slab.0 < p
    {
        bail!(
            "the bulk slab [{:.1}, {:.1}] is shorter than one period of the structure ({p:.1}); \
             tile more rows of grains (--rows)",
            slab.0,
            slab.1
        );
    }
    Ok((phi, slab))
}

fn read_config(path: &Path) -> anyhow::Result<Configuration> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading the configuration {}", path.display()))?;
    Configuration::from_json(&text).with_context(|| format!("parsing {}", path.display()))
}

fn write_config(path: &Path, c: &Configuration) -> anyhow::Result<()> {
    std::fs::write(path, c.to_json()?).with_context(|| format!("writing {}", path.display()))?;
    println!("wrote {}", path.display());
    Ok(())
}
