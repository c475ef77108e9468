#!/usr/bin/env bash
# P1 in 3D (issue 18): r_capt 2.5 deposits 7 r and 14 r wide of about the same height (250 and
# 1000 spheres, seed 5), swept over x₃ = 10² … 10⁻¹, one point per decade, converged defaults.
# Writes sweep.csv, sweep.svg, sweep.png and initial_solid_fractions.md here. Run from the
# repository root.
set -euo pipefail
cd "$(dirname "$0")"
B="cargo run --locked --manifest-path ../../../../Cargo.toml --"
$B dem deposit --dim 3 --count 250 --width 7 --capture-radius 2.5 --seed 5 --out narrow.json
$B dem deposit --dim 3 --count 1000 --width 14 --capture-radius 2.5 --seed 5 --out wide.json
$B dem sweep --dim 3 --config narrow.json --config wide.json --x-min 0.1 --x-max 100 \
  --per-decade 1 --out-dir . 2>&1 | tee run.log
