"""The dashboard's screenshots for docs/dashboard.md: docs/dashboard-1280.png (1280 x 720)
and docs/dashboard-800.png (800 px wide), taken in headless Chromium (Debian's
/usr/bin/chromium, driven by Playwright; no browser download) from a real
``lemsoccer serve`` in a run folder of its own (a temporary one).

What it shows: a run without a curriculum (saved when the curriculum changes), then LEM
on the goal size trained into its second stage with the saved run drawn beside it, an
evaluation of the learned table and of the one-servo baseline, and the robot in watch
mode.

    .venv/bin/python scripts/screenshots.py [--out docs] [--seconds 12]
"""
from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--enable-unsafe-swiftshader", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]


def start_serve(run_dir: str):
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--port", "0", "--viser-port", "0",
                             "--fields", "512", "--curriculum", "none", "--run-dir", run_dir, "--autostart"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    for line in proc.stdout:
        m = re.search(r"dashboard (http://\S+/)\s+<- open this", line)
        if m:
            threading.Thread(target=lambda: [None for _ in proc.stdout], daemon=True).start()
            return proc, m.group(1)
    raise RuntimeError("serve did not start")


def wait_for(fn, timeout: float, step: float = 0.5) -> bool:
    deadline = time.time() + timeout
    while time.time() < deadline:
        if fn():
            return True
        time.sleep(step)
    return False


def main() -> int:
    import httpx
    from playwright.sync_api import sync_playwright

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs"), help="folder of the two PNG files (default docs/)")
    ap.add_argument("--seconds", type=float, default=12.0, help="training without a curriculum first (default 12)")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        proc, url = start_serve(str(Path(tmp) / "run"))
        http = httpx.Client(base_url=url, timeout=30)
        try:
            time.sleep(args.seconds)
            http.put("/api/settings", json={"curriculum": "lem-goal-size"})  # the "none" run is saved
            wait_for(lambda: http.get("/api/status").json()["learner"]["stage"] >= 2, 90)
            time.sleep(4)
            http.post("/api/evaluate", json={"controller": "servo1", "episodes": 300})
            wait_for(lambda: http.get("/api/evaluate").json()["state"] != "running", 60, 0.2)
            http.post("/api/evaluate", json={"controller": "learned", "episodes": 300})
            wait_for(lambda: http.get("/api/evaluate").json()["state"] != "running", 60, 0.2)
            http.put("/api/settings", json={"mode": "watch"})  # keeps what was learned; the robot moves in real time
            saved = http.get("/api/runs").json()["runs"]
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
                for width, height, name in ((1280, 720, "dashboard-1280.png"), (800, 1280, "dashboard-800.png")):
                    page = browser.new_page(viewport={"width": width, "height": height})
                    page.on("dialog", lambda d: d.accept())
                    page.goto(url)
                    page.wait_for_selector("#connection.ok", timeout=30_000)
                    frame = page.frame_locator("#viser")
                    frame.locator("canvas").first.wait_for(state="attached", timeout=60_000)
                    for run in saved:
                        page.locator(f"#runs-table input[data-run='{run['id']}']").check()
                    time.sleep(4)
                    close = frame.locator("button.mantine-Notification-closeButton")
                    if close.count():
                        close.first.click()  # the "software WebGL" notice of a headless browser
                    time.sleep(1.5)
                    page.screenshot(path=str(out / name))
                    print(f"wrote {out / name}")
                    page.close()
                browser.close()
        finally:
            http.close()
            proc.terminate()
            proc.wait(30)
    return 0


if __name__ == "__main__":
    sys.exit(main())
