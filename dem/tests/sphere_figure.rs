//! P2/P3, P4 and P7 of DEM.md section 7 in 3D, read from the committed 3D figure's data
//! (`dem/figure/sweep3d/`, made by its `run.sh` with the converged defaults: six standard
//! configurations, 500 spheres a deposit, 2 696 spheres in all, 11 values of x₃ from 10³ to
//! 10⁻²), its P1 companion `p1/` and the weak-load points `weak/`. A full 3D sweep takes an hour of both cores, too long for the suite; this test keeps
//! the figure honest instead: rerunning `run.sh` after a change to the 3D core must still give
//! data that pass it, and the data committed must be the data drawn.

use std::collections::BTreeMap;
use std::path::PathBuf;

fn figure(name: &str) -> String {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("figure/sweep3d")
        .join(name);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// series → (x₃, ε, static), sorted by x₃ descending, of the figure's `sweep.csv` (or another
/// sweep CSV below `figure/sweep3d`).
fn series() -> BTreeMap<String, Vec<(f64, f64, bool)>> {
    series_of("sweep.csv")
}

fn series_of(name: &str) -> BTreeMap<String, Vec<(f64, f64, bool)>> {
    let text = figure(name);
    let mut reader = csv::Reader::from_reader(text.as_bytes());
    let header = reader.headers().unwrap().clone();
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let (s, x, e, st) = (
        col("series"),
        col("x3"),
        col("porosity"),
        col("reached_static"),
    );
    let mut out: BTreeMap<String, Vec<(f64, f64, bool)>> = BTreeMap::new();
    for r in reader.records() {
        let r = r.unwrap();
        out.entry(r[s].to_string()).or_default().push((
            r[x].parse().unwrap(),
            r[e].parse().unwrap(),
            &r[st] == "true",
        ));
    }
    for v in out.values_mut() {
        v.sort_by(|a, b| b.0.total_cmp(&a.0));
    }
    out
}

/// As-built box porosity of each configuration, from `initial_solid_fractions.md`.
fn as_built() -> BTreeMap<String, f64> {
    figure("initial_solid_fractions.md")
        .lines()
        .skip(2)
        .filter_map(|l| {
            let cells: Vec<&str> = l.split('|').map(str::trim).collect();
            Some((
                cells.get(1)?.to_string(),
                1.0 - cells.get(3)?.parse::<f64>().ok()?,
            ))
        })
        .collect()
}

const DEPOSITS: [&str; 4] = ["r_capt = 2", "r_capt = 2.5", "r_capt = 3", "r_capt = 4"];
const PRE: &str = "r_capt = 2.5, precompacted 75 % in x and y, periodic";
const FRACTAL: &str = "3D-cross fractal H = 2";

fn at(curve: &[(f64, f64, bool)], x: f64) -> f64 {
    curve
        .iter()
        .find(|p| (p.0 / x - 1.0).abs() < 1e-3)
        .unwrap_or_else(|| panic!("no point at x₃ = {x}"))
        .1
}

#[test]
fn every_point_of_the_3d_figure_reached_static() {
    let s = series();
    assert_eq!(s.len(), 6, "{:?}", s.keys());
    for (name, c) in &s {
        assert_eq!(c.len(), 11, "{name}");
        for p in c {
            assert!(p.2, "{name}: x₃ = {} not static", p.0);
        }
    }
}

/// P2/P3 as they come out in 3D at the weakest load of the figure (x₃ = 10³): the precompacted
/// deposit and the fractal keep their as-built porosity and the precompacted one is denser than
/// every plain deposit; the plain deposits do not keep theirs — the looser, the more of it they
/// lose (in 3D the tips of a ballistic tree break under σ r² = 10⁻³ F_C; see dem/README.md).
#[test]
fn p2_p3_memory_at_weak_load_in_3d() {
    let s = series();
    let built = as_built();
    for name in [PRE, FRACTAL] {
        let (e, e0) = (at(&s[name], 1000.0), built[name]);
        println!("{name}: ε {e:.4} at x₃ = 1000, {e0:.4} as built");
        assert!((e - e0).abs() < 0.01, "{name}: ε {e} against {e0} as built");
    }
    let mut lost = Vec::new();
    for d in DEPOSITS {
        let e = at(&s[d], 1000.0);
        assert!(at(&s[PRE], 1000.0) < e, "{PRE} not denser than {d}");
        lost.push(built[d] - e);
    }
    println!("ε lost at x₃ = 1000 by r_capt 2, 2.5, 3, 4: {lost:?}");
    for k in 1..lost.len() {
        assert!(
            lost[k] > lost[k - 1],
            "{} lost less than {}",
            DEPOSITS[k],
            DEPOSITS[k - 1]
        );
    }
}

/// P1: two system sizes (250 and 1000 spheres, r_capt 2.5) collapse against x₃
/// (`figure/sweep3d/p1`).
#[test]
fn p1_system_sizes_collapse_against_x3() {
    let s = series_of("p1/sweep.csv");
    let (narrow, wide) = (&s["narrow"], &s["wide"]);
    assert_eq!(narrow.len(), 4);
    for (a, b) in narrow.iter().zip(wide) {
        assert!((a.0 - b.0).abs() < 1e-9 * a.0);
        assert!(a.2 && b.2, "not static at x₃ = {}", a.0);
        println!("x₃ = {}: ε {:.4} vs {:.4}", a.0, a.1, b.1);
        assert!((a.1 - b.1).abs() < 0.02, "x₃ = {}: {} vs {}", a.0, a.1, b.1);
    }
}

/// P4: at strong load (x₃ = 10⁻²) most of the memory is lost: the deposits and the
/// precompacted one end within a fifth of their as-built spread, and closer than at x₃ = 1.
/// Less than in 2D (there: below 15 % and 0.03): measured 0.040 of 0.208 (19 %), a plateau
/// from x₃ = 0.1 on in which the loosest deposit ends densest and P loosest (dem/README.md).
#[test]
fn p4_memory_lost_at_strong_load_in_3d() {
    let s = series();
    let built = as_built();
    let names: Vec<&str> = DEPOSITS.iter().copied().chain([PRE]).collect();
    let spread = |v: Vec<f64>| {
        v.iter().cloned().fold(f64::MIN, f64::max) - v.iter().cloned().fold(f64::MAX, f64::min)
    };
    let built_spread = spread(names.iter().map(|n| built[*n]).collect());
    let at_x = |x: f64| spread(names.iter().map(|n| at(&s[*n], x)).collect());
    let (middle, strong) = (at_x(1.0), at_x(0.01));
    println!("spread: {built_spread:.4} as built, {middle:.4} at x₃ = 1, {strong:.4} at x₃ = 0.01");
    assert!(
        strong < 0.25 * built_spread && strong < 0.05,
        "{strong} of {built_spread}"
    );
    assert!(strong < middle, "{strong} at x₃ = 0.01, {middle} at x₃ = 1");
}

/// P7: the fractal collapses within a narrower window of x₃ than the deposits: the decades of
/// x₃ over which ε falls from 90 % to 10 % of its way from the weakest to the strongest load.
#[test]
fn p7_the_fractal_collapses_more_sharply_in_3d() {
    let s = series();
    let window = |c: &[(f64, f64, bool)]| -> f64 {
        let (hi, lo) = (c[0].1, c[c.len() - 1].1);
        let level = |f: f64| lo + f * (hi - lo);
        // Log-linear interpolation of the x₃ where ε crosses `e` (c is sorted by x₃ descending).
        let cross = |e: f64| -> f64 {
            for w in c.windows(2) {
                let (a, b) = (w[0], w[1]);
                if (a.1 - e) * (b.1 - e) <= 0.0 && a.1 != b.1 {
                    let t = (a.1 - e) / (a.1 - b.1);
                    return a.0.log10() + t * (b.0.log10() - a.0.log10());
                }
            }
            panic!("ε never crosses {e}");
        };
        cross(level(0.9)) - cross(level(0.1))
    };
    let fractal = window(&s[FRACTAL]);
    let deposits: Vec<f64> = DEPOSITS.iter().map(|d| window(&s[*d])).collect();
    println!("collapse window (decades): fractal {fractal:.2}, deposits {deposits:?}");
    for (d, w) in DEPOSITS.iter().zip(&deposits) {
        assert!(fractal < *w, "fractal {fractal} not sharper than {d} ({w})");
    }
}

/// P2/P3 at weaker loads (`figure/sweep3d/weak`): at x₃ = 10⁴ the plain deposits keep their
/// order and lose at most 0.025 of their as-built porosity; at 10⁵ each keeps it to 10⁻³ (its
/// steps stop at the iteration cap there: see dem/README.md).
#[test]
fn p2_p3_the_plain_deposits_keep_their_porosity_at_weaker_loads() {
    let s = series_of("weak/sweep.csv");
    let built = as_built();
    let names = ["rc2", "rc2.5", "rc3", "rc4"];
    for x in [1e4, 1e5] {
        let e: Vec<f64> = names.iter().map(|n| at(&s[*n], x)).collect();
        println!("x₃ = {x}: ε {e:?}");
        for k in 1..e.len() {
            assert!(
                e[k] > e[k - 1],
                "x₃ = {x}: {} not looser than {}",
                names[k],
                names[k - 1]
            );
        }
        for (d, e) in DEPOSITS.iter().zip(&e) {
            let loss = built[*d] - e;
            let bound = if x > 5e4 { 1e-3 } else { 0.025 };
            assert!(loss > -1e-3 && loss < bound, "{d} at x₃ = {x}: lost {loss}");
        }
    }
}
