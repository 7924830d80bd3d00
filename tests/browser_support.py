"""What the browser tests share: the markers that skip them without Debian's chromium or
playwright, chromium's flags, a real ``lemsoccer serve`` on free ports, and a small API call."""
import importlib.util
import re
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

CHROMIUM = Path("/usr/bin/chromium")
ROOT = Path(__file__).resolve().parents[1]

BROWSER_MARKS = [
    pytest.mark.browser,
    pytest.mark.skipif(not CHROMIUM.exists(), reason="needs Debian's chromium at /usr/bin/chromium "
                                                     "(apt-get install chromium)"),
    pytest.mark.skipif(importlib.util.find_spec("playwright") is None,
                       reason="needs the playwright Python package (pip install playwright; "
                              "no browser download: the test uses /usr/bin/chromium)"),
]

BROWSER_ARGS = ["--no-sandbox", "--enable-unsafe-swiftshader", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--no-first-run"]


def start_serve(run_dir, fields: int, ready: str = r"dashboard (http://\S+/)"):
    """``lemsoccer serve --autostart`` in ``run_dir``; returns (url, proc, lines) once a line
    matches ``ready`` (its group 1 is the dashboard's address). Its output keeps being read."""
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--port", "0", "--viser-port", "0",
                             "--fields", str(fields), "--run-dir", str(run_dir), "--autostart"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    url = None
    deadline = time.time() + 60
    for line in proc.stdout:
        lines.append(line)
        m = re.search(ready, line)
        if m:
            url = m.group(1)
            break
        if time.time() > deadline:
            break
    if url is None:
        proc.kill()
        pytest.fail("serve did not start:\n" + "".join(lines))
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    return url, proc, lines


def api(url: str, path: str, method: str = "GET", **kw):
    import httpx

    r = httpx.request(method, url + path.lstrip("/"), timeout=30, **kw)
    r.raise_for_status()
    return r


LAST_LINE = r"dashboard (http://\S+/)\s+<- open this"
"serve's last start-up line: everything is up."


@contextmanager
def serving(run_dir, fields: int):
    """``lemsoccer serve`` up to its last start-up line: (url, output lines); stopped after."""
    url, proc, lines = start_serve(run_dir, fields, LAST_LINE)
    try:
        yield url, lines
    finally:
        proc.terminate()
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()


@contextmanager
def chromium_browser():
    """Debian's chromium through Playwright (never a downloaded browser)."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=BROWSER_ARGS)
        try:
            yield b
        finally:
            b.close()
