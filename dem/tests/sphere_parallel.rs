//! The split 3D sweep (`solver.strips` > 1): bit-identical on any thread count for a given
//! number of strips, periodic in x or between x walls; one strip is the serial sweep; a split
//! compaction still reaches a static packing at the serial one's solid fraction.

use biax_dem::measure::StaticCriteria;
use biax_dem::sphere::bench::SphereBench;
use biax_dem::sphere::measure::box_packing;
use biax_dem::sphere::{Face, SphereWall, SphereWorld};

/// A small compacting lattice (8 × 8 × `layers` spheres under a piston), periodic in x and y
/// or, with `x_walls`, between fixed walls in x (periodic in y).
fn world(strips: u32, layers: usize, x_walls: bool) -> SphereWorld {
    let mut b = SphereBench {
        per_side: 8,
        layers,
        ..Default::default()
    };
    b.solver.strips = strips;
    let mut w = b.world().unwrap();
    if x_walls {
        let l = w.extent(0).unwrap();
        w.periodic.x = None;
        w.walls.push(SphereWall::fixed(Face::XMinus, 0.0));
        w.walls.push(SphereWall::fixed(Face::XPlus, l));
        w.validate().unwrap();
    }
    w
}

/// Run `steps` steps on a pool of `threads` threads, every split step on the team; returns
/// the state hash. Checks the thread count the steps report.
fn hash_on(threads: usize, mut w: SphereWorld, steps: u64) -> String {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        w.set_always_team(true);
        for _ in 0..steps {
            w.step().unwrap();
        }
        let strips = w.solver.strips as usize;
        let want = if strips > 1 { threads.min(strips) } else { 1 };
        assert_eq!(w.last_stats().threads, want);
        // (the first steps of the loose lattice have no contacts and need no team)
        let team = w.totals().team_steps;
        if want > 1 {
            assert!(team > steps * 9 / 10, "{team} team steps of {steps}");
        } else {
            assert_eq!(team, 0);
        }
        assert!(w.last_stats().pair_contacts > 100, "{:?}", w.last_stats());
        w.state_hash()
    })
}

fn same_bits_on_1_2_3_threads(strips: u32, x_walls: bool) -> String {
    let hashes: Vec<String> = [1, 2, 3]
        .into_iter()
        .map(|t| hash_on(t, world(strips, 4, x_walls), 300))
        .collect();
    assert!(
        hashes.iter().all(|h| h == &hashes[0]),
        "strips {strips}, x walls {x_walls}: {hashes:?}"
    );
    hashes[0].clone()
}

#[test]
fn periodic_x_same_bits_on_any_thread_count() {
    // Four strips: the wrap boundary 3 | 0 is an odd boundary; three: it has a phase of its own.
    let four = same_bits_on_1_2_3_threads(4, false);
    let three = same_bits_on_1_2_3_threads(3, false);
    assert_ne!(four, three, "the strips set the sweep order");
}

#[test]
fn x_walls_same_bits_on_any_thread_count() {
    same_bits_on_1_2_3_threads(3, true);
}

/// One strip is the serial sweep whatever the pool: the same bits as the plain serial step,
/// and the split with more strips differs from it (only in the sweep order).
#[test]
fn one_strip_is_the_serial_path() {
    let serial = {
        let mut w = world(1, 4, false);
        for _ in 0..300 {
            w.step().unwrap();
        }
        w.state_hash()
    };
    assert_eq!(hash_on(3, world(1, 4, false), 300), serial);
    assert_ne!(hash_on(2, world(4, 4, false), 300), serial);
}

/// A small compaction to rest: the split sweep reaches a static packing with the serial
/// sweep's solid fraction (within 0.01).
#[test]
fn split_compaction_reaches_the_serial_packing() {
    let mut phi = Vec::new();
    for (strips, x_walls) in [(1, false), (4, false), (1, true), (3, true)] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let (reached, f, steps) = pool.install(|| {
            let mut w = world(strips, 6, x_walls);
            let crit = StaticCriteria::scaled(1.0, 1.0, 1.0);
            let rep = w.run_until_static(&crit, 20_000).unwrap();
            let f = box_packing(&w).unwrap().solid_fraction;
            // The split piston (mass splitting) carries σ A at rest like the serial one.
            let area = w.wall_area(1).unwrap();
            let piston = w.wall_forces(1).normal_force;
            assert!(
                (piston - area).abs() < 1e-3 * area,
                "piston {piston} vs σA {area}"
            );
            (rep.reached_static, f, rep.steps)
        });
        eprintln!(
            "strips {strips}, x walls {x_walls}: static {reached} after {steps} steps, φ = {f:.4}"
        );
        assert!(reached, "strips {strips}: not static after {steps} steps");
        phi.push(f);
    }
    for (serial, split) in [(phi[0], phi[1]), (phi[2], phi[3])] {
        assert!(
            (serial - split).abs() < 0.01,
            "φ serial {serial} vs split {split}"
        );
    }
}

/// A split world saved mid-run continues bit-identically (the split is a pure function of the
/// state, rebuilt every step), here on two threads.
#[test]
fn split_save_and_restart_continue_bit_identically() {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    pool.install(|| {
        let mut a = world(4, 4, false);
        a.set_always_team(true);
        for _ in 0..150 {
            a.step().unwrap();
        }
        let mut b = SphereWorld::from_json(&a.to_json().unwrap()).unwrap();
        assert_eq!(a, b);
        for _ in 0..150 {
            a.step().unwrap();
            b.step().unwrap();
        }
        assert_eq!(a.state_hash(), b.state_hash());
        assert_eq!(a.wall_forces(1), b.wall_forces(1));
    });
}
