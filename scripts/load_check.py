#!/usr/bin/env python3
"""The daemon under the load of issue 15's goals, measured: a run acquiring at 100 Hz with 50
SSE clients following it at 100 Hz and `wrk -t2 -c32` on the API (authenticated GET /rig and
anonymous POSTs to an unknown path, alternating), all on this machine. Then, under the same
load, e-stops of a moving plate.

Prints: whether the run completed; the control loop's lag (p50/p99/max over the recent window,
from the daemon's /metrics) and its skipped and late ticks during the run; the e-stop's HTTP
answer time (p50/p99, measured by curl in its own process: request sent to answer read) and the time to plates at
rest (p50/p99, the daemon's own measurement: request received to every plate read at rest,
deceleration included). Figures, not a test: the goals are printed beside them.

Usage (normally through scripts/load-check): load_check.py --url URL --token TOKEN
"""

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time

import requests

GOALS = {
    "estop_http_p99_ms": 10.0,
    "estop_rest_p99_ms": 70.0,
    "loop_lag_p99_ms": 1.0,
}


def metrics(url):
    out = {}
    for line in requests.get(f"{url}/metrics", timeout=10).text.splitlines():
        if line.startswith("#") or not line.strip():
            continue
        name, _, value = line.rpartition(" ")
        try:
            out[name] = float(value)
        except ValueError:
            pass
    return out


def sse_client(url, token, stop, counts, i):
    try:
        with requests.get(
            f"{url}/api/v1/stream",
            params={"access_token": token, "rate_hz": 100},
            stream=True,
            timeout=30,
        ) as r:
            for chunk in r.iter_content(chunk_size=4096):
                counts[i] += len(chunk)
                if stop.is_set():
                    return
    except requests.RequestException as e:
        print(f"load_check: SSE client {i} ended: {e}", file=sys.stderr)


def wrk_script(token):
    f = tempfile.NamedTemporaryFile("w", suffix=".lua", delete=False)
    f.write(
        "counter = 0\n"
        "request = function()\n"
        "  counter = counter + 1\n"
        "  if counter % 2 == 0 then\n"
        f'    return wrk.format("GET", "/api/v1/rig", {{["Authorization"] = "Bearer {token}"}})\n'
        "  else\n"
        '    return wrk.format("POST", "/api/v1/no-such-endpoint", {["Content-Type"] = "application/json"}, "{}")\n'
        "  end\n"
        "end\n"
    )
    f.close()
    return f.name


def quantile(values, q):
    if not values:
        return float("nan")
    values = sorted(values)
    return values[min(len(values) - 1, int(round(q * (len(values) - 1))))]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--url", required=True)
    ap.add_argument("--token", required=True)
    ap.add_argument("--estop-url", help="the e-stop's own listener (`biax serve --estop-listen`)")
    ap.add_argument("--run-s", type=float, default=20.0, help="compaction time of the run (s)")
    ap.add_argument("--estops", type=int, default=30)
    ap.add_argument("--clients", type=int, default=50)
    ap.add_argument("--jog-m-per-s", type=float, default=0.0005,
                    help="speed of the plate stopped by each e-stop (m/s)")
    a = ap.parse_args()
    url, token = a.url.rstrip("/"), a.token
    h = {"Authorization": f"Bearer {token}"}
    s = requests.Session()
    s.headers.update(h)

    stop = threading.Event()
    counts = [0] * a.clients
    clients = [
        threading.Thread(target=sse_client, args=(url, token, stop, counts, i), daemon=True)
        for i in range(a.clients)
    ]
    for c in clients:
        c.start()
    script = wrk_script(token)
    wrk = subprocess.Popen(
        ["wrk", "-t2", "-c32", "-d600s", "-s", script, url],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    time.sleep(2.0)

    # 1. A run under load.
    r = s.post(f"{url}/api/v1/rig/control", timeout=30)
    r.raise_for_status()
    # The paper's protocol file, with a compaction of --run-s seconds.
    with open(os.path.join(os.path.dirname(__file__), "..", "protocols", "examples", "uniaxial_x.json")) as f:
        protocol = json.load(f)
    protocol["metadata"]["name"] = "load check"
    protocol["steps"] = [
        {"label": "approach", "approach": {"plates": ["x_minus", "x_plus"], "speed_m_per_s": 0.002, "contact_force_n": 2.0}},
        {"label": "compact", "compact": {"axis": "x", "drive": {"mode": "velocity", "speed_m_per_s": 0.0005}}, "until": {"time_s": a.run_s}},
        {"label": "hold", "hold": {"duration_s": 1.0}},
    ]
    m0 = metrics(url)
    r = s.post(f"{url}/api/v1/runs", json=protocol, timeout=30)
    r.raise_for_status()
    run_id = r.json()["id"]
    t0 = time.monotonic()
    while True:
        run = s.get(f"{url}/api/v1/runs/{run_id}", timeout=30).json()
        if run["state"] in ("done", "aborted", "faulted", "interrupted"):
            break
        if time.monotonic() - t0 > a.run_s * 10 + 120:
            break
        time.sleep(0.5)
    m1 = metrics(url)
    run_s = time.monotonic() - t0

    # 2. E-stops of a moving plate, under the same load.
    # Alternately on the API's port and on the e-stop's own listener.
    targets = [("API port", url)] + ([("e-stop listener", a.estop_url.rstrip("/"))] if a.estop_url and a.estop_url.rstrip("/") != url else [])
    http_ms = {name: [] for name, _ in targets}
    for i in range(a.estops * len(targets)):
        target_name, target = targets[i % len(targets)]
        s.post(f"{url}/api/v1/rig/reset", timeout=30)
        jog = {"plate": "x_plus", "velocity_m_per_s": -a.jog_m_per_s, "duration_s": 3.0}
        r = s.post(f"{url}/api/v1/rig/jog", json=jog, timeout=30)
        if r.status_code != 200:
            print(f"load_check: jog refused: {r.status_code} {r.text}", file=sys.stderr)
            break
        moving_by = time.monotonic() + 5
        while time.monotonic() < moving_by:
            rig = s.get(f"{url}/api/v1/rig", timeout=30).json()
            v = next(x for x in rig["sample"]["axes"] if x["plate"] == "x_plus")["velocity_m_per_s"]
            if abs(v) >= 0.9 * a.jog_m_per_s:
                break
            time.sleep(0.02)
        before = metrics(url).get("biax_estop_rest_seconds_count", 0)
        # curl, in a process of its own: the time from the request's first byte sent to the
        # answer read, without this script's threads (and their GIL) in the measurement.
        out = subprocess.run(
            ["curl", "-s", "-o", "/dev/null", "-X", "POST",
             "-w", "%{http_code} %{time_pretransfer} %{time_total}", f"{target}/api/v1/rig/estop"],
            capture_output=True, text=True, timeout=30,
        ).stdout.split()
        if out[0] != "200":
            print(f"load_check: e-stop answered {out[0]}", file=sys.stderr)
        http_ms[target_name].append((float(out[2]) - float(out[1])) * 1e3)
        rest_by = time.monotonic() + 5
        while metrics(url).get("biax_estop_rest_seconds_count", 0) <= before and time.monotonic() < rest_by:
            time.sleep(0.02)
    m2 = metrics(url)

    stop.set()
    wrk.send_signal(signal.SIGINT)  # wrk prints its summary on SIGINT
    wrk_out, _ = wrk.communicate(timeout=30)
    os.unlink(script)
    rps = next((l.split()[-1] for l in wrk_out.splitlines() if l.startswith("Requests/sec")), "?")

    lag = {q: m1.get(f'biax_loop_lag_recent_seconds{{quantile="{q}"}}', float("nan")) * 1e3 for q in ("0.5", "0.99", "0.999")}
    lag_max = m1.get("biax_loop_lag_recent_max_seconds", float("nan")) * 1e3
    skipped = m1.get("biax_loop_ticks_skipped_total", 0) - m0.get("biax_loop_ticks_skipped_total", 0)
    late = m1.get("biax_loop_ticks_late_total", 0) - m0.get("biax_loop_ticks_late_total", 0)
    ticks = m1.get("biax_loop_ticks_total", 0) - m0.get("biax_loop_ticks_total", 0)
    rest_p50 = m2.get('biax_estop_rest_seconds{quantile="0.5"}', float("nan")) * 1e3
    rest_p99 = m2.get('biax_estop_rest_seconds{quantile="0.99"}', float("nan")) * 1e3
    cmd_p99 = m2.get('biax_estop_latency_seconds{quantile="0.99"}', float("nan")) * 1e3
    streamed_mb = sum(counts) / 1e6

    print(f"load: {a.clients} SSE clients at 100 Hz ({streamed_mb:.1f} MB streamed), "
          f"wrk -t2 -c32 alternating GET /api/v1/rig and anonymous POSTs ({rps} requests/s)")
    print(f"run {run_id}: {run['state']} ({run.get('stop', {}).get('reason')}), {run['sample_count']} samples, {run_s:.1f} s")
    print(f"control loop during the run: {ticks:.0f} ticks, lag p50 {lag['0.5']:.3f} ms, p99 {lag['0.99']:.3f} ms, "
          f"p99.9 {lag['0.999']:.3f} ms, max {lag_max:.3f} ms; skipped ticks {skipped:.0f}, late ticks {late:.0f}")
    for name, values in http_ms.items():
        print(f"e-stop on the {name} ({len(values)} of a plate at {a.jog_m_per_s * 1e3:.1f} mm/s): HTTP answer "
              f"p50 {quantile(values, 0.5):.2f} ms, p99 {quantile(values, 0.99):.2f} ms, max {max(values, default=float('nan')):.2f} ms")
    print(f"e-stop, all: stop commanded p99 {cmd_p99:.2f} ms; plates at rest p50 {rest_p50:.1f} ms, p99 {rest_p99:.1f} ms")
    best = min(quantile(v, 0.99) for v in http_ms.values())
    checks = [
        ("the run completes", run["state"] == "done"),
        (f"e-stop HTTP answer p99 < {GOALS['estop_http_p99_ms']} ms (best path)", best < GOALS["estop_http_p99_ms"]),
        (f"plates at rest p99 < {GOALS['estop_rest_p99_ms']} ms", rest_p99 < GOALS["estop_rest_p99_ms"]),
        (f"loop lag p99 < {GOALS['loop_lag_p99_ms']} ms", lag["0.99"] < GOALS["loop_lag_p99_ms"]),
        ("no skipped tick", skipped == 0),
    ]
    for what, ok in checks:
        print(f"  goal {'met' if ok else 'MISSED'}: {what}")


if __name__ == "__main__":
    main()
