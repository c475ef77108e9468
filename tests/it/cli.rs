//! The `biax` binary as a user runs it.

use std::process::Command;

fn biax() -> Command {
    Command::new(env!("CARGO_BIN_EXE_biax"))
}

fn repo(path: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

#[test]
fn rig_check_passes_the_default_description() {
    let out = biax()
        .args(["rig", "check"])
        .arg(repo("hardware/braunschweig.toml"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("valid rig description"), "{stdout}");
    assert!(stdout.contains("3 from the paper"), "{stdout}");
}

fn check_bad(from: &str, to: &str, expect: &str) {
    let text = std::fs::read_to_string(repo("hardware/braunschweig.toml")).unwrap();
    assert!(text.contains(from));
    check_text(&text.replacen(from, to, 1), expect);
}

fn check_text(text: &str, expect: &str) {
    let dir = std::env::temp_dir().join(format!(
        "biax-rig-check-{}-{}",
        std::process::id(),
        expect.len()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad.toml");
    std::fs::write(&path, text).unwrap();
    let out = biax().args(["rig", "check"]).arg(&path).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains(expect), "expected `{expect}` in:\n{stderr}");
    assert!(stderr.contains(&path.display().to_string()), "{stderr}");
}

#[test]
fn rig_check_rejects_a_60_mm_minimum_distance() {
    check_bad(
        "min_opposite_distance_m = { value = 0.070,",
        "min_opposite_distance_m = { value = 0.060,",
        "geometry.min_opposite_distance_m = 60.0 mm is outside the tester's mechanical range [70, 130] mm",
    );
}

#[test]
fn rig_check_rejects_a_missing_load_cell() {
    let text = std::fs::read_to_string(repo("hardware/braunschweig.toml")).unwrap();
    let (start, end) = (
        text.find("[load_cells.lc3]").unwrap(),
        text.find("[control]").unwrap(),
    );
    check_text(
        &format!("{}{}", &text[..start], &text[end..]),
        "load_cells.lc3 is missing",
    );
}

#[test]
fn rig_check_rejects_a_non_invertible_calibration() {
    check_bad(
        "  [0.0, 0.0, 0.0, 0.3, 20.0],",
        "  [0.0, 0.0, 0.0, 20.0, 0.2],",
        "load_cells.lc2.calibration.matrix (calibration LC2-crosstalk-assumed) matrix is not invertible (rank 4 of 5",
    );
}

#[test]
fn rig_check_names_an_unreadable_file() {
    let out = biax()
        .args(["rig", "check", "/nonexistent/rig.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/rig.toml"));
}

#[test]
fn export_names_a_missing_run_and_data_dir() {
    let out = biax()
        .args(["export", "7", "--data-dir", "/nonexistent/biax-data"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/biax-data"));
}

#[test]
fn help_is_available_everywhere() {
    for args in [
        &["--help"][..],
        &["serve", "--help"],
        &["rig", "--help"],
        &["rig", "check", "--help"],
        &["dem", "--help"],
    ] {
        let out = biax().args(args).output().unwrap();
        assert!(out.status.success(), "{args:?}");
        assert!(
            String::from_utf8_lossy(&out.stdout).contains("Usage"),
            "{args:?}"
        );
    }
}

/// Two stored runs (radii 1 µm and 2 µm) in a fresh data directory.
fn analysis_store() -> (biax::store::synthetic::ScratchDir, Vec<i64>) {
    use biax::store::synthetic::{SampleGenerator, ScratchDir};
    use biax::store::{RunStart, RunState, RunStop, Store, WriterConfig};
    let dir = ScratchDir::new("cli-analyze").unwrap();
    let store = Store::open(dir.path()).unwrap();
    let mut ids = Vec::new();
    for (seed, diameter_m) in [(1u64, 2e-6), (2, 4e-6)] {
        let start = RunStart {
            name: format!("synthetic d = {diameter_m} m"),
            operator: "ada".into(),
            tags: vec![],
            backend: "kinematic".into(),
            software_version: "test".into(),
            protocol: serde_json::json!({ "steps": [] }),
            rig_description: serde_json::json!({}),
            calibration_ids: vec![],
            specimen: serde_json::json!({
                "powder": format!("powder {diameter_m}"), "mass_kg": 1.0,
                "particle_density_kg_per_m3": 7800.0, "median_diameter_m": diameter_m
            }),
        };
        let mut writer = store.begin_run(&start, WriterConfig::default()).unwrap();
        let mut generator = SampleGenerator::new(seed);
        for _ in 0..3000 {
            writer.push_blocking(generator.next_sample()).unwrap();
        }
        writer
            .finish(RunStop {
                state: RunState::Done,
                reason: "done".into(),
                fault: None,
            })
            .unwrap();
        ids.push(writer.run().0);
    }
    (dir, ids)
}

#[test]
fn analyze_prints_a_table_and_writes_the_figures_as_svg_and_png() {
    let (dir, ids) = analysis_store();
    let out_dir = dir.path().join("figures");
    let json_path = dir.path().join("report.json");
    let out = biax()
        .arg("analyze")
        .args(ids.iter().map(|i| i.to_string()))
        .arg("--data-dir")
        .arg(dir.path())
        .arg("--out")
        .arg(&out_dir)
        .arg("--json")
        .arg(&json_path)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains(&format!("run {}", ids[1])), "{stdout}");
    assert!(stdout.contains("collapse after rescaling"), "{stdout}");
    // The generator's E is linear in σ over a quarter decade: σ_l cannot be found, and the
    // table says so rather than printing an interval.
    assert!(
        stdout.contains("fit: none") && stdout.contains("degenerate"),
        "{stdout}"
    );
    for stem in ["fig4-left", "fig4-right", "fig5-left", "fig5-right"] {
        let svg = std::fs::read_to_string(out_dir.join(format!("{stem}.svg"))).unwrap();
        assert!(svg.starts_with("<svg"), "{stem}.svg");
        let png = std::fs::read(out_dir.join(format!("{stem}.png"))).unwrap();
        assert_eq!(&png[..4], b"\x89PNG", "{stem}.png");
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap();
    assert_eq!(report["curves"].as_array().unwrap().len(), 2);
    // r from the median diameters.
    assert_eq!(report["curves"][1]["radius_m"], 2e-6);

    // An unknown run, and a bad option, are named.
    let out = biax()
        .args(["analyze", "99", "--data-dir"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("run 99"));
    let out = biax()
        .args(["analyze", "1", "--family", "power", "--data-dir"])
        .arg(dir.path())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("family"),
        "{stderr}"
    );
}

#[test]
fn analyze_reads_a_dem_sweep_as_curves_of_porosity_against_the_cohesion_ratio() {
    use biax::analysis::synthetic::{Powder, synthetic_curve};
    // Two "simulations" with radii 1 and 2 (simulation units, F_C = 1): their ε against
    // F_C/(σ r) is written as `biax dem sweep` writes it.
    let dir = biax::store::synthetic::ScratchDir::new("cli-sweep").unwrap();
    let mut csv = String::from("series,x,stress,cohesion_force,porosity,void_ratio\n");
    for (name, radius) in [("small", 1.0), ("large", 2.0)] {
        let powder = Powder {
            radius_m: radius,
            lambda_m: 0.2 * radius,
            sigma_l_pa: 0.5,
            min_stress_pa: 0.01,
            max_stress_pa: 10.0,
            points: 40,
            noise_sd: 0.001,
            ..Powder::default()
        };
        for p in synthetic_curve(&powder, 3, name).unwrap().points {
            let x = 1.0 / (p.stress_pa * radius);
            csv.push_str(&format!(
                "{name},{x:e},{:e},1,{},{}\n",
                p.stress_pa,
                p.porosity(),
                p.void_ratio
            ));
        }
    }
    let path = dir.path().join("sweep.csv");
    std::fs::write(&path, csv).unwrap();
    let out = biax()
        .args([
            "analyze",
            "--dimension",
            "2",
            "--bandwidth-decades",
            "0.4",
            "--sweep",
        ])
        .arg(&path)
        .arg("--out")
        .arg(dir.path().join("figures"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("small") && stdout.contains("large"),
        "{stdout}"
    );
    let fig = std::fs::read_to_string(dir.path().join("figures/fig4-right.svg")).unwrap();
    assert!(
        fig.contains("Fc/(σx r)"),
        "Fig. 4's abscissa with the 2D exponent"
    );
}

#[test]
fn dem_png_rasterises_a_figure_and_names_a_missing_file() {
    let dir = crate::common::temp_dir("dem-png");
    let svg = dir.join("fig.svg");
    std::fs::write(
        &svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="120" height="80"><rect width="120" height="80" fill="white"/><text x="10" y="40" font-size="12">ε vs x</text></svg>"#,
    )
    .unwrap();
    let out = biax().args(["dem", "png"]).arg(&svg).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let png = std::fs::read(dir.join("fig.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let out = biax()
        .args(["dem", "png"])
        .arg(dir.join("missing.svg"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("missing.svg"));
}

/// A sweep that cannot reach static in its step budget says so in its table and its figure,
/// with the share of steps that stopped at the iteration cap; the figure says which porosity
/// it shows, with the parameters and the as-built level.
#[test]
fn dem_sweep_marks_runs_that_never_became_static_and_labels_its_figure() {
    let dir = crate::common::temp_dir("dem-sweep-marks");
    let deposit = dir.join("d.json");
    let out = biax()
        .args(["dem", "deposit", "--count", "100", "--width", "16", "--out"])
        .arg(&deposit)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // 400 steps: the load is still rising when the budget ends, so no run can be static.
    let out = biax()
        .args(["dem", "sweep", "--config"])
        .arg(&deposit)
        .args(["--x-min", "1", "--x-max", "10", "--per-decade", "1"])
        .args(["--max-steps", "400", "--max-iterations", "3", "--out-dir"])
        .arg(dir.join("out"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("static false"), "{stderr}");
    let csv = std::fs::read_to_string(dir.join("out/sweep.csv")).unwrap();
    let mut rows = csv.lines();
    let header: Vec<&str> = rows.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (settled, capped) = (col("reached_static"), col("capped_fraction"));
    let rows: Vec<Vec<&str>> = rows.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 2, "{csv}");
    for r in &rows {
        assert_eq!(r[settled], "false", "{csv}");
        // Three sweeps cannot converge a loaded packing: (nearly) every step is capped.
        let f: f64 = r[capped].parse().unwrap();
        assert!(f > 0.5 && f <= 1.0, "capped fraction {f} in {csv}");
    }
    // The text as a reader sees it (the SVG escapes "<").
    let svg = std::fs::read_to_string(dir.join("out/sweep.svg"))
        .unwrap()
        .replace("&lt;", "<");
    for text in [
        "not static (step budget reached)",
        "as built (before loading)",
        "box porosity",
        "it_max = 3",
        // The default criteria: C1 at 1e-4 and C2 on, both in powers of ten.
        "C1: ΔP/P < 10⁻⁴",
        "C2: Quad < 10⁻³",
    ] {
        assert!(svg.contains(text), "no {text:?} in the figure");
    }
    assert!(!svg.contains("1e-"), "e-notation in the figure");
}

/// A sweep keeps every finished point in its own file; `--resume` reuses them and runs only
/// what is missing (or broken), and the table comes out as a sweep from scratch gives it.
#[test]
fn an_interrupted_dem_sweep_resumes_from_its_finished_points() {
    let dir = crate::common::temp_dir("dem-sweep-resume");
    let deposit = dir.join("d.json");
    let out = biax()
        .args(["dem", "deposit", "--count", "60", "--width", "12", "--out"])
        .arg(&deposit)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let sweep = |resume: bool| {
        let mut c = biax();
        c.args(["dem", "sweep", "--config"])
            .arg(&deposit)
            .args(["--x-min", "1", "--x-max", "100", "--per-decade", "1"])
            .args(["--max-steps", "300", "--out-dir"])
            .arg(dir.join("out"));
        if resume {
            c.arg("--resume");
        }
        let out = c.output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr).to_string();
        assert!(out.status.success(), "{stderr}");
        let csv = std::fs::read_to_string(dir.join("out/sweep.csv")).unwrap();
        (stderr, csv)
    };
    // The table without the wall-time column (the one thing a rerun changes).
    let table = |csv: &str| -> Vec<String> {
        csv.lines()
            .map(|l| {
                let mut f: Vec<&str> = l.split(',').collect();
                f.remove(14);
                f.join(",")
            })
            .collect()
    };
    let (_, first) = sweep(false);
    let points = dir.join("out/points");
    let mut files: Vec<_> = std::fs::read_dir(&points)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    assert_eq!(files.len(), 3, "one file per point: {files:?}");
    // As a kill leaves it: one point never written, one cut short.
    std::fs::remove_file(&files[0]).unwrap();
    std::fs::write(&files[1], "{\"key\": \"").unwrap();
    let (stderr, resumed) = sweep(true);
    assert_eq!(stderr.matches("(reused: ").count(), 1, "{stderr}");
    assert!(stderr.contains("does not parse"), "{stderr}");
    assert_eq!(table(&resumed), table(&first));
    // All three are back; a resume with nothing missing runs nothing.
    let (stderr, again) = sweep(true);
    assert_eq!(stderr.matches("(reused: ").count(), 3, "{stderr}");
    assert_eq!(again, resumed, "reused points keep their wall times too");
    // Without --resume every point runs again.
    let (stderr, _) = sweep(false);
    assert!(!stderr.contains("(reused: "), "{stderr}");
}

/// One row of fractal grains has no bulk: the slab would cut a single grain. Two rows do.
#[test]
fn dem_fractal_reports_no_bulk_for_one_row_of_grains() {
    let dir = crate::common::temp_dir("dem-fractal-bulk");
    let run = |rows: &str| {
        let out = biax()
            .args([
                "dem",
                "fractal",
                "--hierarchies",
                "4",
                "--rows",
                rows,
                "--out",
            ])
            .arg(dir.join(format!("f{rows}.json")))
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let one = run("1");
    assert!(
        one.contains("no bulk:") && !one.contains(", bulk 0."),
        "{one}"
    );
    let two = run("2");
    assert!(two.contains(", bulk 0."), "{two}");
}
