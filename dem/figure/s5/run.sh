#!/bin/bash
# S5 of DEM.md in the collapse regime, on the benchmark's 10⁴-disc plain ballistic deposit at
# x = 1 (about 9 min on 2 cores): ε must change by < 0.005 when it_max is doubled, Δt halved or
# the piston mass ×4. The test suite checks S5 on small samples (x = 1000 to 0.005; x = 1 to
# 0.02, where a few hundred discs scatter by ~0.01 between shuffle seeds); this is the large one.
# Run from this directory with `biax` on PATH (or BIAX=path/to/biax).
set -euo pipefail
BIAX=${BIAX:-biax}
"$BIAX" dem deposit --count 10000 --width 200 --capture-radius 2 --seed 1 --out dep.json > deposit.log
for v in "base:" "itmax200:--max-iterations 200" "dthalf:--dt-factor 0.01" "mass4:--piston-mass 2.0"; do
  name=${v%%:*}; args=${v#*:}
  # shellcheck disable=SC2086
  "$BIAX" dem compact --input dep.json --x 1 --strips 4 $args > "$name.json"
done
rm -f dep.json
python3 - <<'PY'
import json
base = json.load(open("base.json"))["porosity"]
print(f"base ε = {base:.5f}")
for name in ["itmax200", "dthalf", "mass4"]:
    r = json.load(open(f"{name}.json"))
    print(f"{name:9} ε = {r['porosity']:.5f}  Δ = {r['porosity'] - base:+.5f}  steps {r['steps']}  static {r['reached_static']}")
PY
