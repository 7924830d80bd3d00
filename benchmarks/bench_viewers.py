"""A class watching: many live viewers on one ``lemsoccer serve`` (loopback only), for a
minute, against the same server with nobody watching.

One ``lemsoccer serve --autostart --host 127.0.0.1 --port 0 --viser-port 0 --fields F`` (a fresh run folder) trains in
fast mode, twice, from a fresh start with the same seed:

* **watched**: after ``--warmup`` s, ``--viewers`` viewers (50) for ``--seconds`` s (60),
  each doing what the dashboard page does in fast mode: one server-sent-event stream
  (``/api/stream?interval=0.2``), a fetch of ``/api/camera.png`` when the stream
  announces a new snapshot (at most one every ``--camera-every-s``, 0.4 s as the page;
  skipped while the previous one is in flight, as the page does), and a poll of
  ``/api/status`` ``--status-hz`` times a second. ``--viser-clients N`` adds N viser
  websocket clients (the 3-D scene of N pages);
* **idle**: nobody connected, timed over the same steps the watched run made in its
  window. Training speed changes as the curriculum moves on (a first try compared
  windows before and after the load in one run: the "after" was a third faster), and
  a run of a given seed passes through the same states, so equal step ranges compare
  equal work.

Training speed comes from the status' step counter over each window; memory is the
server's resident set (``/proc/PID/status`` VmRSS) sampled every second; errors are
non-200 answers, failed requests and streams that ended early. Every loop here is
bounded in time (the window) and in count (``--max-requests`` per viewer). ``--pin`` puts
the server on one CPU and the viewers on the others.

Prints machine-readable lines:

    bench_viewers machine cpus=C load1=L pin=P uvicorn_http=h11|httptools uvicorn_loop=asyncio|uvloop
    bench_viewers load viewers=V seconds=S steps=A..B steps_per_s=X requests=N sse_events=E errors=K retried=R
    bench_viewers threads window=load cores: total=T busiest=trainer,event_loop,...
    bench_viewers idle steps=A..B steps_per_s=X
    bench_viewers memory rss_mb_start=A rss_mb_max=B rss_mb_end=C rss_mb_first_half_max=D rss_mb_second_half_max=E
    bench_viewers latency endpoint=E n=N p50_ms=A p95_ms=B max_ms=C
    bench_viewers throughput idle_steps_per_s=X load_steps_per_s=Y ratio=R (target >= 0.80)
    bench_viewers client cpu_s=C  (the viewers' own CPU: they share the machine with the server)
"""
from __future__ import annotations

import argparse
import asyncio
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import threading
import time

import httpx
from bench_serve import camera_hello, lemsoccer, pct, serve_urls, stop_serve  # the same directory

HOST = "127.0.0.1"  # loopback only: this never binds or connects anywhere else


def start_serve(fields: int, run_dir: str, cpus: set[int] | None = None):
    """A fresh serve (its checkpoints in a folder of its own: never an earlier run's)."""
    pin = None if cpus is None else (lambda: os.sched_setaffinity(0, cpus))
    proc = subprocess.Popen(lemsoccer("serve", "--autostart", "--host", HOST, "--port", "0", "--viser-port", "0", "--fields",
                                      str(fields), "--run-dir", run_dir), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, preexec_fn=pin)
    lines: list[str] = []
    url, viser_url = serve_urls(proc, lines, 90)
    return proc, url, viser_url, lines


def rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def thread_cpu(pid: int) -> dict[str, float]:
    """CPU seconds of each thread of the server (/proc/PID/task)."""
    tick = os.sysconf("SC_CLK_TCK")
    out: dict[str, float] = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/stat") as fh:
                raw = fh.read()
        except FileNotFoundError:
            continue
        name = raw[raw.index("(") + 1: raw.rindex(")")]
        fields = raw[raw.rindex(")") + 2:].split()
        out[f"{name}-{tid}"] = (int(fields[11]) + int(fields[12])) / tick
    return out


def cpu_delta(a: dict[str, float], b: dict[str, float], seconds: float) -> str:
    """The server's share of a core over a window: in all, and its three busiest threads
    (the trainer, the event loop, viser's)."""
    d = sorted(((b[k] - a.get(k, 0.0)) / seconds for k in b), reverse=True)
    return f"total={sum(d):.2f} busiest=" + ",".join(f"{v:.2f}" for v in d[:3])


class Tally:
    def __init__(self):
        self.requests = 0
        self.sse_events = 0
        self.viser_messages = 0
        self.errors = 0
        self.retried = 0
        self.error_samples: list[str] = []
        self.latency_ms: dict[str, list[float]] = {"/api/status": [], "/api/camera.png": []}

    def error(self, what: str) -> None:
        self.errors += 1
        if len(self.error_samples) < 10:
            self.error_samples.append(what)


async def get(client, path: str, tally: Tally) -> None:
    t0 = time.perf_counter()
    try:
        try:
            r = await client.get(path)
        except httpx.RemoteProtocolError:  # a kept-alive connection the server closed as we reused it:
            tally.retried += 1             # a browser retries such a GET once, and so do we (counted)
            r = await client.get(path)
        if r.status_code != 200:
            tally.error(f"{path}: {r.status_code} {r.text[:120]}")
        elif path.startswith("/api/camera.png") and not r.content.startswith(b"\x89PNG"):
            tally.error(f"{path}: not a PNG")
    except Exception as exc:  # noqa: BLE001 - every failure counts as an error
        tally.error(f"{path}: {type(exc).__name__}: {exc}")
        return
    finally:
        tally.requests += 1
    tally.latency_ms[path.split("?")[0]].append((time.perf_counter() - t0) * 1e3)


async def viewer(url: str, end: float, status_hz: float, max_requests: int, tally: Tally,
                 camera_every_s: float = 0.0) -> None:
    """One dashboard page: an event stream, a camera fetch per new snapshot (at most one
    every ``camera_every_s``), status polls."""
    limits = httpx.Limits(max_connections=6, max_keepalive_connections=6)  # as a browser, per host
    async with httpx.AsyncClient(base_url=url, timeout=httpx.Timeout(10.0, read=30.0), limits=limits) as client:
        sent = [0]
        camera_busy = [False]
        camera_at = [0.0]

        async def camera(version: str) -> None:
            camera_busy[0] = True
            try:
                await get(client, f"/api/camera.png?v={version}", tally)
            finally:
                camera_busy[0] = False

        async def stream() -> None:
            tasks = set()
            try:
                async with client.stream("GET", "/api/stream?interval=0.2") as r:
                    if r.status_code != 200:
                        tally.error(f"/api/stream: {r.status_code}")
                        return
                    async for line in r.aiter_lines():
                        if time.monotonic() >= end:
                            return
                        if line.startswith("id: "):
                            tally.sse_events += 1
                            now = time.monotonic()
                            if not camera_busy[0] and sent[0] < max_requests and now >= camera_at[0]:
                                camera_at[0] = now + camera_every_s
                                sent[0] += 1
                                t = asyncio.create_task(camera(line[4:]))
                                tasks.add(t)
                                t.add_done_callback(tasks.discard)
                if time.monotonic() < end - 1.0:
                    tally.error("/api/stream ended before the window did")
            except Exception as exc:  # noqa: BLE001
                tally.error(f"/api/stream: {type(exc).__name__}: {exc}")
            finally:
                for t in list(tasks):
                    await t

        async def poll() -> None:
            period = 1.0 / status_hz
            nxt = time.monotonic()
            while time.monotonic() < end and sent[0] < max_requests:
                sent[0] += 1
                await get(client, "/api/status", tally)
                nxt += period
                await asyncio.sleep(max(0.0, nxt - time.monotonic()))

        s = asyncio.create_task(stream())
        await poll()
        await asyncio.wait_for(s, timeout=max(1.0, end - time.monotonic() + 15.0))


def viser_client(url: str, end: float, tally: Tally) -> None:
    import viser
    from websockets.sync.client import connect

    try:
        with connect(url.replace("http://", "ws://"), subprotocols=[f"viser-v{viser.__version__}"],
                     max_size=None) as ws:
            ws.send(camera_hello())
            while time.monotonic() < end:
                try:
                    ws.recv(timeout=0.5)
                    tally.viser_messages += 1
                except TimeoutError:
                    continue
    except Exception as exc:  # noqa: BLE001
        tally.error(f"viser: {type(exc).__name__}: {exc}")


def steps(url: str) -> tuple[float, int]:
    r = httpx.get(url + "api/status", timeout=10.0)
    r.raise_for_status()
    return time.perf_counter(), int(r.json()["steps"])


def load_window(url: str, viser_url: str, pid: int, args, samples: list, tally: Tally) -> tuple[float, int, int]:
    """The viewers for ``args.seconds``; returns (seconds, first step, last step)."""
    end_mono = time.monotonic() + args.seconds
    threads = [threading.Thread(target=viser_client, args=(viser_url, end_mono, tally), daemon=True)
               for _ in range(args.viser_clients)]

    async def everyone():
        return await asyncio.gather(*(viewer(url, end_mono, args.status_hz, args.max_requests, tally,
                                             args.camera_every_s)
                                      for _ in range(args.viewers)), return_exceptions=True)

    result: list = []
    runner = threading.Thread(target=lambda: result.extend(asyncio.run(everyone())), daemon=True)
    t0, s0 = steps(url)
    runner.start()
    for t in threads:
        t.start()
    while time.monotonic() < end_mono:
        samples.append((time.monotonic(), rss_mb(pid)))
        time.sleep(min(1.0, max(0.0, end_mono - time.monotonic())))
    t1, s1 = steps(url)
    runner.join(60)
    for t in threads:
        t.join(5)
    for r in result:
        if isinstance(r, BaseException):
            tally.error(f"viewer: {type(r).__name__}: {r}")
    return t1 - t0, s0, s1


def idle_over(url: str, pid: int, first: int, last: int, timeout: float, samples: list) -> float:
    """steps/s of a server nobody watches over the same stretch of training, first..last."""
    deadline = time.monotonic() + timeout
    mark = None
    while time.monotonic() < deadline:
        t, n = steps(url)
        samples.append((time.monotonic(), rss_mb(pid)))
        if mark is None and n >= first:
            mark = (t, n)
        if mark is not None and n >= last:
            return (n - mark[1]) / (t - mark[0])
        time.sleep(0.2)
    raise RuntimeError(f"the idle server did not reach step {last:,} in {timeout:.0f} s")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--viewers", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=60.0, help="the load window")
    ap.add_argument("--warmup", type=float, default=8.0, help="seconds of training before the window")
    ap.add_argument("--fields", type=int, default=2048)
    ap.add_argument("--status-hz", type=float, default=1.0, help="status polls per viewer per second")
    ap.add_argument("--camera-every-s", type=float, default=0.4,
                    help="a viewer's camera fetches at least this far apart (0.4: as the page in fast mode;"
                         " 0: every new snapshot)")
    ap.add_argument("--max-requests", type=int, default=2000, help="requests per viewer at most")
    ap.add_argument("--viser-clients", type=int, default=0, help="viser websocket clients besides the viewers")
    ap.add_argument("--pin", action="store_true",
                    help="server on CPU 0, these viewers on the other CPUs: the viewers' own work (on a class's own"
                         " machines in real life) then does not take the server's core")
    args = ap.parse_args()
    here = os.path.dirname(os.path.abspath(__file__))
    os.chdir(os.path.dirname(here))
    import importlib.util

    http = "httptools" if importlib.util.find_spec("httptools") else "h11"  # what uvicorn's "auto" takes
    loop = "uvloop" if importlib.util.find_spec("uvloop") else "asyncio"
    print(f"bench_viewers machine cpus={os.cpu_count()} load1={os.getloadavg()[0]:.2f} pin={args.pin} "
          f"uvicorn_http={http} uvicorn_loop={loop}", flush=True)
    server_cpus = None
    if args.pin:
        cpus = sorted(os.sched_getaffinity(0))
        if len(cpus) < 2:
            ap.error("--pin needs at least 2 CPUs")
        server_cpus = {cpus[0]}
        os.sched_setaffinity(0, set(cpus[1:]))
    tally = Tally()
    load_samples: list = []
    idle_samples: list = []
    lines: list[str] = []

    # 1. watched: the viewers for the window, after a warm-up
    run_dir = tempfile.mkdtemp(prefix="bench-viewers-")
    proc, url, viser_url, lines_load = start_serve(args.fields, run_dir, server_cpus)
    try:
        time.sleep(args.warmup)
        th0 = thread_cpu(proc.pid)
        cpu0 = resource.getrusage(resource.RUSAGE_SELF)
        seconds, first, last = load_window(url, viser_url, proc.pid, args, load_samples, tally)
        cpu1 = resource.getrusage(resource.RUSAGE_SELF)
        th1 = thread_cpu(proc.pid)
    finally:
        stop_serve(proc)
        shutil.rmtree(run_dir, ignore_errors=True)
    loaded = (last - first) / seconds
    lines += lines_load
    print(f"bench_viewers load viewers={args.viewers} viser_clients={args.viser_clients} seconds={seconds:.1f} "
          f"steps={first}..{last} steps_per_s={loaded:.0f} requests={tally.requests} sse_events={tally.sse_events} "
          f"viser_messages={tally.viser_messages} errors={tally.errors} retried={tally.retried}", flush=True)
    print(f"bench_viewers threads window=load cores: {cpu_delta(th0, th1, seconds)}", flush=True)

    # 2. nobody watching: a fresh server of the same seed over the same steps (training speed
    #    changes as the curriculum moves on, so the same stretch of training is compared)
    run_dir = tempfile.mkdtemp(prefix="bench-viewers-")
    proc, url, _, lines_idle = start_serve(args.fields, run_dir, server_cpus)
    try:
        th2 = thread_cpu(proc.pid)
        t2 = time.perf_counter()
        idle = idle_over(url, proc.pid, first, last, 3 * (args.warmup + seconds) + 60, idle_samples)
        th3 = thread_cpu(proc.pid)
        t3 = time.perf_counter()
    finally:
        stop_serve(proc)
        shutil.rmtree(run_dir, ignore_errors=True)
    lines += lines_idle
    print(f"bench_viewers idle steps={first}..{last} steps_per_s={idle:.0f}", flush=True)
    print(f"bench_viewers threads window=idle cores: {cpu_delta(th2, th3, t3 - t2)}", flush=True)

    rss = [m for _, m in load_samples]
    half = len(rss) // 2
    print(f"bench_viewers memory rss_mb_start={rss[0]:.0f} rss_mb_max={max(rss):.0f} rss_mb_end={rss[-1]:.0f} "
          f"rss_mb_first_half_max={max(rss[:half] or rss):.0f} rss_mb_second_half_max={max(rss[half:]):.0f} "
          f"idle_rss_mb_max={max(m for _, m in idle_samples):.0f}", flush=True)
    for name, xs in tally.latency_ms.items():
        print(f"bench_viewers latency endpoint={name} n={len(xs)} p50_ms={pct(xs, 50):.1f} p95_ms={pct(xs, 95):.1f} "
              f"max_ms={max(xs, default=float('nan')):.1f}", flush=True)
    print(f"bench_viewers throughput idle_steps_per_s={idle:.0f} load_steps_per_s={loaded:.0f} "
          f"ratio={loaded / idle:.3f} (target >= 0.80)", flush=True)
    print(f"bench_viewers client cpu_s={cpu1.ru_utime + cpu1.ru_stime - cpu0.ru_utime - cpu0.ru_stime:.1f} "
          f"over {seconds:.0f} s", flush=True)
    print(f"bench_viewers machine cpus={os.cpu_count()} load1={os.getloadavg()[0]:.2f}", flush=True)
    bad = [line for line in lines if "Traceback" in line or "error" in line.lower()]
    for line in bad[:10]:
        print(f"bench_viewers server said: {line.rstrip()}", flush=True)
    for e in tally.error_samples:
        print(f"bench_viewers error: {e}", flush=True)
    return 1 if tally.errors or bad else 0


if __name__ == "__main__":
    sys.exit(main())
