//! The DEM twin at the hardware level, on the stepped clock: a prepared slice follows the x
//! plates, the cells read its wall reactions through the calibration path; forces balance,
//! moments put the centre of pressure on the plate, history and the σ0 scaling show.

// The rig model's test helpers (a quiet rig, an edited description).
#[path = "../../rig/tests/common.rs"]
mod common;

use biax_rig::geometry::BoxGeometry;
use biax_rig::{AxisCommand, Clock, PlateCommand, PlateId, Rig, Sample, SpecimenMass};
use biax_twin::{
    TwinConfig, TwinPrecompaction, TwinSpecimen, prepare_specimen, recipe_at, twin_rig,
};

fn block<F: std::future::Future>(f: F) -> F::Output {
    tokio::runtime::Builder::new_current_thread()
        .build()
        .unwrap()
        .block_on(f)
}

fn small() -> TwinConfig {
    TwinConfig {
        disc_count: 500,
        ..TwinConfig::default()
    }
}

struct Run {
    samples: Vec<Sample>,
    sigma0_pa: f64,
    initial_void_ratio: f64,
    /// x− and x+ forces (N) at the end of the hold.
    side_forces_n: [f64; 2],
}

/// Fill the twin per `pre`, compact x by moving x+ inward at `speed` for `seconds`, then hold
/// for `hold_s`; every sample.
fn compact(
    config: &TwinConfig,
    diameter_m: f64,
    pre: TwinPrecompaction,
    speed_m_per_s: f64,
    seconds: f64,
    hold_s: f64,
) -> Run {
    let rig = common::quiet_rig();
    let clock = Clock::stepped();
    let (mut sim, handle) = twin_rig(rig.clone(), clock.clone()).unwrap();
    let recipe = recipe_at(
        &rig,
        rig.home_positions_m(),
        diameter_m,
        7800.0,
        Some(1.35),
        pre,
    );
    let prepared = prepare_specimen(config, &recipe).unwrap();
    let report = prepared.specimen.report().clone();
    handle.install(Box::new(prepared.specimen));
    sim.set_specimen(Some(SpecimenMass {
        mass_kg: report.mass_kg,
        particle_density_kg_per_m3: 7800.0,
    }));
    let cmd = PlateCommand {
        plate: PlateId::XPlus,
        command: AxisCommand::Velocity {
            velocity_m_per_s: -speed_m_per_s,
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
        s.as_any()
            .downcast_ref::<TwinSpecimen>()
            .unwrap()
            .side_forces_n(&g)
    });
    Run {
        samples,
        sigma0_pa: report.units.sigma0_pa,
        initial_void_ratio: report.void_ratio,
        side_forces_n,
    }
}

/// Mean σx and void ratio over windows of `w` samples of the loading part.
fn binned(samples: &[Sample], w: usize) -> Vec<(f64, f64)> {
    samples
        .chunks(w)
        .map(|c| {
            let n = c.len() as f64;
            (
                c.iter().map(|s| s.derived.stress_x_pa).sum::<f64>() / n,
                c.iter().map(|s| s.derived.void_ratio.unwrap()).sum::<f64>() / n,
            )
        })
        .collect()
}

/// Void ratio at stress `sigma` on a binned loading curve (linear between the bins around it).
fn void_ratio_at(curve: &[(f64, f64)], sigma: f64) -> f64 {
    let mut pts: Vec<(f64, f64)> = curve.to_vec();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    for w in pts.windows(2) {
        if sigma >= w[0].0 && sigma <= w[1].0 {
            let f = (sigma - w[0].0) / (w[1].0 - w[0].0).max(1e-12);
            return w[0].1 + f * (w[1].1 - w[0].1);
        }
    }
    f64::NAN
}

#[test]
fn loading_curve_forces_balance_and_centre_of_pressure_lies_on_the_plate() {
    let run = compact(&small(), 1.94e-6, TwinPrecompaction::None, 0.001, 40.0, 5.0);
    let loading = &run.samples[..4000];
    // Void ratio falls with σx: the binned loading curve is monotone in σ once loaded.
    let curve = binned(loading, 500);
    // (The first bin holds the start-up transient of the servo.)
    let first = curve[..3]
        .iter()
        .fold((f64::INFINITY, 0.0), |a, b| if b.0 < a.0 { *b } else { a });
    let last = curve.last().unwrap();
    assert!(
        last.0 > 3.0 * first.0.max(100.0),
        "σx barely rose: {curve:?}"
    );
    assert!(last.1 < first.1 - 0.5, "void ratio barely fell: {curve:?}");
    let rising = curve.windows(2).filter(|w| w[1].0 > w[0].0).count();
    assert!(
        rising >= curve.len() - 3,
        "σx not rising along the curve: {curve:?}"
    );
    // The void ratio the rig derives is the slice's: it starts at the packing's.
    let e0 = run.samples[0].derived.void_ratio.unwrap();
    assert!(
        (e0 - run.initial_void_ratio).abs() < 0.01,
        "{e0} vs {}",
        run.initial_void_ratio
    );
    // At the static end of the hold, x− and x+ carry the same load.
    let [fl, fr] = run.side_forces_n;
    assert!(fr > 1.0, "no load left at the hold: {fl} {fr}");
    assert!((fl - fr).abs() < 0.1 * fr, "x− {fl} N vs x+ {fr} N");
    // LC2 (x+): the centre of pressure from the moments lies on the plate face.
    let s = run.samples.last().unwrap();
    let w = s.load_cells[1].wrench;
    assert!((w.normal_force_n / fr - 1.0).abs() < 0.05, "{w:?} vs {fr}");
    let z = w.moment_1_nm / w.normal_force_n;
    let y = -w.moment_2_nm / w.normal_force_n;
    let lz = s.derived.lz_m;
    assert!(z.abs() < lz / 2.0, "z of the centre of pressure {z} m");
    let (ym, yp) = (s.axes[2].position_m, s.axes[3].position_m);
    assert!(
        y > ym && y < yp,
        "y of the centre of pressure {y} m outside {ym}..{yp}"
    );
}

#[test]
fn precompacted_specimen_starts_denser_and_the_curves_approach() {
    let loose = compact(&small(), 1.94e-6, TwinPrecompaction::None, 0.001, 55.0, 0.0);
    let pre = compact(
        &small(),
        1.94e-6,
        TwinPrecompaction::Stress { stress_pa: 300.0 },
        0.001,
        55.0,
        0.0,
    );
    assert!(
        pre.initial_void_ratio < loose.initial_void_ratio - 0.3,
        "precompacted {} vs loose {}",
        pre.initial_void_ratio,
        loose.initial_void_ratio
    );
    let (cl, cp) = (binned(&loose.samples, 400), binned(&pre.samples, 400));
    // Over the stresses both curves cover: the gap in void ratio shrinks as σ grows.
    let lo = cl
        .iter()
        .chain(&cp)
        .map(|p| p.0)
        .fold(f64::INFINITY, f64::min)
        .max(2000.0);
    let hi = cl
        .iter()
        .map(|p| p.0)
        .fold(0.0, f64::max)
        .min(cp.iter().map(|p| p.0).fold(0.0, f64::max));
    assert!(hi > 2.0 * lo, "no common stress range: {lo} .. {hi}");
    let gap = |s: f64| void_ratio_at(&cl, s) - void_ratio_at(&cp, s);
    let (g_lo, g_hi) = (gap(lo), gap(hi));
    println!("gap at {lo:.0} Pa: {g_lo:.3}; at {hi:.0} Pa: {g_hi:.3}");
    assert!(
        g_lo > 0.0,
        "the precompacted one is not denser at {lo} Pa: {g_lo}"
    );
    assert!(
        g_hi < 0.5 * g_lo,
        "the curves do not approach: {g_lo} → {g_hi}"
    );
}

#[test]
fn twice_the_radius_at_van_der_waals_cohesion_halves_sigma0_and_collapses_on_sigma_over_sigma0() {
    let fine = compact(&small(), 1.94e-6, TwinPrecompaction::None, 0.001, 20.0, 0.0);
    let coarse = compact(&small(), 3.88e-6, TwinPrecompaction::None, 0.001, 20.0, 0.0);
    assert!((fine.sigma0_pa / coarse.sigma0_pa - 2.0).abs() < 1e-9);
    // Same packing (same seed), same strain path: e vs σ/σ0 is the same curve, e vs σ is not.
    let mut max_dev: f64 = 0.0;
    for (a, b) in fine.samples.iter().zip(&coarse.samples).skip(200) {
        let (sa, sb) = (a.derived.stress_x_pa, b.derived.stress_x_pa);
        assert!((a.derived.void_ratio.unwrap() - b.derived.void_ratio.unwrap()).abs() < 1e-9);
        if sa > 100.0 {
            max_dev = max_dev
                .max((sa / fine.sigma0_pa - sb / coarse.sigma0_pa).abs() / (sa / fine.sigma0_pa));
            assert!(
                sa > 1.5 * sb,
                "raw stresses should differ by the σ0 ratio: {sa} vs {sb}"
            );
        }
    }
    assert!(max_dev < 1e-3, "σ/σ0 differs by {max_dev} (relative)");
}
