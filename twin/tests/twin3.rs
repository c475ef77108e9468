//! The 3D cell (`twin.dim = 3`) at the hardware level, on the stepped clock: a cell of spheres
//! sieved along z follows the four plates; all three cells read wall reactions through the
//! calibration path; σy is simulated; moments put the centre of pressure on the plates; a z
//! precompaction starts denser.

#[path = "../../rig/tests/common.rs"]
mod common;

use biax_rig::geometry::BoxGeometry;
use biax_rig::{AxisCommand, Clock, PlateCommand, PlateId, Rig, Sample, SpecimenMass};
use biax_twin::{
    TwinConfig, TwinPrecompaction, TwinRecipe, TwinSpecimen, prepare_specimen, recipe_at, twin_rig,
};

fn block<F: std::future::Future>(f: F) -> F::Output {
    tokio::runtime::Builder::new_current_thread()
        .build()
        .unwrap()
        .block_on(f)
}

/// The loose cell: the deposit as it fell, not settled to the stated mass.
fn small3() -> TwinConfig {
    TwinConfig {
        dim: 3,
        sphere_count: 600,
        fill_to_stated_mass: false,
        ..TwinConfig::default()
    }
}

struct Run {
    samples: Vec<Sample>,
    initial_void_ratio: f64,
    /// x− and x+ forces (N) at the end.
    side_forces_n: [f64; 2],
    dim: u8,
}

/// Fill the twin per `pre`, close x+ at `speed` for `seconds`, then hold for `hold_s`.
fn compact(
    config: &TwinConfig,
    pre: TwinPrecompaction,
    speed: f64,
    seconds: f64,
    hold_s: f64,
) -> Run {
    let rig = common::quiet_rig();
    let clock = Clock::stepped();
    let (mut sim, handle) = twin_rig(rig.clone(), clock.clone()).unwrap();
    let recipe = recipe_at(
        &rig,
        rig.home_positions_m(),
        1.94e-6,
        7800.0,
        Some(1.35),
        pre,
    );
    let prepared = prepare_specimen(config, &recipe).unwrap();
    let report = prepared.specimen.report().clone();
    println!("{report:#?}");
    let dim = prepared.specimen.dim();
    handle.install(Box::new(prepared.specimen));
    sim.set_specimen(Some(SpecimenMass {
        mass_kg: report.mass_kg,
        particle_density_kg_per_m3: 7800.0,
    }));
    let cmd = PlateCommand {
        plate: PlateId::XPlus,
        command: AxisCommand::Velocity {
            velocity_m_per_s: -speed,
            duration_s: 0.1,
            acceleration_m_per_s2: 0.01,
        },
    };
    let mut samples = Vec::new();
    for i in 0..((seconds + hold_s) * 100.0) as usize {
        if i % 5 == 0 && (i as f64) < seconds * 100.0 {
            block(sim.apply(std::slice::from_ref(&cmd))).unwrap();
        }
        clock.advance(0.01);
        samples.push(block(sim.sample()).unwrap());
    }
    let last = samples.last().unwrap();
    let g = BoxGeometry::new(last.axes.map(|a| a.position_m), last.derived.lz_m);
    let side_forces_n = handle.with_specimen(|s| {
        let t = s.as_any().downcast_ref::<TwinSpecimen>().unwrap();
        println!("stats {:?}", t.stats());
        t.side_forces_n(&g)
    });
    Run {
        samples,
        initial_void_ratio: report.void_ratio,
        side_forces_n,
        dim,
    }
}

/// Mean σx, σy, σz and void ratio over windows of `w` samples.
fn binned(samples: &[Sample], w: usize) -> Vec<[f64; 4]> {
    samples
        .chunks(w)
        .map(|c| {
            let n = c.len() as f64;
            let mean = |f: &dyn Fn(&Sample) -> f64| c.iter().map(f).sum::<f64>() / n;
            [
                mean(&|s| s.derived.stress_x_pa),
                mean(&|s| s.derived.stress_y_pa),
                mean(&|s| s.derived.stress_z_pa),
                mean(&|s| s.derived.void_ratio.unwrap()),
            ]
        })
        .collect()
}

#[test]
fn the_3d_cell_compacts_in_x_and_reads_sigma_y_and_the_moments_from_its_walls() {
    let run = compact(&small3(), TwinPrecompaction::None, 0.001, 30.0, 3.0);
    assert_eq!(run.dim, 3);
    // The void ratio the rig derives is the cell's: it starts at the packing's.
    let e0 = run.samples[0].derived.void_ratio.unwrap();
    assert!(
        (e0 - run.initial_void_ratio).abs() < 0.01,
        "{e0} vs {}",
        run.initial_void_ratio
    );
    // A 3D ballistic deposit is loose (φ ≈ 0.16 at r_capt = 2, e ≈ 5.3).
    assert!(e0 > 4.0 && e0 < 7.0, "e0 = {e0}");
    let curve = binned(&run.samples[..3000], 500);
    for b in &curve {
        println!(
            "σx {:8.1} σy {:8.1} σz {:8.1} e {:.3}",
            b[0], b[1], b[2], b[3]
        );
    }
    let (first, last) = (curve[1], curve[curve.len() - 1]);
    // The loading curve: σx grows as the void ratio falls (bursts binned away).
    assert!(
        last[0] > 2.0 * first[0].max(50.0),
        "σx barely rose: {curve:?}"
    );
    assert!(
        last[3] < first[3] - 0.7,
        "void ratio barely fell: {curve:?}"
    );
    // σy and σz come from the walls' reactions: non-zero while x compacts, and not a fixed
    // ratio of σx + σz (the 2D slice's plane-strain model would give exactly 0.3).
    assert!(curve.iter().any(|b| b[1] > 5.0), "no σy: {curve:?}");
    assert!(last[2] > 5.0, "no σz: {curve:?}");
    let ratios: Vec<f64> = curve.iter().map(|b| b[1] / (b[0] + b[2])).collect();
    let spread = ratios.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
        - ratios.iter().cloned().fold(f64::INFINITY, f64::min);
    assert!(spread > 0.02, "σy / (σx + σz) is a constant: {ratios:?}");
    // At the hold x− and x+ carry the same load.
    let [fl, fr] = run.side_forces_n;
    assert!(fr > 0.5, "no load left at the hold: {fl} {fr}");
    assert!((fl - fr).abs() < 0.15 * fr, "x− {fl} N vs x+ {fr} N");
    // Every cell's centre of pressure, from its moments, lies on its plate.
    let s = run.samples.last().unwrap();
    let p = |k: usize| s.axes[k].position_m;
    let lz = s.derived.lz_m;
    let [bottom, x_plus, y_plus] = [0, 1, 2].map(|k| s.load_cells[k].wrench);
    assert!(
        (x_plus.normal_force_n / fr - 1.0).abs() < 0.05,
        "{x_plus:?} vs {fr}"
    );
    let on = |w: biax_rig::Wrench5, lo: f64, hi: f64, vertical: bool, what: &str| {
        if w.normal_force_n.abs() < 1e-6 {
            return;
        }
        let along = -w.moment_2_nm / w.normal_force_n;
        let other = w.moment_1_nm / w.normal_force_n;
        assert!(
            along >= lo && along <= hi,
            "{what}: {along} outside {lo}..{hi}"
        );
        if vertical {
            assert!(other.abs() <= lz / 2.0 + 1e-12, "{what}: height {other}");
        }
    };
    on(x_plus, p(2), p(3), true, "x+ plate");
    on(y_plus, p(0), p(1), true, "y+ plate");
    on(bottom, p(0), p(1), false, "bottom");
    let y_bottom = bottom.moment_1_nm / bottom.normal_force_n;
    assert!(y_bottom >= p(2) && y_bottom <= p(3), "bottom y {y_bottom}");
}

#[test]
fn a_z_precompaction_along_the_deposition_direction_starts_the_3d_cell_denser() {
    let config = TwinConfig {
        precompaction_max_steps: 20_000,
        ..small3()
    };
    let stress = TwinPrecompaction::Stress { stress_pa: 300.0 };
    let loose = compact(&config, TwinPrecompaction::None, 0.001, 0.5, 0.0);
    let pre = compact(&config, stress, 0.001, 0.5, 0.0);
    assert!(
        pre.initial_void_ratio < loose.initial_void_ratio - 0.15,
        "precompacted {} vs loose {}",
        pre.initial_void_ratio,
        loose.initial_void_ratio
    );
}

/// By default the deposit is settled along z to the protocol's stated mass, which a 3D
/// ballistic deposit (φ ≈ 0.16) is far too loose to hold; the run's notes say so.
#[test]
fn the_3d_cell_settles_to_the_stated_mass_and_says_so() {
    let rig = common::quiet_rig();
    let stated_kg = 1.35;
    let recipe = recipe_at(
        &rig,
        rig.home_positions_m(),
        1.94e-6,
        7800.0,
        Some(stated_kg),
        TwinPrecompaction::None,
    );
    let config = TwinConfig {
        fill_to_stated_mass: true,
        ..small3()
    };
    let prepared = prepare_specimen(&config, &recipe).unwrap();
    let r = prepared.specimen.report();
    let [lx, ly, lz] = recipe.box_m;
    let stated_phi = stated_kg / 7800.0 / (lx * ly * lz);
    assert!(
        (r.solid_fraction - stated_phi).abs() < 0.01,
        "φ {} vs stated {stated_phi}",
        r.solid_fraction
    );
    assert!(
        (r.mass_kg / stated_kg - 1.0).abs() < 0.04,
        "{} kg",
        r.mass_kg
    );
    assert!(
        r.warnings.iter().any(|w| w.contains("settled along z")),
        "{:?}",
        r.warnings
    );
    assert_eq!(r.dim, 3);
    assert!(r.specimen_text().contains("spheres"));
    // Without a stated mass there is nothing to settle to: the deposit stays as it fell.
    let loose = prepare_specimen(
        &config,
        &TwinRecipe {
            stated_mass_kg: None,
            ..recipe
        },
    )
    .unwrap();
    assert!(loose.specimen.report().solid_fraction < 0.2);
}
