//! `biax dem … --dim 3`: the sphere generators, a compaction and a sweep as a user runs them.

use std::path::Path;
use std::process::{Command, Output};

fn biax() -> Command {
    Command::new(env!("CARGO_BIN_EXE_biax"))
}

fn ok(out: Output) -> (String, String) {
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{stdout}\n{stderr}");
    (stdout, stderr)
}

fn failed(out: Output) -> String {
    assert!(
        !out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn deposit(dir: &Path) -> std::path::PathBuf {
    let path = dir.join("d3.json");
    let (stdout, _) = ok(biax()
        .args([
            "dem", "deposit", "--dim", "3", "--count", "120", "--width", "7",
        ])
        .args(["--capture-radius", "2.5", "--out"])
        .arg(&path)
        .output()
        .unwrap());
    assert!(
        stdout.contains("120 spheres, box solid fraction 0."),
        "{stdout}"
    );
    path
}

/// The 3D fractal prints its analytic solid fraction, and its box measures the same.
#[test]
fn dem_fractal_in_3d_prints_its_analytic_solid_fraction() {
    let dir = crate::common::temp_dir("dem3-fractal");
    let (stdout, _) = ok(biax()
        .args(["dem", "fractal", "--dim", "3", "--hierarchies", "1"])
        .args(["--grains-per-row", "2", "--rows", "2", "--out"])
        .arg(dir.join("f.json"))
        .output()
        .unwrap());
    // 7 spheres a grain, 2 × 2 × 2 grains; (π/6)(7/27) = 0.13575.
    assert!(stdout.contains("56 spheres (7 per grain)"), "{stdout}");
    assert!(stdout.contains("(π/6)(7/27)^H = 0.13575"), "{stdout}");
    assert!(stdout.contains("box solid fraction 0.1357"), "{stdout}");
}

/// A deposit, one compaction and a two-point sweep in 3D; the CSV names x₃ and the twisting
/// fraction, the figure its axis Fc/(σ r²) and the torsion friction.
#[test]
fn dem_compact_and_sweep_in_3d() {
    let dir = crate::common::temp_dir("dem3-sweep");
    let d = deposit(&dir);
    let (stdout, _) = ok(biax()
        .args(["dem", "compact", "--dim", "3", "--x", "100", "--input"])
        .arg(&d)
        .output()
        .unwrap());
    let r: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(r["x"], 100.0, "{stdout}");
    assert_eq!(r["reached_static"], true, "{stdout}");
    assert!(r["twisting_fraction"].is_number(), "{stdout}");
    let (_, stderr) = ok(biax()
        .args(["dem", "sweep", "--dim", "3", "--config"])
        .arg(&d)
        .args(["--x-min", "10", "--x-max", "100", "--per-decade", "1"])
        .args(["--torsion-friction", "0.05", "--out-dir"])
        .arg(dir.join("out"))
        .output()
        .unwrap());
    assert!(stderr.contains("x₃ = 1.000e2"), "{stderr}");
    let csv = std::fs::read_to_string(dir.join("out/sweep.csv")).unwrap();
    let mut rows = csv.lines();
    let header: Vec<&str> = rows.next().unwrap().split(',').collect();
    assert_eq!(header[1], "x3", "{csv}");
    assert!(header.contains(&"twisting_fraction"), "{csv}");
    let rows: Vec<&str> = rows.collect();
    assert_eq!(rows.len(), 2, "{csv}");
    assert!(rows.iter().all(|r| r.split(',').count() == header.len()));
    let table = std::fs::read_to_string(dir.join("out/initial_solid_fractions.md")).unwrap();
    assert!(
        table.contains("| spheres |") && table.contains("| d3 | 120 |"),
        "{table}"
    );
    let svg = std::fs::read_to_string(dir.join("out/sweep.svg"))
        .unwrap()
        .replace("&lt;", "<");
    for text in [
        "Fc/(σ r²)",
        "3D contact dynamics",
        "μ_t = 0.05",
        "Σ(4/3)πr³",
    ] {
        assert!(svg.contains(text), "no {text:?} in the figure");
    }
}

/// What a user gets wrong: a 2D configuration given to a 3D compaction, a box narrower than
/// two capture radii, a dimension that does not exist, no strips.
#[test]
fn dem_3d_names_what_is_wrong() {
    let dir = crate::common::temp_dir("dem3-errors");
    let flat = dir.join("d2.json");
    ok(biax()
        .args(["dem", "deposit", "--count", "20", "--width", "10", "--out"])
        .arg(&flat)
        .output()
        .unwrap());
    let e = failed(
        biax()
            .args(["dem", "compact", "--dim", "3", "--input"])
            .arg(&flat)
            .output()
            .unwrap(),
    );
    assert!(e.contains("as a 3D (sphere) configuration"), "{e}");
    let e = failed(
        biax()
            .args(["dem", "deposit", "--dim", "3", "--width", "3", "--out"])
            .arg(dir.join("x.json"))
            .output()
            .unwrap(),
    );
    assert!(
        e.contains("deposit.lx") && e.contains("two capture radii"),
        "{e}"
    );
    let e = failed(
        biax()
            .args(["dem", "deposit", "--dim", "4"])
            .output()
            .unwrap(),
    );
    assert!(e.contains("--dim"), "{e}");
    let e = failed(
        biax()
            .args([
                "dem", "bench", "--dim", "3", "--count", "50", "--strips", "0",
            ])
            .output()
            .unwrap(),
    );
    assert!(e.contains("solver.strips"), "{e}");
    let e = failed(
        biax()
            .args(["dem", "deposit", "--depth", "9", "--out"])
            .arg(dir.join("y.json"))
            .output()
            .unwrap(),
    );
    assert!(e.contains("--depth") && e.contains("--dim 3"), "{e}");
}

/// A small 3D benchmark on one and two threads: the same state either way.
#[test]
fn dem_bench_in_3d_gives_the_same_result_on_two_threads() {
    let (stdout, _) = ok(biax()
        .args([
            "dem", "bench", "--dim", "3", "--count", "150", "--width", "8",
        ])
        .args(["--x", "10", "--max-steps", "300", "--threads", "2"])
        .output()
        .unwrap());
    assert!(
        stdout.contains("threads  1:") && stdout.contains("threads  2:"),
        "{stdout}"
    );
    assert!(stdout.contains("identical results: true"), "{stdout}");
    assert!(stdout.contains("B/sphere"), "{stdout}");
}
