#!/usr/bin/env python3
"""A campaign over HTTP: uniaxial compaction to several target stresses, one run each.

Takes control of the rig, runs the paper's uniaxial protocol once per target stress, follows
the live stream (SSE) until each run ends, downloads each run's CSV and prints a summary
table. Needs only `requests`.

    python3 protocols/examples/campaign.py --url http://127.0.0.1:8080 \
        --token "$(cat biax-data/admin.token)" --targets 20000,40000,60000
"""

import argparse
import csv
import io
import json
import pathlib
import sys
import time

import requests

HERE = pathlib.Path(__file__).resolve().parent


def protocol_for(target_pa, speed_m_per_s):
    """The uniaxial example, compacting at `speed_m_per_s` until σx = target."""
    p = json.loads((HERE / "uniaxial_x.json").read_text())
    p["metadata"]["name"] = f"campaign: uniaxial to {target_pa / 1000:g} kPa"
    p["metadata"]["tags"] = ["campaign"]
    p["steps"] = [
        # A fresh specimen for each target: plates to the filling position, tare, fill.
        {"label": "new specimen", "new_specimen": {}},
        {"label": "approach", "approach": {"plates": ["x_minus", "x_plus"], "speed_m_per_s": 0.002, "contact_force_n": 2.0}},
        {"label": f"compact to {target_pa:g} Pa", "sample_rate_hz": 20.0,
         "compact": {"axis": "x", "drive": {"mode": "velocity", "speed_m_per_s": speed_m_per_s}},
         "until": {"stress_pa": target_pa}},
        {"label": "unload", "unload": {"axis": "x", "rate_pa_per_s": 20000.0, "to_stress_pa": 0.0}},
    ]
    return p


def fail(msg):
    print(f"campaign: {msg}", file=sys.stderr)
    sys.exit(1)


def follow(session, url, run_id, timeout_s):
    """Read the SSE stream until run `run_id` reaches a final state; return that message."""
    deadline = time.time() + timeout_s
    with session.get(f"{url}/api/v1/stream", params={"rate_hz": 1}, stream=True, timeout=timeout_s) as r:
        r.raise_for_status()
        event = None
        for raw in r.iter_lines(decode_unicode=True):
            if time.time() > deadline:
                fail(f"run {run_id} did not finish within {timeout_s} s")
            if raw.startswith("event: "):
                event = raw[len("event: "):]
            elif raw.startswith("data: ") and event == "run":
                data = json.loads(raw[len("data: "):])["data"]
                if data.get("run_id") == run_id and data.get("state") in ("done", "aborted", "faulted"):
                    return data
    fail("the stream ended")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--url", default="http://127.0.0.1:8080")
    ap.add_argument("--token", required=True)
    ap.add_argument("--targets", default="20000,40000,60000", help="target stresses σx (Pa), comma-separated")
    ap.add_argument("--speed", type=float, default=0.004, help="closing speed of the box (m/s)")
    ap.add_argument("--timeout", type=float, default=300.0, help="per run (s)")
    args = ap.parse_args()
    s = requests.Session()
    s.headers["Authorization"] = f"Bearer {args.token}"

    r = s.post(f"{args.url}/api/v1/rig/control", json={"ttl_s": 3600})
    if r.status_code != 200:
        fail(f"cannot take control: {r.status_code} {r.text}")
    s.post(f"{args.url}/api/v1/rig/tare")

    rows = []
    for target in [float(t) for t in args.targets.split(",")]:
        r = s.post(f"{args.url}/api/v1/runs", data=json.dumps(protocol_for(target, args.speed)))
        if r.status_code != 201:
            fail(f"run for {target} Pa refused: {r.status_code} {r.text}")
        run_id = r.json()["id"]
        end = follow(s, args.url, run_id, args.timeout)
        if end["state"] != "done":
            fail(f"run {run_id} ended {end['state']}: {end.get('reason')}")
        text = s.get(f"{args.url}/api/v1/runs/{run_id}/samples", params={"format": "csv"}).text
        samples = list(csv.DictReader(io.StringIO(text)))
        peak = max(samples, key=lambda row: float(row["stress_x_pa"]))
        rows.append((run_id, target, len(samples), float(samples[0]["void_ratio"]),
                     float(peak["void_ratio"]), float(peak["stress_x_pa"])))

    s.delete(f"{args.url}/api/v1/rig/control")
    print(f"{'run':>4} {'target kPa':>10} {'samples':>8} {'E start':>8} {'E at peak':>9} {'peak σx kPa':>11}")
    for run_id, target, n, e0, e1, peak in rows:
        print(f"{run_id:>4} {target / 1000:>10.1f} {n:>8} {e0:>8.4f} {e1:>9.4f} {peak / 1000:>11.2f}")
    # The physics the campaign is about: higher target, denser at the peak.
    es = [r[4] for r in rows]
    if any(b >= a for a, b in zip(es, es[1:])):
        fail(f"void ratio at the peak does not fall with the target stress: {es}")
    print("campaign: 0 failed")


if __name__ == "__main__":
    main()
