//! 3D generators (DEM.md sections 6 and 9): ballistic deposits of spheres with a capture
//! radius, the 3D-cross fractal, the bulk slab; and bad-parameter errors. Generation only.

use std::time::Instant;

use biax_dem::DemError;
use biax_dem::generators::Sides;
use biax_dem::measure::SlabRules;
use biax_dem::sphere::generators::{SphereConfiguration, SphereDeposition, SphereFractal};

mod sphere_common;
use sphere_common::deposit;

/// Every pair of spheres whose centres are closer than `reach` (minimal image in the periodic
/// axes), with the centre distance: the spheres sorted by z, each compared with those above it
/// within `reach` in z.
fn close_pairs(c: &SphereConfiguration, reach: f64) -> Vec<(usize, usize, f64)> {
    let mut order: Vec<usize> = (0..c.len()).collect();
    order.sort_by(|&a, &b| c.z[a].total_cmp(&c.z[b]));
    let image = |d: f64, l: f64, sides: Sides| match sides {
        Sides::Periodic => d - l * (d / l).round(),
        Sides::Walls => d,
    };
    let mut out = Vec::new();
    for (a, &i) in order.iter().enumerate() {
        for &j in &order[a + 1..] {
            let dz = c.z[j] - c.z[i];
            if dz >= reach {
                break;
            }
            let dx = image(c.x[j] - c.x[i], c.lx, c.sides_x);
            let dy = image(c.y[j] - c.y[i], c.ly, c.sides_y);
            let d = (dx * dx + dy * dy + dz * dz).sqrt();
            if d < reach {
                out.push((i.min(j), i.max(j), d));
            }
        }
    }
    out
}

/// The deepest overlap of two spheres, `max(r_i + r_j − d)` over the pairs (0 if none).
fn worst_overlap(c: &SphereConfiguration) -> f64 {
    let rmax = c.radius.iter().cloned().fold(0.0, f64::max);
    close_pairs(c, 2.0 * rmax)
        .iter()
        .map(|&(i, j, d)| c.radius[i] + c.radius[j] - d)
        .fold(0.0, f64::max)
}

/// The pairs in contact: centre distance within `tol` of the sum of the radii.
fn touching_pairs(c: &SphereConfiguration, tol: f64) -> Vec<(usize, usize)> {
    let rmax = c.radius.iter().cloned().fold(0.0, f64::max);
    close_pairs(c, 2.0 * rmax + tol)
        .into_iter()
        .filter(|&(i, j, d)| (d - c.radius[i] - c.radius[j]).abs() <= tol)
        .map(|(i, j, _)| (i, j))
        .collect()
}

fn find(parent: &mut [usize], mut i: usize) -> usize {
    while parent[i] != i {
        parent[i] = parent[parent[i]];
        i = parent[i];
    }
    i
}

/// Number of connected components of the contact graph restricted to `members`, using the
/// `edges` whose both ends are members.
fn components(n: usize, members: &[usize], edges: &[(usize, usize)]) -> usize {
    let mut parent: Vec<usize> = (0..n).collect();
    let mut member = vec![false; n];
    for &m in members {
        member[m] = true;
    }
    for &(i, j) in edges {
        if member[i] && member[j] {
            let (a, b) = (find(&mut parent, i), find(&mut parent, j));
            parent[a] = b;
        }
    }
    let mut roots: Vec<usize> = members.iter().map(|&m| find(&mut parent, m)).collect();
    roots.sort_unstable();
    roots.dedup();
    roots.len()
}

/// Plain 3D ballistic deposition (stick on first contact) has a bulk solid fraction of about
/// 0.15: Lubachevsky, Privman and Roy, "Morphology of amorphous layers ballistically deposited
/// on a planar substrate", Phys. Rev. E 47, 48 (1993), arXiv cond-mat/9207014 ("the
/// space-filling fraction is about 15%"). Measured here: 0.149–0.154 over four seeds.
#[test]
fn plain_ballistic_deposit_has_solid_fraction_015() {
    let mut phis = Vec::new();
    for seed in 1..=4 {
        let t = Instant::now();
        let c = deposit(20_000, 30.0, 2.0, seed);
        let (phi, slab) = c.bulk_solid_fraction(&SlabRules::default()).unwrap();
        println!(
            "seed {seed}: bulk phi {phi:.4} in slab ({:.1}, {:.1}), box phi {:.4}, top {:.1} ({:.2} s)",
            slab.0,
            slab.1,
            c.box_solid_fraction(),
            c.top(),
            t.elapsed().as_secs_f64()
        );
        assert!(
            (0.13..=0.17).contains(&phi),
            "seed {seed}: bulk solid fraction {phi}"
        );
        phis.push(phi);
    }
    let mean = phis.iter().sum::<f64>() / phis.len() as f64;
    println!("mean bulk phi {mean:.4} (Lubachevsky, Privman and Roy 1993: about 0.15)");
    assert!((0.135..=0.165).contains(&mean), "mean {mean}: {phis:?}");
}

/// A larger capture radius gives a looser deposit (measured ~0.150, 0.105, 0.076, 0.047 for
/// r_capt 2, 2.5, 3, 4), for every seed.
#[test]
fn solid_fraction_decreases_with_capture_radius() {
    for seed in [3, 7, 11] {
        let mut last = 1.0;
        let mut row = Vec::new();
        for &rc in &[2.0, 2.5, 3.0, 4.0] {
            let c = deposit(12_000, 30.0, rc, seed);
            let (phi, _) = c.bulk_solid_fraction(&SlabRules::default()).unwrap();
            row.push(phi);
            assert!(
                phi < last - 0.01,
                "seed {seed}, r_capt {rc}: phi {phi} not below {last}"
            );
            last = phi;
        }
        println!(
            "seed {seed}: phi(r_capt 2, 2.5, 3, 4) = {:.4}, {:.4}, {:.4}, {:.4}",
            row[0], row[1], row[2], row[3]
        );
    }
}

/// No two spheres overlap, none is below the floor, and every sphere sticks to the floor or to
/// another sphere (it moved along the capture line until it touched something).
#[test]
fn deposits_do_not_overlap_and_every_sphere_touches_something() {
    for &rc in &[2.0, 2.5, 4.0] {
        for seed in [1, 2] {
            let t = Instant::now();
            let c = deposit(3000, 12.0, rc, seed);
            c.validate().unwrap();
            assert_eq!(c.len(), 3000);
            assert_eq!((c.sides_x, c.sides_y), (Sides::Periodic, Sides::Periodic));
            let worst = worst_overlap(&c);
            assert!(worst < 1e-9, "r_capt {rc}, seed {seed}: overlap {worst}");
            let lowest = (0..c.len())
                .map(|i| c.z[i] - c.radius[i])
                .fold(f64::INFINITY, f64::min);
            assert!(lowest >= c.floor - 1e-12, "below the floor: {lowest}");
            for i in 0..c.len() {
                assert!((0.0..c.lx).contains(&c.x[i]) && (0.0..c.ly).contains(&c.y[i]));
            }
            let mut supported: Vec<bool> = (0..c.len())
                .map(|i| c.z[i] - c.radius[i] - c.floor <= 1e-9)
                .collect();
            let on_floor = supported.iter().filter(|&&s| s).count();
            let pairs = touching_pairs(&c, 1e-9);
            for &(i, j) in &pairs {
                supported[i] = true;
                supported[j] = true;
            }
            let loose: Vec<usize> = (0..c.len()).filter(|&i| !supported[i]).collect();
            println!(
                "r_capt {rc}, seed {seed}: worst overlap {worst:.2e}, {on_floor} on the floor, \
                 {} contacts (z = {:.3}), {} touching nothing ({:.2} s)",
                pairs.len(),
                2.0 * pairs.len() as f64 / c.len() as f64,
                loose.len(),
                t.elapsed().as_secs_f64()
            );
            assert!(
                loose.is_empty(),
                "r_capt {rc}, seed {seed}: spheres touching nothing: {:?}",
                &loose[..loose.len().min(10)]
            );
        }
    }
    // The narrowest boxes allowed (lx = ly = 2 r_capt r): a falling sphere's path crosses half
    // the period, yet no sphere overlaps any image of another.
    for (side, rc) in [(4.0, 2.0), (5.0, 2.5), (8.0, 4.0)] {
        let c = deposit(2000, side, rc, 1);
        c.validate().unwrap();
        let worst = worst_overlap(&c);
        println!("box {side} x {side}, r_capt {rc}: worst overlap {worst:.2e}");
        assert!(worst < 1e-9, "box {side}, r_capt {rc}: overlap {worst}");
    }
}

#[test]
fn deposits_are_deterministic_and_round_trip_through_json() {
    let a = deposit(2000, 16.0, 2.5, 42);
    let b = deposit(2000, 16.0, 2.5, 42);
    assert_eq!(a, b);
    let other = deposit(2000, 16.0, 2.5, 43);
    assert_ne!(a.x, other.x);
    assert_ne!(a.z, other.z);
    let text = a.to_json().unwrap();
    let back = SphereConfiguration::from_json(&text).unwrap();
    assert_eq!(a, back);
    // And the fractal too.
    let f = SphereFractal::default().generate().unwrap();
    assert_eq!(
        f,
        SphereConfiguration::from_json(&f.to_json().unwrap()).unwrap()
    );
    // A parameter file with an unknown field is rejected.
    let p: Result<SphereDeposition, _> = serde_json::from_str(r#"{"count": 10, "lz": 3}"#);
    assert!(p.is_err());
    let p: SphereDeposition = serde_json::from_str(r#"{"count": 10, "seed": 5}"#).unwrap();
    assert_eq!((p.count, p.seed, p.capture_radius), (10, 5, 2.0));
}

#[test]
fn bad_deposit_parameters_are_errors_naming_the_field() {
    let base = SphereDeposition {
        count: 10,
        lx: 10.0,
        ly: 10.0,
        ..Default::default()
    };
    let cases = [
        (
            SphereDeposition {
                capture_radius: 1.5,
                ..base
            },
            "deposit.capture_radius",
        ),
        (
            SphereDeposition {
                capture_radius: f64::NAN,
                ..base
            },
            "deposit.capture_radius",
        ),
        (
            SphereDeposition {
                capture_radius: f64::INFINITY,
                ..base
            },
            "deposit.capture_radius",
        ),
        (SphereDeposition { count: 0, ..base }, "deposit.count"),
        // 2 r_capt r = 8 > 7.
        (
            SphereDeposition {
                lx: 7.0,
                capture_radius: 4.0,
                ..base
            },
            "deposit.lx",
        ),
        (
            SphereDeposition {
                ly: 3.9,
                capture_radius: 2.0,
                ..base
            },
            "deposit.ly",
        ),
        (
            SphereDeposition {
                lx: 8.0,
                radius: 2.5,
                capture_radius: 2.0,
                ..base
            },
            "deposit.lx",
        ),
        (
            SphereDeposition {
                lx: f64::NAN,
                ..base
            },
            "deposit.lx",
        ),
        (
            SphereDeposition {
                radius: f64::NAN,
                ..base
            },
            "deposit.radius",
        ),
        (
            SphereDeposition {
                radius: -1.0,
                ..base
            },
            "deposit.radius",
        ),
    ];
    for (c, field) in cases {
        let e = c.generate().unwrap_err();
        println!("{e}");
        assert!(matches!(e, DemError::InvalidParameter { .. }), "{e}");
        assert!(e.to_string().contains(field), "{field}: {e}");
    }
    // The boundary cases are accepted: lx = 2 r_capt r exactly, r_capt = 2 exactly.
    SphereDeposition {
        lx: 8.0,
        ly: 8.0,
        capture_radius: 4.0,
        ..base
    }
    .generate()
    .unwrap();
}

/// The 3D cross: 7^H spheres a grain, the box solid fraction (π/6)(7/27)^H exactly, no
/// overlaps, and each grain (and the whole tiling) is one connected cluster of touching spheres.
#[test]
fn fractal_has_7_pow_h_spheres_and_the_analytic_solid_fraction() {
    for h in 1..=3u32 {
        let t = Instant::now();
        let f = SphereFractal {
            hierarchies: h,
            grains_per_side: 2,
            layers: 2,
            ..Default::default()
        };
        let per_grain = 7usize.pow(h);
        assert_eq!(f.spheres_per_grain(), per_grain);
        assert_eq!(f.grain().len(), per_grain);
        let c = f.generate().unwrap();
        c.validate().unwrap();
        assert_eq!(c.len(), per_grain * 2 * 2 * 2);
        let analytic = f.analytic_solid_fraction();
        let expect = std::f64::consts::PI / 6.0 * (7.0f64 / 27.0).powi(h as i32);
        assert!((analytic - expect).abs() < 1e-15);
        let phi = c.box_solid_fraction();
        assert!(
            (phi - analytic).abs() < 1e-12,
            "H = {h}: box phi {phi} vs {analytic}"
        );
        let worst = worst_overlap(&c);
        assert!(worst < 1e-9, "H = {h}: overlap {worst}");
        let lowest = (0..c.len())
            .map(|i| c.z[i] - c.radius[i])
            .fold(f64::INFINITY, f64::min);
        assert!(
            lowest.abs() < 1e-12,
            "H = {h}: lowest sphere bottom {lowest}"
        );
        let edges = touching_pairs(&c, 1e-9);
        let all: Vec<usize> = (0..c.len()).collect();
        // Every sphere touches another, each grain (generated grain by grain) is connected on
        // its own, and the neighbouring grains touch: one cluster in all.
        let mut degree = vec![0usize; c.len()];
        for &(i, j) in &edges {
            degree[i] += 1;
            degree[j] += 1;
        }
        assert!(
            degree.iter().all(|&d| d >= 1),
            "H = {h}: an isolated sphere"
        );
        for g in 0..8 {
            let members: Vec<usize> = (g * per_grain..(g + 1) * per_grain).collect();
            assert_eq!(
                components(c.len(), &members, &edges),
                1,
                "H = {h}: grain {g} not connected"
            );
        }
        assert_eq!(components(c.len(), &all, &edges), 1, "H = {h}: tiling");
        println!(
            "H = {h}: {} spheres, box phi {phi:.6} (analytic {analytic:.6}), {} contacts, \
             worst overlap {worst:.1e} ({:.2} s)",
            c.len(),
            edges.len(),
            t.elapsed().as_secs_f64()
        );
    }
}

#[test]
fn bad_fractal_parameters_are_rejected() {
    for h in [0, 7] {
        let e = SphereFractal {
            hierarchies: h,
            ..Default::default()
        }
        .generate()
        .unwrap_err();
        println!("{e}");
        assert!(e.to_string().contains("fractal.hierarchies"), "{e}");
    }
    for f in [
        SphereFractal {
            layers: 0,
            ..Default::default()
        },
        SphereFractal {
            grains_per_side: 0,
            ..Default::default()
        },
    ] {
        let e = f.generate().unwrap_err();
        assert!(
            e.to_string().contains("fractal.grains_per_side/layers"),
            "{e}"
        );
    }
    let e = SphereFractal {
        radius: f64::NAN,
        ..Default::default()
    }
    .generate()
    .unwrap_err();
    assert!(e.to_string().contains("fractal.radius"), "{e}");
}

/// A deposit a few layers thick leaves no bulk slab between the floor margin and the rough top.
#[test]
fn thin_deposit_has_no_bulk_slab() {
    let c = deposit(200, 30.0, 2.0, 1);
    println!("thin deposit: top {:.2}", c.top());
    let e = c.bulk_slab(&SlabRules::default()).unwrap_err();
    println!("{e}");
    assert!(e.to_string().contains("too thin"), "{e}");
    let e = c.bulk_solid_fraction(&SlabRules::default()).unwrap_err();
    assert!(e.to_string().contains("too thin"), "{e}");
    // A slab from the floor to the highest top holds every sphere whole: the box's fraction.
    let c = deposit(200, 10.0, 2.0, 1);
    let phi = c.slab_solid_fraction(c.floor, c.top()).unwrap();
    assert!((phi - c.box_solid_fraction()).abs() < 1e-12);
}
