#!/usr/bin/env bash
# The 3D figure's four plain deposits (its config_0 … config_3.json, copied here as rc2.json,
# rc2.5.json, rc3.json, rc4.json) at weaker loads than the figure shows: x₃ = 10⁴ and 10⁵.
# Run from the repository root after dem/figure/sweep3d/run.sh.
set -euo pipefail
cd "$(dirname "$0")"
for k in 0:rc2 1:rc2.5 2:rc3 3:rc4; do cp "../config_${k%%:*}.json" "${k#*:}.json"; done
cargo run --locked --manifest-path ../../../../Cargo.toml -- dem sweep --dim 3 \
  --config rc2.json --config rc2.5.json --config rc3.json --config rc4.json \
  --x-min 1e4 --x-max 1e5 --per-decade 1 --out-dir . 2>&1 | tee run.log
