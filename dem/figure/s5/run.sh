#!/bin/bash
# S5 of DEM.md in the transition and collapse regimes, on the benchmark's 10⁴-disc plain
# ballistic deposit (r_capt = 2, 200 r wide, seed 1) at x = 10 and x = 1, with the converged
# defaults (it_max 1000, C1 1e-4, C2 Quad 1e-3): ε must change by < 0.005 when it_max is
# doubled, Δt halved or the piston mass ×4. One thread per run, two runs at a time: about
# 3 h on the shared 2-core machine (x = 10 is the slow one: about 25 min a run, 50 for Δt / 2).
# The test suite checks S5 on small samples (x = 1000 to 0.005; x = 1 to 0.02, where a few
# hundred discs scatter by ~0.01 between shuffle seeds); this is the large one.
# Run from this directory with `biax` on PATH (or BIAX=path/to/biax).
set -euo pipefail
BIAX=${BIAX:-biax}
"$BIAX" dem deposit --count 10000 --width 200 --capture-radius 2 --seed 1 --out dep.json > deposit.log
run() { # x name args…
  local x=$1 name=$2; shift 2
  "$BIAX" dem compact --input dep.json --x "$x" "$@" > "x${x}_$name.json"
}
for x in 10 1; do
  run "$x" base &
  run "$x" itmax2000 --max-iterations 2000
  wait
  run "$x" dthalf --dt-factor 0.01 &
  run "$x" mass4 --piston-mass 2.0
  wait
done
rm -f dep.json
python3 - <<'PY'
import json
for x in ["10", "1"]:
    base = json.load(open(f"x{x}_base.json"))
    print(f"x = {x}: base ε = {base['porosity']:.5f}  steps {base['steps']}  sweeps/step {base['mean_iterations']:.1f}  capped {base['capped_fraction']:.3f}  static {base['reached_static']}")
    for name in ["itmax2000", "dthalf", "mass4"]:
        r = json.load(open(f"x{x}_{name}.json"))
        print(f"  {name:9} ε = {r['porosity']:.5f}  Δ = {r['porosity'] - base['porosity']:+.5f}  steps {r['steps']}  sweeps/step {r['mean_iterations']:.1f}  capped {r['capped_fraction']:.3f}  static {r['reached_static']}")
PY
