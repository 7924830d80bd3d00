"""Training speed inside ``lemsoccer serve`` against the headless ``lemsoccer train``, and
the API's latency while it trains.

Alternating rounds of

* headless: ``lemsoccer train --fields F --workers W --steps S --quiet --json`` for each W
  (1: one process, as serve trains; 2: the command's default), steps/s from its summary;
* serve: ``lemsoccer serve --autostart --port 0 --viser-port 0 --fields F`` (fast mode, training at
  once) with a dashboard's load on it: one viser websocket client receiving the scene,
  one server-sent-event stream, and a client asking ``--rate`` requests a second in turn
  of /api/status, /api/camera.png, /api/metrics?max_points=400, /api/settings and
  /api/qtable.npz for ``--seconds`` s (after a warm-up); steps/s from the status'
  step counter over that window, and every request's latency.

Prints machine-readable lines:

    bench_serve headless workers=W fields=F steps_per_s=X
    bench_serve serve fields=F steps_per_s=X requests=N viser_messages=M sse_events=E
    bench_serve ratio fields=F vs_workers1=R1 vs_default=R2
    bench_serve latency endpoint=E n=N p50_ms=A p95_ms=B max_ms=C
    bench_serve machine cpus=C load1=L   (before and after: other work on the machine skews both)

``LEMSOCCER_SWITCH_INTERVAL_S`` in the environment sets serve's sys.setswitchinterval.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time

ENDPOINTS = ("/api/status", "/api/camera.png", "/api/metrics?max_points=400", "/api/settings", "/api/qtable.npz")


def lemsoccer(*args: str) -> list[str]:
    return [sys.executable, "-m", "app.cli", *args]


def headless(fields: int, workers: int, steps: int) -> float | None:
    """steps/s of one headless run (None, with its error shown, if it fails)."""
    with tempfile.TemporaryDirectory() as out:
        res = subprocess.run(lemsoccer("train", "--fields", str(fields), "--workers", str(workers), "--steps",
                                       str(steps), "--quiet", "--json", "--out", out),
                             capture_output=True, text=True)
    if res.returncode != 0:
        print(f"bench_serve headless workers={workers} failed: {res.stderr.strip().splitlines()[-1:]}",
              file=sys.stderr, flush=True)
        return None
    return float(json.loads(res.stdout.strip().splitlines()[-1])["steps_per_s"])


def start_serve(fields: int, run_dir: str, env=None):
    """A serve with its checkpoints in ``run_dir`` (a fresh folder: no earlier run resumed)."""
    proc = subprocess.Popen(lemsoccer("serve", "--autostart", "--port", "0", "--viser-port", "0", "--fields", str(fields),
                                      "--run-dir", run_dir),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    dashboard, viser_url = serve_urls(proc, [], 60)
    return proc, dashboard, viser_url


def serve_urls(proc, lines: list, seconds: float) -> tuple[str, str]:
    """The dashboard's and the viser scene's addresses from serve's first lines (serve
    prints the dashboard first, then the viser scene); its output is drained afterwards."""
    deadline = time.time() + seconds
    dashboard = None
    for line in proc.stdout:
        lines.append(line)
        dashboard = dashboard or (re.search(r"dashboard (http://\S+/)", line) or [None, None])[1]
        viser = re.search(r"viser scene (http://\S+/)", line)
        if dashboard and viser:
            threading.Thread(target=lambda: [lines.append(rest) for rest in proc.stdout], daemon=True).start()
            return dashboard, viser.group(1)
        if time.time() > deadline:
            break
    proc.kill()
    raise RuntimeError("serve did not print its URLs:\n" + "".join(lines[-20:]))


def camera_hello() -> bytes:
    """What a browser sends first: its camera pose (viser counts a client as connected,
    and so the scene is updated, after its first camera message)."""
    import msgspec
    from viser import _messages

    msg = _messages.ViewerCameraMessage(wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.0, -3.0, 3.0), fov=1.0, near=0.01,
                                        far=100.0, image_height=480, image_width=640, look_at=(0.0, 0.0, 0.0),
                                        up_direction=(0.0, 0.0, 1.0))
    return msgspec.msgpack.encode(msg.as_serializable_dict())


def viser_client(url: str, stop: threading.Event, counter: list) -> None:
    import viser
    from websockets.sync.client import connect

    ws_url = url.replace("http://", "ws://")
    with connect(ws_url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None) as ws:
        ws.send(camera_hello())
        while not stop.is_set():
            try:
                ws.recv(timeout=0.5)
                counter[0] += 1
            except TimeoutError:
                continue


def sse_client(url: str, stop: threading.Event, counter: list) -> None:
    import httpx

    with httpx.Client(timeout=None) as c, c.stream("GET", url + "api/stream?interval=0.2") as r:
        for line in r.iter_lines():
            if line.startswith("event: status"):
                counter[0] += 1
            if stop.is_set():
                return


def serve_round(fields: int, seconds: float, rate: float, warmup: float) -> dict:
    import httpx

    run_dir = tempfile.TemporaryDirectory(prefix="bench-serve-")
    proc, url, viser_url = start_serve(fields, run_dir.name)
    stop = threading.Event()
    ws_count, sse_count = [0], [0]
    threads = [threading.Thread(target=viser_client, args=(viser_url, stop, ws_count), daemon=True),
               threading.Thread(target=sse_client, args=(url, stop, sse_count), daemon=True)]
    for t in threads:
        t.start()
    latencies: dict[str, list[float]] = {e: [] for e in ENDPOINTS}
    try:
        with httpx.Client(base_url=url, timeout=10.0) as c:
            time.sleep(warmup)
            s0 = c.get("/api/status").json()
            t0 = time.perf_counter()
            period = 1.0 / rate
            i = 0
            while time.perf_counter() - t0 < seconds:
                e = ENDPOINTS[i % len(ENDPOINTS)]
                q0 = time.perf_counter()
                r = c.get(e)
                latencies[e].append((time.perf_counter() - q0) * 1e3)
                r.raise_for_status()
                i += 1
                wait = t0 + i * period - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
            s1 = c.get("/api/status").json()
            t1 = time.perf_counter()
    finally:
        stop.set()
        stop_serve(proc)
        run_dir.cleanup()
    # the status' step counter is at most one snapshot period old at both ends
    return {"steps_per_s": (s1["steps"] - s0["steps"]) / (t1 - t0), "latencies": latencies,
            "requests": i, "viser_messages": ws_count[0], "sse_events": sse_count[0]}


def stop_serve(proc) -> None:
    """Ctrl-C, as a user stops it; killed if it has not stopped within 15 s."""
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(15)
    except subprocess.TimeoutExpired:
        proc.kill()


def pct(xs: list[float], p: float) -> float:
    """The p-th percentile (nearest rank) of xs; nan for no values."""
    if not xs:
        return float("nan")
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(p / 100 * (len(xs) - 1))))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--fields", type=int, default=2048)
    ap.add_argument("--seconds", type=float, default=15.0, help="measured window of each serve round")
    ap.add_argument("--warmup", type=float, default=4.0)
    ap.add_argument("--rate", type=float, default=20.0, help="API requests per second during the window")
    ap.add_argument("--steps", type=int, default=8_000_000, help="headless run length")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--workers", default="1,2", help="headless worker counts to compare with")
    args = ap.parse_args()
    os.chdir(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    workers = [int(w) for w in args.workers.split(",")]
    head: dict[int, list[float]] = {w: [] for w in workers}
    served: list[float] = []
    lat: dict[str, list[float]] = {e: [] for e in ENDPOINTS}
    print(f"bench_serve machine cpus={os.cpu_count()} load1={os.getloadavg()[0]:.2f}", flush=True)
    for _ in range(args.rounds):
        for w in workers:
            v = headless(args.fields, w, args.steps)
            if v is None:
                continue
            head[w].append(v)
            print(f"bench_serve headless workers={w} fields={args.fields} steps_per_s={v:.0f}", flush=True)
        r = serve_round(args.fields, args.seconds, args.rate, args.warmup)
        served.append(r["steps_per_s"])
        for e, xs in r["latencies"].items():
            lat[e] += xs
        print(f"bench_serve serve fields={args.fields} steps_per_s={r['steps_per_s']:.0f} requests={r['requests']} "
              f"viser_messages={r['viser_messages']} sse_events={r['sse_events']}", flush=True)
    serve_mean = statistics.mean(served)
    ratios = {w: serve_mean / statistics.mean(v) for w, v in head.items() if v}
    print(f"bench_serve ratio fields={args.fields} serve_steps_per_s={serve_mean:.0f} "
          + " ".join(f"vs_workers{w}={r:.3f}" for w, r in ratios.items())
          + (f" vs_default={ratios[2]:.3f}" if 2 in ratios else ""), flush=True)
    print(f"bench_serve machine cpus={os.cpu_count()} load1={os.getloadavg()[0]:.2f}", flush=True)
    everything = [x for xs in lat.values() for x in xs]
    for name, xs in [*lat.items(), ("all", everything)]:
        print(f"bench_serve latency endpoint={name.split('?')[0]} n={len(xs)} p50_ms={pct(xs, 50):.1f} "
              f"p95_ms={pct(xs, 95):.1f} max_ms={max(xs):.1f}", flush=True)


if __name__ == "__main__":
    main()
