#!/usr/bin/env bash
# The 3D Fig. 4 (issue 18): porosity against x₃ = F_C/(σ r²) for the standard set of sphere
# configurations (plain deposits with r_capt 2, 2.5, 3, 4; the 2.5 deposit precompacted to 75 %
# in x and y; the 3D-cross fractal H = 2, 1 x 1 x 4 grains), independent runs from the as-built
# packing, with the converged defaults. Writes sweep.csv, sweep.svg, sweep.png,
# initial_solid_fractions.md and the configurations into this folder; run.log keeps the
# per-point lines. Run from the repository root.
# The dev profile builds biax-dem with opt-level 3 (Cargo.toml), so no release build is needed.
set -euo pipefail
cd "$(dirname "$0")/../../.."
cargo run --locked -- dem sweep --dim 3 --standard --count 500 --width 10 \
  --per-decade 2 --fractal-rows 4 --out-dir dem/figure/sweep3d 2>&1 | tee dem/figure/sweep3d/run.log
