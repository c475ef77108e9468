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
