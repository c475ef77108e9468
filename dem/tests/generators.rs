//! Generators: ballistic deposits, fractals, precompaction; and bad-parameter errors.

use biax_dem::generators::{BallisticDeposition, Fractal, PrecompactTarget, Precompaction, Sides};
use biax_dem::measure::{SlabRules, geometric_coordination, slab_solid_fraction};
use biax_dem::{ContactLaw, DemError, SolverParams, WallLaw};

fn deposit(capture: f64, seed: u64) -> biax_dem::generators::Configuration {
    BallisticDeposition {
        count: 4000,
        width: 100.0,
        radius: 1.0,
        capture_radius: capture,
        seed,
    }
    .generate()
    .unwrap()
}

#[test]
fn plain_ballistic_deposit_has_solid_fraction_037_and_coordination_2() {
    let mut phis = Vec::new();
    for seed in 1..=2 {
        let c = deposit(2.0, seed);
        let (phi, slab) = c.bulk_solid_fraction(&SlabRules::default()).unwrap();
        println!(
            "seed {seed}: phi = {phi:.4} in slab {slab:?}, box phi {:.4}",
            c.box_solid_fraction()
        );
        assert!((phi - 0.37).abs() < 0.01, "bulk solid fraction {phi}");
        phis.push(phi);
        let w = c
            .to_world(
                ContactLaw::default(),
                WallLaw::default(),
                SolverParams::default(),
                vec![],
            )
            .unwrap();
        let z = geometric_coordination(&w, 1e-9, slab.0, slab.1);
        println!("seed {seed}: z = {z:.4}");
        assert!((z - 2.0).abs() < 0.02, "coordination {z}");
        // No overlaps.
        let worst = worst_overlap(&c);
        assert!(worst < 1e-9, "overlap {worst}");
    }
}

fn worst_overlap(c: &biax_dem::generators::Configuration) -> f64 {
    let mut worst: f64 = 0.0;
    for i in 0..c.len() {
        for j in i + 1..c.len() {
            let mut dx = c.x[j] - c.x[i];
            dx -= c.width * (dx / c.width).round();
            let dy = c.y[j] - c.y[i];
            if dy.abs() < 3.0 {
                let g = (dx * dx + dy * dy).sqrt() - c.radius[i] - c.radius[j];
                worst = worst.max(-g);
            }
        }
    }
    worst
}

#[test]
fn solid_fraction_decreases_with_capture_radius() {
    let mut last = 1.0;
    for &rc in &[2.0, 2.5, 3.0, 4.0] {
        let c = deposit(rc, 7);
        let (phi, _) = c.bulk_solid_fraction(&SlabRules::default()).unwrap();
        println!("r_capt {rc}: phi {phi:.4}");
        assert!(
            phi < last - 0.005,
            "r_capt {rc}: phi {phi} not below {last}"
        );
        assert!(worst_overlap(&c) < 1e-9);
        last = phi;
    }
}

#[test]
fn fractal_has_7_pow_h_discs_and_the_analytic_solid_fraction() {
    for h in 1..=3u32 {
        let f = Fractal {
            hierarchies: h,
            grains_per_row: 2,
            rows: 6,
            ..Default::default()
        };
        assert_eq!(f.discs_per_grain(), 7usize.pow(h));
        assert_eq!(f.grain().len(), 7usize.pow(h));
        let analytic = f.analytic_solid_fraction();
        let expect = std::f64::consts::PI / (2.0 * 3f64.sqrt()) * (7.0f64 / 9.0).powi(h as i32);
        assert!((analytic - expect).abs() < 1e-12);
        let (c, y_row0) = f.generate_with_rows().unwrap();
        assert_eq!(c.len(), 12 * 7usize.pow(h));
        assert!(worst_overlap(&c) < 1e-9, "H = {h}: overlapping discs");
        // One full vertical period (two rows) of the interior.
        let y0 = y_row0 + 2.0 * f.row_spacing();
        let y1 = y0 + 2.0 * f.row_spacing();
        let d = c
            .to_world(
                ContactLaw::default(),
                WallLaw::default(),
                SolverParams::default(),
                vec![],
            )
            .unwrap();
        let measured = slab_solid_fraction(&d.discs, c.width, y0, y1).unwrap();
        println!("H = {h}: analytic {analytic:.6}, measured {measured:.6}");
        assert!(
            (measured - analytic).abs() < 1e-9,
            "H = {h}: measured {measured} vs {analytic}"
        );
        // The neighbouring grains touch: every disc has at least one contact.
        let z = geometric_coordination(&d, 1e-9, f64::NEG_INFINITY, f64::INFINITY);
        assert!(z > 2.0, "H = {h}: coordination {z}");
    }
}

#[test]
fn precompaction_reaches_75_percent_and_densifies() {
    let c = BallisticDeposition {
        count: 300,
        width: 24.0,
        radius: 1.0,
        capture_radius: 2.5,
        seed: 3,
    }
    .generate()
    .unwrap();
    let p = Precompaction {
        target: PrecompactTarget::Width(0.75),
        wall_speed: 0.1,
        ..Default::default()
    };
    let (out, rep) = p.run(&c).unwrap();
    assert_eq!(out.sides, Sides::Walls);
    assert!(
        (rep.widths[1] - 0.75 * rep.widths[0]).abs() < 1e-9,
        "{rep:?}"
    );
    let phi0 = c.box_solid_fraction();
    let phi1 = out.box_solid_fraction();
    println!("precompaction: {rep:?}, phi {phi0:.4} -> {phi1:.4}");
    assert!(
        phi1 > phi0 + 0.02,
        "precompaction did not densify: {phi0} -> {phi1}"
    );
}

#[test]
fn bad_parameters_are_errors_not_panics() {
    let base = BallisticDeposition {
        count: 10,
        width: 10.0,
        ..Default::default()
    };
    let cases = [
        BallisticDeposition {
            radius: -1.0,
            ..base
        },
        BallisticDeposition {
            capture_radius: 1.5,
            ..base
        },
        BallisticDeposition {
            capture_radius: f64::NAN,
            ..base
        },
        BallisticDeposition {
            width: f64::NAN,
            ..base
        },
        BallisticDeposition { count: 0, ..base },
    ];
    for c in cases {
        let e = c.generate().unwrap_err();
        assert!(matches!(e, DemError::InvalidParameter { .. }), "{e}");
        println!("{e}");
    }
    let law = ContactLaw {
        cohesion_range: -0.1,
        ..Default::default()
    };
    let e = biax_dem::World::new(
        None,
        vec![],
        law,
        WallLaw::default(),
        SolverParams::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("contact.cohesion_range"), "{e}");
    let law = ContactLaw {
        friction: f64::NAN,
        ..Default::default()
    };
    assert!(
        biax_dem::World::new(
            None,
            vec![],
            law,
            WallLaw::default(),
            SolverParams::default()
        )
        .is_err()
    );
    let s = SolverParams {
        time_step: 0.0,
        ..Default::default()
    };
    assert!(
        biax_dem::World::new(None, vec![], ContactLaw::default(), WallLaw::default(), s).is_err()
    );
    let mut w = biax_dem::World::new(
        None,
        vec![],
        ContactLaw::default(),
        WallLaw::default(),
        SolverParams::default(),
    )
    .unwrap();
    assert!(w.add_disc(0.0, 0.0, -1.0, 1.0).is_err());
    assert!(w.add_disc(f64::NAN, 0.0, 1.0, 1.0).is_err());
    let f = Fractal {
        rows: 0,
        ..Default::default()
    };
    assert!(f.generate().is_err());
    let empty = biax_dem::generators::Configuration {
        description: String::new(),
        x: vec![],
        y: vec![],
        radius: vec![],
        x_min: 0.0,
        width: 10.0,
        sides: Sides::Periodic,
        floor: 0.0,
    };
    assert!(
        empty
            .to_world(
                ContactLaw::default(),
                WallLaw::default(),
                SolverParams::default(),
                vec![]
            )
            .is_err()
    );
}
