"""The lessons API with TestClient: listing and reading lessons, starting one (the run
before is saved first, the lesson's settings and comparison runs are loaded, idle at step
0), comparison runs trained with the learner's budget and overlaid, evaluations of a
comparison run's table with trajectories, ending a lesson (its comparison runs saved),
placing robot and ball on the watched field, and the token."""
from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.api import create_app
from app.lessons import load_lessons
from app.services import Services
from app.settings import ServeSettings, TrainSettings
from core.experiments.controllers import make_controller
from core.experiments.evaluate import evaluate
from core.perception.factory import make_mapper
from core.params import Params
from core.sim.world import World
from core.spaces import states as S

TOKEN = "lessons-token-1"


def make_client(run_dir, token=None):
    services = Services(ServeSettings(viser=False, snapshot_hz=20.0, run_dir=str(run_dir), checkpoint_interval_s=0,
                                      token=token),
                        TrainSettings(fields=16, dt=200))
    return TestClient(create_app(services=services)), services


@pytest.fixture
def client(tmp_path):
    c, services = make_client(tmp_path / "run")
    with c:
        c.services = services
        yield c


def wait_evaluation(client, timeout=60.0) -> dict:
    t0 = time.time()
    while time.time() - t0 < timeout:
        e = client.get("/api/evaluate").json()
        if e["state"] in ("done", "failed"):
            return e
        time.sleep(0.05)
    raise AssertionError("the evaluation did not finish")


def test_lessons_are_listed_in_order_and_read_whole(client):
    listed = client.get("/api/lessons").json()["lessons"]
    files = load_lessons()
    assert [x["id"] for x in listed] == list(files)
    assert {"1", "2"} <= set(files)
    for x in listed:
        assert x["title"] and x["section"] and x["summary"]
    whole = client.get("/api/lessons/2").json()
    assert whole == json.loads(files["2"].model_dump_json())
    r = client.get("/api/lessons/99")
    assert r.status_code == 404 and "no lesson '99'" in r.json()["detail"]


def test_starting_a_lesson_saves_the_run_then_loads_its_settings_and_comparisons(client):
    client.post("/api/control/step", params={"unit": "attempt"})
    before = client.get("/api/status").json()
    assert before["steps"] > 0 and before["lesson"] is None
    r = client.post("/api/lessons/2/start")
    assert r.status_code == 200
    status = r.json()["status"]
    lesson = load_lessons()["2"]
    want = lesson.train_settings().model_dump()
    assert status["settings"] == want and status["lesson"] == "2"
    assert status["run_state"] == "idle" and status["steps"] == 0
    runs = client.get("/api/runs").json()["runs"]
    assert len(runs) == 1 and runs[0]["steps"] == before["steps"] and "lesson 2" in runs[0]["reason"]
    cur = client.get("/api/lessons/current").json()
    assert cur["lesson"]["id"] == "2"
    assert [c["label"] for c in cur["comparisons"]] == [c.label for c in lesson.comparisons]
    assert all(c["learner"]["steps"] == 0 for c in cur["comparisons"])


def test_comparison_runs_train_with_the_learners_budget_and_are_overlaid(client):
    client.post("/api/lessons/2/start")
    client.put("/api/settings", json={"fields": 16, "dt": 50})  # small and quick; a layout change keeps the lesson
    for _ in range(3):
        client.post("/api/control/step", params={"unit": "attempt"})
    s = client.get("/api/status").json()
    cur = client.get("/api/lessons/current").json()
    comp = cur["comparisons"][0]
    assert comp["learner"]["steps"] == s["steps"] > 0
    assert comp["learner"]["fields"] == 16
    session = client.services.worker.session
    assert session.comparisons[0].trainer.config.actions == "primitive"
    assert session.trainer.config.actions == "state-change"
    m = client.get(f"/api/lessons/current/comparisons/{comp['label']}/metrics", params={"max_points": 50}).json()
    assert m["total"] == len(session.comparisons[0].trainer.metrics) > 0
    assert m["metrics"][-1]["updates"] == session.comparisons[0].trainer.metrics[-1]["updates"]
    assert client.get("/api/lessons/current/comparisons/nope/metrics").status_code == 404


def test_evaluating_a_comparison_runs_table_follows_that_table_and_returns_trajectories(client):
    client.post("/api/lessons/2/start")
    client.put("/api/settings", json={"fields": 16})
    for _ in range(3):
        client.post("/api/control/step", params={"unit": "attempt"})
    q = client.services.worker.session.comparisons[0].trainer.q.copy()
    assert q.any()
    r = client.post("/api/evaluate", json={"table": "primitive", "episodes": 30, "trajectories": 2, "label": "prim"})
    assert r.status_code == 200
    e = wait_evaluation(client)
    assert e["state"] == "done", e["error"]
    res = e["result"]
    assert res["label"] == "prim" and res["table"] == "primitive" and res["robot"] == "ideal"
    assert e["request"]["actions"] == "primitive"  # judged as it was trained, not as the lesson's run
    direct = evaluate(make_controller("learned", Params(), qtable=q), episodes=30, record=range(2), actions="primitive")
    assert res["goals"] == int((direct.outcome == 1).sum())
    assert len(res["trails"]) == 2
    for i, t in enumerate(res["trails"]):
        assert t["robot"][0] == [round(float(v), 3) for v in direct.trails[i]["robot"][0]]
        assert t["ball"][-1] == [round(float(v), 3) for v in direct.trails[i]["ball"][-1]]
        assert t["outcome"] in ("goal", "out", "timeout")
    bad = client.post("/api/evaluate", json={"table": "nope"})
    assert bad.status_code == 400 and "learner, primitive" in bad.json()["detail"]
    bad = client.post("/api/evaluate", json={"table": "primitive", "controller": "servo1"})
    assert bad.status_code == 400


def test_evaluating_on_another_robot_preset(client):
    r = client.post("/api/evaluate", json={"controller": "servo1", "episodes": 20, "robot": "delay"})
    assert r.status_code == 200
    e = wait_evaluation(client)
    assert e["result"]["robot"] == "delay" and e["request"]["robot"] == "delay"
    direct = evaluate(make_controller("servo1", Params()), episodes=20, robot="delay")
    assert e["result"]["goals"] == int((direct.outcome == 1).sum())


def test_ending_a_lesson_keeps_its_comparison_runs_and_the_run(client):
    client.post("/api/lessons/2/start")
    client.put("/api/settings", json={"fields": 16})
    client.post("/api/control/step", params={"unit": "attempt"})
    steps = client.get("/api/status").json()["steps"]
    r = client.delete("/api/lessons/current")
    assert r.status_code == 200 and r.json()["lesson"] is None and r.json()["steps"] == steps
    runs = client.get("/api/runs").json()["runs"]
    assert any("comparison primitive" in x["reason"] and x["steps"] == steps for x in runs)
    assert client.get("/api/lessons/current").json() == {"lesson": None, "comparisons": []}
    assert client.delete("/api/lessons/current").status_code == 409


def test_a_reset_in_a_lesson_saves_and_rebuilds_its_comparison_runs(client):
    client.post("/api/lessons/2/start")
    client.put("/api/settings", json={"fields": 16})
    client.post("/api/control/step", params={"unit": "attempt"})
    client.post("/api/control/reset")
    reasons = [x["reason"] for x in client.get("/api/runs").json()["runs"]]
    assert any(r.startswith("reset (comparison primitive") for r in reasons)
    cur = client.get("/api/lessons/current").json()
    assert cur["lesson"]["id"] == "2" and cur["comparisons"][0]["learner"]["steps"] == 0


def geometric_state(robot, ball) -> int:
    p = Params()
    w = World(1, p.field, rng=np.random.default_rng(0))
    w.place(0, np.array(robot[:2]), robot[2], np.array(ball))
    m = make_mapper("geometric", 1, p, "none", 0, np.random.default_rng(0))
    m.reset(w, np.array([0]))
    return int(m.map(w)[0])


def test_placing_robot_and_ball_in_the_robots_eye_lesson_changes_the_state(client):
    lesson = load_lessons()["1"]
    assert lesson.place and lesson.train_settings().mode == "watch"
    assert client.post("/api/lessons/1/start").status_code == 200
    noiseless = client.get("/api/status").json()["settings"]["noise"] == "none"
    for robot, ball in (((0.0, 0.0, math.pi / 2), (0.0, 0.6)), ((0.5, -0.5, 0.0), (1.2, -0.5)),
                        ((0.0, 0.0, -math.pi / 2), (0.0, 0.6))):
        r = client.post("/api/place", json={"robot": list(robot), "ball": list(ball)})
        assert r.status_code == 200, r.text
        f0 = r.json()["field0"]
        assert f0["ball_xy"] == [round(v, 4) for v in ball] and f0["robot_xy"] == [round(v, 4) for v in robot[:2]]
        if noiseless:
            assert f0["state"] == geometric_state(robot, ball)
            assert f0["state_label"] == S.LABELS[f0["state"]]
    assert f0["state_label"].startswith("(D")  # the last one faces away from the ball: lost
    camera = client.get("/api/camera.png")
    assert camera.status_code == 200 and camera.content[:4] == b"\x89PNG"


def test_impossible_placements_are_refused_and_change_nothing(client):
    client.post("/api/lessons/1/start")
    before = client.get("/api/status").json()["field0"]
    for robot, ball, word in (((0, 0, 0), (0.1, 0), "overlaps"), ((0, 0, 0), (0, 2), "outside the field"),
                              ((1.6, 0, 0), (0, 0.5), "outside the field")):
        r = client.post("/api/place", json={"robot": list(robot), "ball": list(ball)})
        assert r.status_code == 400 and word in r.json()["detail"]
    assert client.post("/api/place", json={"robot": [0, 0], "ball": [0, 1]}).status_code == 422
    assert client.get("/api/status").json()["field0"] == before
    client.put("/api/settings", json={"mode": "fast"})
    r = client.post("/api/place", json={"robot": [0, 0, 0], "ball": [0, 1]})
    assert r.status_code == 409 and "watch mode" in r.json()["detail"]


def test_lessons_need_the_token_to_start_but_anyone_can_read_them(tmp_path):
    c, _ = make_client(tmp_path / "run", token=TOKEN)
    with c:
        assert c.get("/api/lessons").status_code == 200
        assert c.get("/api/lessons/current").status_code == 200
        assert c.post("/api/lessons/2/start").status_code == 401
        assert c.post("/api/place", json={"robot": [0, 0, 0], "ball": [0, 1]}).status_code == 401
        assert c.delete("/api/lessons/current").status_code == 401
        assert c.get("/api/status").json()["lesson"] is None
        assert c.post("/api/lessons/2/start", headers={"X-Token": TOKEN}).status_code == 200


def test_the_server_keeps_comparison_runs_on_the_way_out(tmp_path):
    c, services = make_client(tmp_path / "run")
    with c:
        c.post("/api/lessons/2/start")
        c.put("/api/settings", json={"fields": 16})
        c.post("/api/control/step", params={"unit": "attempt"})
    reasons = [x["reason"] for x in services.runs.list()]
    assert any(r.startswith("server stopped (comparison primitive") for r in reasons)


def write_lesson(folder, name: str, **changes) -> dict:
    doc = json.loads(load_lessons()["2"].model_dump_json())
    doc.update(changes)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / name).write_text(json.dumps(doc))
    return doc


def test_a_server_can_offer_a_folder_of_its_own_lessons(tmp_path):
    own = tmp_path / "own"
    write_lesson(own, "1-mine.json", id="mine", title="My lesson")
    services = Services(ServeSettings(viser=False, checkpoint_interval_s=0, lessons_dir=str(own)),
                        TrainSettings(fields=16))
    with TestClient(create_app(services=services)) as c:
        assert [x["id"] for x in c.get("/api/lessons").json()["lessons"]] == ["mine"]
        assert c.get("/api/lessons/2").status_code == 404
        r = c.post("/api/lessons/mine/start")
        assert r.status_code == 200 and r.json()["status"]["lesson"] == "mine"
    broken = tmp_path / "broken"
    write_lesson(broken, "1-bad.json", id="bad", settings={"curriculum": "nope"})
    with pytest.raises(ValueError, match="1-bad.json: settings"):
        create_app(services=Services(ServeSettings(viser=False, checkpoint_interval_s=0, lessons_dir=str(broken))))
    with pytest.raises(FileNotFoundError, match="no lessons folder"):
        create_app(services=Services(ServeSettings(viser=False, checkpoint_interval_s=0,
                                                   lessons_dir=str(tmp_path / "missing"))))


def test_lemsoccer_lessons_lists_them_and_checks_files(tmp_path, capsys):
    from app.cli import main

    assert main(["lessons"]) == 0
    out = capsys.readouterr().out
    assert all(x.title in out for x in load_lessons().values())
    good = tmp_path / "good"
    write_lesson(good, "1-good.json", id="good")
    bad = tmp_path / "bad"
    write_lesson(bad, "1-bad.json", id="bad", evaluations=[{"label": "x", "table": "missing"}])
    assert main(["lessons", "--check", str(good / "1-good.json")]) == 0
    assert "ok: lesson good" in capsys.readouterr().out
    assert main(["lessons", "--check", str(good / "1-good.json"), str(bad / "1-bad.json")]) == 2
    err = capsys.readouterr().err
    assert "1-bad.json" in err and "missing" in err and "Traceback" not in err
    assert main(["lessons", "--dir", str(bad)]) == 2
