"""End to end in a real browser: the real ``lemsoccer serve`` on free ports, the dashboard
in headless Chromium (Debian's, software WebGL). It shows the 3-D scene (a canvas in
the viser iframe, its panel minimised out of the field's way) and the camera image; pause and step move the tick by exactly one; a
setting changes through the form; the Q-table downloads and loads with numpy; a
screenshot mid-training is taken (into the test's folder, or to the path in
LEMSOCCER_SCREENSHOT, e.g. /tmp/dashboard.png; the docs screenshots come from scripts/screenshots.py); Ctrl-C stops
everything cleanly. serve runs in a folder of its own, so no earlier run is resumed."""
from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from browser_support import BROWSER_ARGS, BROWSER_MARKS, CHROMIUM, api, start_serve

pytestmark = BROWSER_MARKS


@pytest.fixture(scope="module")
def serve(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("serve-run")
    url, proc, lines = start_serve(run_dir, 1024)
    yield url, proc, lines
    if proc.poll() is None:
        proc.kill()


def test_dashboard_end_to_end(serve, tmp_path):
    from playwright.sync_api import expect, sync_playwright

    from core.files.qtable import load_qtable_bytes
    from core.spaces import states as S

    url, proc, lines = serve
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=BROWSER_ARGS)
        page = browser.new_page(viewport={"width": 1600, "height": 1000}, accept_downloads=True)
        page.goto(url)
        expect(page.locator("#connection")).to_have_text("live", timeout=30_000)

        # the 3-D scene: viser's canvas inside the iframe, and its panel (minimised to its title bar)
        scene = page.frame_locator("#viser")
        scene.locator("canvas").first.wait_for(state="attached", timeout=60_000)
        expect(scene.get_by_text("LEM soccer: scene").first).to_be_visible(timeout=60_000)
        # the camera image has loaded
        page.wait_for_function("document.getElementById('camera').naturalWidth >= 80", timeout=30_000)

        # pause, then one step: the tick moves by exactly one
        page.click("#btn-pause")
        expect(page.locator("#s-run")).to_have_text("paused", timeout=10_000)
        tick = api(url, "api/status").json()["tick"]
        expect(page.locator("#s-tick")).to_have_text(f"{tick:,}", timeout=10_000)
        page.select_option("#step-unit", "primitive")
        page.click("#btn-step")
        expect(page.locator("#s-tick")).to_have_text(f"{tick + 1:,}", timeout=10_000)
        assert api(url, "api/status").json()["tick"] == tick + 1

        # change a setting through the form
        page.fill("#settings-form input[name=alpha]", "0.1")
        page.click("#btn-apply")
        expect(page.locator("#message")).to_contain_text("settings applied", timeout=10_000)
        assert api(url, "api/settings").json()["alpha"] == pytest.approx(0.1)
        # and a refused one: nothing changes
        page.fill("#settings-form input[name=gamma]", "1.5")
        page.click("#btn-apply")
        expect(page.locator("#message")).to_contain_text("refused", timeout=10_000)
        assert api(url, "api/settings").json()["gamma"] == pytest.approx(0.8)

        # download the Q-table and load it with numpy
        with page.expect_download() as download:
            page.click("#dl-npz")
        path = tmp_path / "qtable.npz"
        download.value.save_as(path)
        with np.load(path, allow_pickle=False) as z:
            assert z["q"].shape == (319, 9)
        load_qtable_bytes(path.read_bytes())

        # mid-training screenshot: go on learning in watch mode (what was learned is kept),
        # chosen through the form, at a moment when the robot sees ball and goal
        page.click("#btn-resume")
        expect(page.locator("#s-run")).to_have_text("running", timeout=10_000)
        deadline = time.time() + 45
        while api(url, "api/status").json()["learner"]["stage"] < 2 and time.time() < deadline:
            time.sleep(0.5)  # a learning curve with a LEM shift on it
        page.fill("#settings-form input[name=gamma]", "0.8")
        page.select_option("#settings-form select[name=mode]", "watch")
        page.click("#btn-apply")
        expect(page.locator("#s-mode")).to_have_text("watch", timeout=10_000)
        close = scene.locator("button.mantine-Notification-closeButton")
        if close.count():
            close.first.click()  # the "software WebGL" notice would cover the field
        deadline = time.time() + 90
        while time.time() < deadline:
            state = api(url, "api/status").json()["field0"]["state"]
            if S.ball_visible(state) and S.goal_visible(state):
                paused = api(url, "api/control/pause", "POST").json()
                if S.ball_visible(paused["field0"]["state"]) and S.goal_visible(paused["field0"]["state"]):
                    break
                api(url, "api/control/resume", "POST")
            time.sleep(0.05)
        version = api(url, "api/status").json()["version"]
        page.wait_for_function(f"document.getElementById('camera').src.includes('v={version}')", timeout=10_000)
        time.sleep(0.5)  # the viser frame of the same snapshot
        page.click("#btn-resume")  # and take the picture at once, before the robot has turned away
        expect(page.locator("#s-run")).to_have_text("running", timeout=10_000)
        shot = Path(os.environ.get("LEMSOCCER_SCREENSHOT") or tmp_path / "dashboard.png")
        shot.parent.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(shot))
        assert shot.stat().st_size > 10_000  # a picture, not an empty page
        expect(scene.get_by_text("LEM soccer: scene").first).to_be_visible(timeout=10_000)
        browser.close()

    # Ctrl-C: all three stop, exit code 0
    proc.send_signal(signal.SIGINT)
    assert proc.wait(30) == 0, "".join(lines)
    time.sleep(0.2)
    assert any("stopped" in line for line in lines), "".join(lines)
