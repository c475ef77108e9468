#!/usr/bin/env python3
"""An operator's day over HTTP, as the dashboard does it: the paper's two protocols
(protocols/examples/uniaxial_x.json, then uniaxial_x_precompacted_z.json) one after the other,
with a new specimen (POST /api/v1/rig/specimen, made from the next protocol's preparation)
before each, repeated. Every run must end `done`; the summary says how long each took, what
stopped each step, and whether the control loop stalled (GET /rig's loop_health).

    python3 scripts/operator_day.py --url http://127.0.0.1:8080 --token "$(cat biax-data/admin.token)" \
        [--cycles 10] [--quick]

--quick shortens the protocols (faster compaction to 20 kPa, 1 s hold, quick unload) for the
test suite; without it the shipped files run as they are. Needs only `requests`.
"""

import argparse
import json
import pathlib
import sys
import time

import requests

EXAMPLES = pathlib.Path(__file__).resolve().parent.parent / "protocols" / "examples"
PAPER = ["uniaxial_x.json", "uniaxial_x_precompacted_z.json"]


def protocol(name, quick):
    p = json.loads((EXAMPLES / name).read_text())
    if quick:
        for s in p["steps"]:
            if "approach" in s:
                s["approach"]["speed_m_per_s"] = 0.002
            if "compact" in s:
                s["compact"]["drive"] = {"mode": "velocity", "speed_m_per_s": 0.002}
                s["until"] = {"stress_pa": 20000.0}
            if "hold" in s:
                s["hold"]["duration_s"] = 1.0
            if "unload" in s:
                s["unload"]["rate_pa_per_s"] = 20000.0
    return p


def fail(msg):
    print(f"operator-day: FAILED: {msg}", file=sys.stderr)
    sys.exit(1)


class Rig:
    def __init__(self, url, token, timeout_s):
        self.url = url.rstrip("/")
        self.s = requests.Session()
        self.s.headers["Authorization"] = f"Bearer {token}"
        self.timeout_s = timeout_s

    def get(self, path):
        r = self.s.get(self.url + path, timeout=30)
        r.raise_for_status()
        return r.json()

    def post(self, path, body=None):
        data = None if body is None else json.dumps(body)
        r = self.s.post(self.url + path, data=data, headers={"Content-Type": "application/json"}, timeout=60)
        if r.status_code >= 300:
            fail(f"POST {path} answered {r.status_code}: {r.text}")
        return r.json() if r.text else None

    def wait(self, run_id):
        """Poll the run until it ends; the rig's state and queue say why it waits meanwhile."""
        deadline = time.time() + self.timeout_s
        said = None
        while time.time() < deadline:
            run = self.get(f"/api/v1/runs/{run_id}")
            if run["state"] in ("done", "aborted", "faulted", "interrupted"):
                return run
            waiting = self.get("/api/v1/rig").get("queue_waiting")
            if waiting and waiting != said:
                print(f"  (waiting: {waiting})")
                said = waiting
            time.sleep(0.5)
        fail(f"run {run_id} did not end within {self.timeout_s} s")

    def step_reasons(self, run_id):
        ev = self.get(f"/api/v1/runs/{run_id}/events")["events"]
        return [e["message"] for e in ev if e["kind"] == "step_finished"]


def run_one(rig, label, post_path, body):
    t0 = time.time()
    # The control lease runs out (10 min by default): renewed before each request, as any
    # script that runs longer than that must.
    rig.post("/api/v1/rig/control")
    made = rig.post(post_path, body)
    run = rig.wait(made["id"])
    took = time.time() - t0
    reasons = rig.step_reasons(made["id"])
    print(f"  {label}: run {made['id']} {run['state']} in {took:.1f} s")
    for r in reasons:
        print(f"      {r}")
    if run["state"] != "done":
        fail(f"{label} (run {made['id']}) ended {run['state']}: {run.get('stop_reason')}")
    return took


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--url", required=True)
    ap.add_argument("--token", required=True)
    ap.add_argument("--cycles", type=int, default=1)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument(
        "--protocols",
        default=",".join(PAPER),
        help="comma-separated files of protocols/examples, run in this order (default: the paper's two)",
    )
    ap.add_argument("--timeout-s", type=float, default=1800.0, help="longest wait for one run")
    a = ap.parse_args()
    rig = Rig(a.url, a.token, a.timeout_s)
    rig.post("/api/v1/rig/control")
    names = [n.strip() for n in a.protocols.split(",") if n.strip()]
    protocols = [protocol(n, a.quick) for n in names]
    done = 0
    times = []
    for cycle in range(1, a.cycles + 1):
        print(f"cycle {cycle}/{a.cycles}")
        for name, p in zip(names, protocols):
            # A fresh specimen made from this protocol's preparation, then the protocol.
            times.append(run_one(rig, f"new specimen for {name}", "/api/v1/rig/specimen", p))
            times.append(run_one(rig, name, "/api/v1/runs", p))
            done += 1
    health = rig.get("/api/v1/rig")["loop_health"]
    print(
        f"operator-day: {done}/{len(names) * a.cycles} runs of {', '.join(names)} done ({a.cycles} cycle(s), "
        f"{'quick' if a.quick else 'shipped'} protocols), {sum(times):.0f} s in all; "
        f"control-loop stalls over the watchdog ({health['watchdog_s']} s): {health['stalls']}"
        + (f", the last {health['last_stall_s']:.3f} s" if health.get("last_stall_s") else "")
    )


if __name__ == "__main__":
    main()
