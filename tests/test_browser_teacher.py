"""What a teacher does with the dashboard, in headless Chromium (Debian's) against a real
``lemsoccer serve`` in a run folder of its own: a change that would discard the learned
table asks first (dismissed: nothing changes; accepted: the run is saved and can be
downloaded); the form follows a change made through the API, sends only what was
changed and shows a refused value beside its field; hovering the Q heatmap shows a
state's Q-values; the evaluate button shows a result; /docs loads nothing from another
host; at 1280 x 720 viser's panel leaves the field clear and the whole field is in view;
at 800 px the status stays in view."""
from __future__ import annotations

import io
import re
import time
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np
import pytest
from browser_support import BROWSER_MARKS, api, chromium_browser, serving

pytestmark = BROWSER_MARKS


@pytest.fixture(scope="module")
def serve(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("teacher-run")
    with serving(run_dir, 256) as (url, lines):
        yield url, run_dir, lines


@pytest.fixture(scope="module")
def browser():
    with chromium_browser() as b:
        yield b


def without_scene(pg) -> None:
    """The page without the viser iframe: software WebGL in the same renderer would slow every
    step of a test that is not about the scene (the scene has a test of its own)."""
    def config(route):
        response = route.fetch()
        route.fulfill(response=response, json={**response.json(), "viser_port": None, "viser_url": None})

    pg.route("**/api/config", config)


@pytest.fixture(scope="module")
def learned(serve):
    """Something learned, then paused: the training does not compete with the browser."""
    url, _, _ = serve
    deadline = time.time() + 30
    while api(url, "api/status").json()["learner"]["updates"] < 2000 and time.time() < deadline:
        time.sleep(0.2)
    api(url, "api/control/pause", "POST")
    return api(url, "api/status").json()


@pytest.fixture(scope="module")
def page(serve, browser, learned):
    from playwright.sync_api import expect

    url, _, _ = serve
    pg = browser.new_page(viewport={"width": 1440, "height": 900}, accept_downloads=True)
    without_scene(pg)
    pg.goto(url)
    expect(pg.locator("#connection")).to_have_text("live", timeout=30_000)
    expect(pg.locator("#settings-fields input[name=alpha]")).to_have_count(1, timeout=10_000)
    yield pg
    pg.close()


def test_form_follows_the_server_and_shows_refusals_beside_their_fields(serve, page):
    from playwright.sync_api import expect

    url, _, _ = serve
    settings = api(url, "api/settings").json()
    names = page.eval_on_selector_all("#settings-form [name]", "els => els.map(e => e.name)")
    assert sorted(names) == sorted(settings), "one field per setting, named as the setting"

    # a change made through the API shows in the form
    api(url, "api/settings", "PUT", json={"alpha": 0.123})
    expect(page.locator("#settings-form [name=alpha]")).to_have_value("0.123", timeout=10_000)

    # "abc" for alpha: a clear message beside the field, nothing sent
    page.fill("#settings-form [name=alpha]", "abc")
    page.click("#btn-apply")
    expect(page.locator("label[data-setting=alpha] .field-error")).to_contain_text('"abc" is not a number')
    expect(page.locator("label[data-setting=alpha] .field-error")).to_contain_text("(0, 1]")
    assert api(url, "api/settings").json()["alpha"] == pytest.approx(0.123)
    page.click("#btn-revert")
    expect(page.locator("#settings-form [name=alpha]")).to_have_value("0.123")

    # a value the server refuses: its reason beside the field, which goes back to the server's value
    page.fill("#settings-form [name=gamma]", "1.5")
    page.click("#btn-apply")
    expect(page.locator("label[data-setting=gamma] .field-error")).to_contain_text("1.5 refused", timeout=10_000)
    expect(page.locator("#settings-form [name=gamma]")).to_have_value("0.8")
    assert api(url, "api/settings").json()["gamma"] == pytest.approx(0.8)

    # only the changed field is sent, and the server's own message is shown
    page.fill("#settings-form [name=dt]", "2500")
    with page.expect_request(lambda r: r.url.endswith("/api/settings") and r.method == "PUT") as req:
        page.click("#btn-apply")
    assert req.value.post_data_json == {"dt": 2500}
    expect(page.locator("#form-message")).to_contain_text("changed dt", timeout=10_000)
    assert api(url, "api/settings").json()["dt"] == 2500


def test_a_new_experiment_asks_first_and_keeps_the_run(serve, page):
    from playwright.sync_api import expect

    from core.files.qtable import load_qtable_bytes

    url, run_dir, _ = serve
    before = api(url, "api/status").json()
    assert before["learner"]["updates"] > 0
    runs_before = api(url, "api/runs").json()["runs"]
    asked: list[str] = []

    # dismissed: nothing changes
    page.once("dialog", lambda d: (asked.append(d.message), d.dismiss()))
    page.select_option("#settings-form select[name=curriculum]", "none")
    page.click("#btn-apply")
    expect(page.locator("#form-message")).to_contain_text("nothing changed", timeout=10_000)
    assert asked and "curriculum" in asked[0] and "Q-table" in asked[0] and "learning curve" in asked[0]
    assert "saved first" in asked[0]
    expect(page.locator("#settings-form select[name=curriculum]")).to_have_value("lem-goal-size")
    after = api(url, "api/status").json()
    assert after["settings"]["curriculum"] == "lem-goal-size"
    assert after["learner"]["steps"] >= before["learner"]["steps"]  # the same run
    assert api(url, "api/runs").json()["runs"] == runs_before

    # accepted: the run is saved, then the change applies, and the server says so
    page.once("dialog", lambda d: d.accept())
    page.select_option("#settings-form select[name=curriculum]", "none")
    page.click("#btn-apply")
    expect(page.locator("#form-message")).to_contain_text("changed curriculum", timeout=10_000)
    expect(page.locator("#form-message")).to_contain_text("saved as")
    assert api(url, "api/settings").json()["curriculum"] == "none"
    runs = api(url, "api/runs").json()["runs"]
    assert len(runs) == len(runs_before) + 1
    saved = runs[-1]
    assert saved["reason"] == "changed curriculum" and saved["settings"]["curriculum"] == "lem-goal-size"
    assert saved["steps"] >= before["learner"]["steps"]
    folder = Path(run_dir) / "runs" / saved["id"]
    assert {p.name for p in folder.iterdir()} >= {"qtable.npz", "metrics.csv", "settings.json"}

    # downloadable from the page
    row = page.locator(f"#runs-table tr[data-run='{saved['id']}']")
    expect(row).to_have_count(1, timeout=10_000)
    with page.expect_download() as download:
        row.get_by_text("qtable.npz").click()
    q = load_qtable_bytes(Path(download.value.path()).read_bytes())
    assert q.shape == (319, 9) and q.max() > 0
    np.testing.assert_array_equal(q, load_qtable_bytes((folder / "qtable.npz").read_bytes()))
    assert "sum_max_q" in (folder / "metrics.csv").read_text().splitlines()[0]

    # and its curve can be drawn beside the new run's
    row.locator("input[type=checkbox]").check()
    expect(page.locator("#curve-legend")).to_contain_text(saved["id"], timeout=10_000)
    expect(page.locator("#curve-title")).to_contain_text("243")  # curriculum none: no S1+S2+S3


def test_hovering_the_heatmap_shows_a_states_q_values(serve, page):
    from playwright.sync_api import expect

    from core.spaces import states as S

    page.locator("#heatmap").scroll_into_view_if_needed()
    box = page.locator("#heatmap").bounding_box()
    geom = page.evaluate("() => ({L: HEAT.L, T: HEAT.T, cw: HEAT.cw, ch: HEAT.ch, w: document.getElementById('heatmap').width})")
    scale = box["width"] / geom["w"]
    ball, goal = 4, 10  # (C,M) with the goal (C,N,Fo)
    page.mouse.move(box["x"] + (geom["L"] + (goal + 0.5) * geom["cw"]) * scale,
                    box["y"] + (geom["T"] + (ball + 0.5) * geom["ch"]) * scale)
    state = ball * 29 + goal
    info = page.locator("#heat-info")
    expect(info).to_contain_text(S.LABELS[state], timeout=5_000)
    expect(info).to_contain_text(f"state #{state}")
    assert page.locator("#heat-info .qrow > div").count() == 9
    text = info.inner_text()
    for a in ("FF", "FS", "FB", "SF", "SS", "SB", "BF", "BS", "BB"):
        assert a in text


def test_the_evaluate_button_shows_a_result(serve, page):
    from playwright.sync_api import expect

    page.select_option("#eval-controller", "learned")
    page.fill("#eval-episodes", "60")
    page.click("#btn-evaluate")
    state = page.locator("#eval-state")
    expect(state).to_contain_text("95% CI", timeout=30_000)
    expect(state).to_contain_text("mean")
    assert page.locator("#eval-table tbody tr").count() >= 1
    assert re.search(r"success \d+\.\d%", state.inner_text())


def test_docs_load_nothing_from_another_host(serve, browser):
    url, _, _ = serve
    own = urlsplit(url).netloc
    pg = browser.new_page()
    requested: list[str] = []
    pg.on("request", lambda r: requested.append(r.url))
    pg.goto(url + "docs")
    pg.wait_for_selector(".swagger-ui .opblock", timeout=30_000)
    html = api(url, "docs").text
    assert not re.search(r"https?://", html), "the /docs page names another host"
    css = api(url, "docs-assets/swagger-ui.css").text
    assert not re.search(r"url\(\s*['\"]?https?://", css)
    foreign = [u for u in requested if urlsplit(u).scheme in ("http", "https") and urlsplit(u).netloc != own]
    assert not foreign, foreign
    assert any(u.endswith("/openapi.json") for u in requested)
    pg.close()


def greenish(img: np.ndarray) -> np.ndarray:
    r, g, b = (img[..., i].astype(int) for i in range(3))
    return (g > r + 35) & (g > b + 35)


def test_the_viser_panel_leaves_the_field_clear_at_1280x720(serve, browser, learned):
    from PIL import Image

    url, _, _ = serve
    pg = browser.new_page(viewport={"width": 1280, "height": 720})
    pg.goto(url)
    frame = pg.frame_locator("#viser")
    frame.locator("canvas").first.wait_for(state="attached", timeout=60_000)
    time.sleep(2.0)  # the scene's first frames
    close = frame.locator("button.mantine-Notification-closeButton")
    if close.count():
        close.first.click()
    panel = frame.locator("[data-dock-group]").first
    panel.wait_for(state="visible", timeout=10_000)
    rect = panel.bounding_box()
    scene = pg.locator("#viser").bounding_box()
    assert scene["width"] > 0.6 * 1280 and scene["height"] > 0.75 * 720, scene  # the largest area
    # the field as it is behind the panel: hide the panel, look at the floor's pixels
    frame.locator("[data-dock-group]").first.evaluate("e => e.style.visibility = 'hidden'")
    time.sleep(0.3)
    img = np.asarray(Image.open(io.BytesIO(pg.locator("#viser").screenshot())).convert("RGB"))
    floor = greenish(img)
    assert floor.sum() > 0.15 * floor.size, "no field in view"
    x0, y0 = int(rect["x"] - scene["x"]), int(rect["y"] - scene["y"])
    x1, y1 = int(x0 + rect["width"]), int(y0 + rect["height"])
    assert floor[max(y0, 0):y1, max(x0, 0):x1].sum() == 0, "viser's panel covers part of the field"
    ys, xs = np.nonzero(floor)
    h, w = floor.shape
    assert ys.min() > 2 and xs.min() > 2 and ys.max() < h - 3 and xs.max() < w - 3, "the field is cut off"
    pg.close()


def test_at_800_px_the_status_stays_in_view(serve, browser, learned):
    url, _, _ = serve
    pg = browser.new_page(viewport={"width": 800, "height": 900})
    without_scene(pg)
    pg.goto(url)
    pg.wait_for_selector("#connection.ok", timeout=30_000)
    order = pg.eval_on_selector_all("[data-panel]", "els => els.map(e => [e.dataset.panel, e.getBoundingClientRect().top])")
    top = dict(order)
    assert set(top) >= {"scene", "camera", "q-heatmap", "curriculum", "curve", "controls", "status", "legend", "runs"}
    assert top["status"] < top["scene"] < top["camera"] < top["controls"], order
    pg.locator("[data-panel=controls]").scroll_into_view_if_needed()
    status = pg.locator("[data-panel=status]").bounding_box()
    assert 0 <= status["y"] < 50 and status["height"] < 200, status  # stuck to the top, compact
    pg.close()
