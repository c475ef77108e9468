//! Make sure the dashboard's one third-party asset (uPlot, from the npm registry, pinned by
//! web/package-lock.json) is installed before the web files are embedded, so `cargo run` stays
//! the only set-up step. Nothing is downloaded at run time.

use std::path::Path;
use std::process::Command;

fn main() {
    println!("cargo:rerun-if-changed=web/package-lock.json");
    println!("cargo:rerun-if-changed=web/node_modules/uplot/dist/uPlot.iife.min.js");
    let asset = Path::new("web/node_modules/uplot/dist/uPlot.iife.min.js");
    if asset.exists() {
        return;
    }
    let status = Command::new("npm")
        .args([
            "ci",
            "--omit=dev",
            "--no-audit",
            "--no-fund",
            "--prefix",
            "web",
        ])
        .status();
    match status {
        Ok(s) if s.success() && asset.exists() => {}
        Ok(s) => panic!(
            "installing the dashboard's uPlot with `npm ci --prefix web` failed ({s}); run it by hand and build again"
        ),
        Err(e) => panic!(
            "the dashboard needs uPlot from the npm registry, but npm could not be started ({e}): install Node.js/npm, then `npm ci --prefix web`"
        ),
    }
}
