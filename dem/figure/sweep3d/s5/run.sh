#!/bin/bash
# S5 of DEM.md in 3D at x₃ = 1 (the collapse) on a plain ballistic deposit (r_capt = 2,
# seed 1) of COUNT spheres in a WIDTH r × WIDTH r periodic box: `./run.sh 2000 20` (four times
# the 500 spheres of the 3D figure, on which S5 failed at x₃ = 1; about 7 min) and
# `./run.sh 10000 30` (the benchmark's deposit; without the seed runs, SEEDS=0). Converged
# defaults (it_max 1000, C1 1e-4, C2), then it_max × 2, Δt / 2 and the piston mass × 4: ε must
# change by < 0.005; solver seeds 2 and 3 give the scatter of the shuffle. One thread per run,
# two runs at a time; the results go to nCOUNT/ (run.log has the table).
# Run from this directory with `biax` on PATH (or BIAX=path/to/biax).
set -euo pipefail
BIAX=${BIAX:-biax}
COUNT=${1:-2000}
WIDTH=${2:-20}
SEEDS=${SEEDS:-1}
mkdir -p "n$COUNT"
cd "n$COUNT"
"$BIAX" dem deposit --dim 3 --count "$COUNT" --width "$WIDTH" --capture-radius 2 --seed 1 --out dep.json > deposit.log
run() { # name args…
  local name=$1; shift
  RAYON_NUM_THREADS=1 "$BIAX" dem compact --dim 3 --input dep.json --x 1 --strips 1 "$@" > "x1_$name.json"
}
run base &
run itmax2000 --max-iterations 2000
wait
run dthalf --dt-factor 0.01 &
run mass4 --piston-mass 1.0
wait
if [ "$SEEDS" != 0 ]; then
  run seed2 --solver-seed 2 &
  run seed3 --solver-seed 3
  wait
fi
rm -f dep.json
python3 - <<'PY'
import json
base = json.load(open("x1_base.json"))
def line(name, r):
    return (f"{name:9} ε = {r['porosity']:.5f}  Δ = {r['porosity'] - base['porosity']:+.5f}  steps {r['steps']}"
            f"  sweeps/step {r['mean_iterations']:.1f}  capped {r['capped_fraction']:.3f}  static {r['reached_static']}")
print(line("base", base))
import os
for name in ["itmax2000", "dthalf", "mass4", "seed2", "seed3"]:
    if os.path.exists(f"x1_{name}.json"):
        print(line(name, json.load(open(f"x1_{name}.json"))))
PY
