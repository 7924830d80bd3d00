"""The lesson panel (static/lesson.js) in headless Chromium (Debian's) against a real
``lemsoccer serve`` in a run folder of its own: opening ``/?lesson=2`` asks before it
discards what the run learned, loads lesson 2's settings (the server's and the form's)
and shows the lesson panel with its steps and its comparison run on the learning curve;
in lesson 1, dragging the ball on the top view with the mouse places it (POST
/api/place) and the state label changes, on the server and big on the page."""
from __future__ import annotations

import json
import math
import re
import time

import pytest
from browser_support import BROWSER_MARKS, api, chromium_browser, serving

pytestmark = BROWSER_MARKS


@pytest.fixture(scope="module")
def serve(tmp_path_factory):
    with serving(tmp_path_factory.mktemp("lessons-run"), 64) as (url, _):
        yield url


@pytest.fixture(scope="module")
def browser():
    with chromium_browser() as b:
        yield b


def open_page(browser, url: str, path: str, asked: list[str]):
    """The page without the viser iframe (software WebGL would slow the test down), every
    confirm accepted and kept in ``asked``."""
    pg = browser.new_page(viewport={"width": 1280, "height": 900})

    def config(route):
        response = route.fetch()
        route.fulfill(response=response, json={**response.json(), "viser_port": None, "viser_url": None})

    pg.route("**/api/config", config)
    pg.on("dialog", lambda d: (asked.append(d.message), d.accept()))
    pg.goto(url + path)
    return pg


def wait_for(fn, timeout: float = 15.0):
    deadline = time.time() + timeout
    while time.time() < deadline:
        got = fn()
        if got:
            return got
        time.sleep(0.1)
    return fn()


def shown(v) -> str:
    """A setting as the form shows it (JavaScript's String(v))."""
    if v is None:
        return ""
    if isinstance(v, bool):
        return json.dumps(v)
    return str(v)


def test_opening_lesson_2_loads_its_settings_and_shows_the_panel(serve, browser):
    from playwright.sync_api import expect

    url = serve
    lesson = api(url, "api/lessons/2").json()
    wait_for(lambda: api(url, "api/status").json()["learner"]["steps"] > 0)  # something to lose (--autostart)
    asked: list[str] = []
    pg = open_page(browser, url, "?lesson=2", asked)
    panel = pg.locator("#lesson-panel")
    expect(panel).to_be_visible()
    expect(pg.locator("#lesson-title")).to_contain_text(lesson["title"], timeout=20_000)
    st = wait_for(lambda: (s := api(url, "api/status").json())["lesson"] == "2" and s)
    assert st and st["lesson"] == "2", "lesson 2 is not in progress"
    assert asked and "Lesson 2" in asked[0] and "saved first" in asked[0], asked  # asked before discarding
    for name, value in lesson["settings"].items():
        assert st["settings"][name] == value, (name, st["settings"][name], value)
        expect(pg.locator(f"#settings-form [name={name}]")).to_have_value(shown(value), timeout=10_000)
    assert api(url, "api/lessons/current").json()["lesson"]["id"] == "2"
    # the panel: the steps, what to see, the question with its answer hidden, the comparison runs
    expect(pg.locator("#lesson-steps li")).to_have_count(len(lesson["steps"]))
    expect(pg.locator("#lesson-see")).to_have_text(lesson["see"])
    expect(pg.locator("#lesson-question")).to_have_text(lesson["question"])
    expect(pg.locator("#lesson-answer-text")).to_be_hidden()
    pg.locator("#lesson-answer summary").click()
    expect(pg.locator("#lesson-answer-text")).to_be_visible()
    expect(pg.locator("#lesson-pill")).to_contain_text(lesson["title"])
    for c in lesson["comparisons"]:
        expect(pg.locator("#lesson-comp-table")).to_contain_text(c["label"])
        expect(pg.locator("#curve-legend")).to_contain_text(f"lesson comparison: {c['label']}", timeout=10_000)
    # a step's panel button scrolls to that panel and marks it
    goto = pg.locator("#lesson-steps button[data-goto=curve]")
    if goto.count():
        goto.first.click()
        expect(pg.locator("[data-panel=curve]")).to_have_class(re.compile(r"\bflash\b"), timeout=3_000)
    pg.close()


def test_placing_the_ball_in_lesson_1_changes_the_state_label(serve, browser):
    from playwright.sync_api import expect

    url = serve
    lesson = api(url, "api/lessons/1").json()
    assert lesson["place"], "lesson 1 lets the student place robot and ball"
    asked: list[str] = []
    pg = open_page(browser, url, "?lesson=1", asked)
    expect(pg.locator("#lesson-title")).to_contain_text(lesson["title"], timeout=20_000)
    assert wait_for(lambda: api(url, "api/status").json()["lesson"] == "1"), "lesson 1 is not in progress"
    expect(pg.locator("#topview.placing")).to_have_count(1, timeout=10_000)

    # a known start: the robot 0.6 m below the centre facing the goal, the ball 0.5 m ahead of it (in view)
    api(url, "api/place", "POST", json={"robot": [0.0, -0.6, math.pi / 2], "ball": [0.0, -0.1]})
    before = wait_for(lambda: (f := api(url, "api/status").json()["field0"])["ball_xy"][1] > -0.2 and f)
    assert before, "the API placement did not take"
    label0 = before["state_label"]
    expect(pg.locator("#lesson-state")).to_have_text(label0, timeout=10_000)

    # drag the ball with the mouse to behind the robot, on its right: out of the camera's view
    canvas = pg.locator("#topview")
    canvas.scroll_into_view_if_needed()
    box = canvas.bounding_box()
    width = pg.evaluate("() => document.getElementById('topview').width")
    scale = box["width"] / width

    def at(x, y):
        px, py = pg.evaluate(f"() => lessonPanel.toCanvas({x}, {y})")
        return box["x"] + px * scale, box["y"] + py * scale

    with pg.expect_response(lambda r: r.url.endswith("/api/place") and r.request.method == "POST") as placed:
        pg.mouse.move(*at(0.0, -0.1))
        pg.mouse.down()
        pg.mouse.move(*at(0.4, -0.6), steps=5)
        pg.mouse.move(*at(0.8, -1.2), steps=5)
        pg.mouse.up()
    assert placed.value.ok, placed.value.text()
    sent = placed.value.request.post_data_json
    assert sent["ball"] == pytest.approx([0.8, -1.2], abs=0.03)
    assert sent["robot"] == pytest.approx([0.0, -0.6, math.pi / 2], abs=0.01)  # the robot stays

    after = wait_for(lambda: (f := api(url, "api/status").json()["field0"])["state_label"] != label0 and f)
    assert after, f"the state label stayed {label0}"
    assert after["ball_xy"] == pytest.approx([0.8, -1.2], abs=0.03)
    expect(pg.locator("#lesson-state")).to_have_text(after["state_label"], timeout=10_000)
    expect(pg.locator("#lesson-message")).to_contain_text("placed")

    # an impossible placement (the ball on the robot) is refused, and the page says why
    pg.mouse.move(*at(0.8, -1.2))
    pg.mouse.down()
    pg.mouse.move(*at(0.0, -0.6), steps=5)
    pg.mouse.up()
    expect(pg.locator("#lesson-message.bad")).to_contain_text("refused", timeout=10_000)
    assert api(url, "api/status").json()["field0"]["ball_xy"] == pytest.approx([0.8, -1.2], abs=0.03)
    pg.close()
