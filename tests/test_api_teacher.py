"""The APIs behind the teacher's dashboard, with TestClient: saved runs (a reset, a new
experiment or an upload keeps the run it replaces, listed and downloadable; a refused
change saves nothing), the evaluation beside the learner, the watch-mode pace, the state
spaces for the heatmap, the configuration the form needs, offline /docs, and how serve
starts (waiting at step 0 unless --autostart, its URL first and last)."""
from __future__ import annotations

import csv
import io
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.api import create_app
from app.services import Services
from app.settings import ServeSettings, TrainSettings
from core.files.qtable import load_qtable_bytes, qtable_npz_bytes
from core.spaces import states as S

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def run_dir(tmp_path):
    return tmp_path / "run"


@pytest.fixture
def client(run_dir):
    services = Services(ServeSettings(viser=False, snapshot_hz=20.0, run_dir=str(run_dir), checkpoint_interval_s=0),
                        TrainSettings(fields=16, dt=200))
    with TestClient(create_app(services=services)) as c:
        yield c


def learn_a_little(client, attempts: int = 3) -> dict:
    for _ in range(attempts):
        client.post("/api/control/step", params={"unit": "attempt"})
    return client.get("/api/status").json()


def test_a_fresh_server_waits_at_step_0_and_says_so(client):
    s = client.get("/api/status").json()
    assert s["run_state"] == "idle" and s["steps"] == 0
    assert "waiting at step 0" in s["message"] and "start" in s["message"]
    cfg = client.get("/api/config").json()
    assert cfg["autostart"] is False and "curriculum" in cfg["experiment_settings"]
    assert set(cfg["experiment_settings"]) >= {"curriculum", "seed", "mapper", "noise", "robot"}
    assert "alpha" in cfg["live_settings"] and "mode" in cfg["layout_settings"]


def test_a_new_experiment_keeps_the_run_before(client, run_dir):
    assert client.get("/api/runs").json()["runs"] == []
    s = learn_a_little(client)
    q_before = load_qtable_bytes(client.get("/api/qtable.npz").content)
    curve_before = client.get("/api/metrics", params={"format": "csv"}).text
    r = client.put("/api/settings", json={"curriculum": "none", "alpha": 0.1})
    assert r.status_code == 200 and r.json()["curriculum"] == "none"
    after = client.get("/api/status").json()
    assert after["learner"]["steps"] == 0
    assert "changed curriculum, alpha" in after["message"] and "saved as" in after["message"]
    listing = client.get("/api/runs").json()
    assert listing["folder"] == str(run_dir / "runs")
    (run,) = listing["runs"]
    assert run["reason"] == "changed curriculum" and run["id"] in after["message"]
    assert run["steps"] == s["learner"]["steps"] and run["settings"]["curriculum"] == "lem-goal-size"
    assert run["settings"]["alpha"] == 0.05 and "lem-goal-size" in run["label"]
    # on disk, whole, and downloadable
    folder = run_dir / "runs" / run["id"]
    assert sorted(p.name for p in folder.iterdir()) == ["metrics.csv", "qtable.npz", "settings.json"]
    np.testing.assert_array_equal(load_qtable_bytes((folder / "qtable.npz").read_bytes()), q_before)
    got = client.get(f"/api/runs/{run['id']}/qtable.npz")
    assert got.status_code == 200 and "attachment" in got.headers["content-disposition"]
    np.testing.assert_array_equal(load_qtable_bytes(got.content), q_before)
    assert client.get(f"/api/runs/{run['id']}/metrics.csv").text == curve_before
    doc = client.get(f"/api/runs/{run['id']}/settings.json").json()
    assert doc["id"] == run["id"] and doc["updates"] == s["learner"]["updates"]
    assert json.loads((folder / "settings.json").read_text()) == doc
    curve = client.get(f"/api/runs/{run['id']}/metrics").json()
    assert curve["total"] == len(list(csv.DictReader(io.StringIO(curve_before))))
    # a live change keeps the run going: nothing saved
    assert client.put("/api/settings", json={"gamma": 0.7}).status_code == 200
    assert len(client.get("/api/runs").json()["runs"]) == 1


def test_a_refused_change_saves_nothing_and_changes_nothing(client):
    learn_a_little(client, 1)
    before = client.get("/api/status").json()
    assert client.put("/api/settings", json={"seed": 5, "alpha": 7}).status_code == 422
    assert client.put("/api/settings", json={"seed": 5, "mode": "watch", "policy": "uploaded"}).status_code == 400
    assert client.get("/api/runs").json()["runs"] == []
    after = client.get("/api/status").json()
    assert after["settings"] == before["settings"] and after["learner"]["steps"] == before["learner"]["steps"]


def test_reset_and_upload_keep_the_run_they_replace(client):
    assert client.post("/api/control/reset").status_code == 200  # nothing learned yet: nothing to keep
    assert client.get("/api/runs").json()["runs"] == []
    learn_a_little(client, 1)
    client.post("/api/control/reset")
    learn_a_little(client, 1)
    table = np.random.default_rng(1).random((S.N_STATES, 9))
    assert client.put("/api/qtable", content=qtable_npz_bytes(table)).status_code == 200
    runs = client.get("/api/runs").json()["runs"]
    assert [r["reason"] for r in runs] == ["reset", "Q-table uploaded"]
    assert len({r["id"] for r in runs}) == 2
    assert "saved as" in client.get("/api/status").json()["message"]


def test_saved_runs_refuse_strange_names(client):
    learn_a_little(client, 1)
    client.post("/api/control/reset")
    rid = client.get("/api/runs").json()["runs"][0]["id"]
    assert client.get(f"/api/runs/{rid}/nothing.txt").status_code == 404
    for bad in ("%2E%2E", ".hidden", "a%2F..%2Fb", "x" * 80):
        assert client.get(f"/api/runs/{bad}/qtable.npz").status_code in (404, 422), bad
    assert client.get("/api/runs/20000101-000000/qtable.npz").status_code == 404


def test_runs_without_a_run_folder_stay_in_memory():
    services = Services(ServeSettings(viser=False), TrainSettings(fields=4))
    with TestClient(create_app(services=services)) as c:
        learn_a_little(c, 1)
        c.put("/api/settings", json={"seed": 2})
        listing = c.get("/api/runs").json()
        assert listing["folder"] is None and len(listing["runs"]) == 1
        assert load_qtable_bytes(c.get(f"/api/runs/{listing['runs'][0]['id']}/qtable.npz").content).shape == (319, 9)


def test_evaluate_runs_beside_the_learner(client):
    learn_a_little(client, 2)
    client.post("/api/control/start")
    assert client.get("/api/evaluate").json()["state"] == "idle"
    t0 = time.perf_counter()
    r = client.post("/api/evaluate", json={"controller": "learned", "episodes": 600})
    assert r.status_code == 200 and r.json()["state"] == "running"
    assert time.perf_counter() - t0 < 2.0  # answered at once
    assert client.post("/api/evaluate", json={"controller": "servo1"}).status_code == 409
    steps0 = client.get("/api/status").json()["learner"]["steps"]
    deadline = time.time() + 60
    while (st := client.get("/api/evaluate").json())["state"] == "running" and time.time() < deadline:
        time.sleep(0.1)
    assert st["state"] == "done", st
    res = st["result"]
    assert res["controller"] == "learned" and res["episodes"] == 600
    lo, hi = res["ci95"]
    assert 0.0 <= lo <= res["success_rate"] <= hi <= 1.0
    assert res["mean_steps"] is None or res["mean_steps"] > 0
    assert client.get("/api/status").json()["learner"]["steps"] > steps0  # the learner went on
    client.post("/api/control/pause")
    # a baseline, and the defaults (learned, 200 paper starts)
    client.post("/api/evaluate", json={"controller": "servo2", "episodes": 100})
    while client.get("/api/evaluate").json()["state"] == "running":
        time.sleep(0.05)
    assert client.post("/api/evaluate").json()["request"]["episodes"] == 200
    while (st := client.get("/api/evaluate").json())["state"] == "running":
        time.sleep(0.05)
    assert [h["controller"] for h in st["history"]] == ["learned", "servo2", "learned"]
    assert st["request"]["starts"] == "paper"
    assert client.post("/api/evaluate", json={"controller": "nobody"}).status_code == 422
    assert client.post("/api/evaluate", json={"episodes": 0}).status_code == 422


def test_pace_sets_the_watch_speed(client):
    r = client.put("/api/control/pace", json={"watch_hz": 60})
    assert r.status_code == 200 and r.json()["watch_hz"] == 60 and "2x real time" in r.json()["message"]
    assert client.get("/api/config").json()["watch_hz"] == 60
    assert client.get("/api/status").json()["watch_hz"] == 60
    for bad in (0, -1, 1000, "fast"):
        assert client.put("/api/control/pace", json={"watch_hz": bad}).status_code == 422


def test_spaces_give_the_heatmap_its_layout(client):
    sp = client.get("/api/spaces").json()
    assert sp["n_states"] == 319 and len(sp["ball"]) == 11 and len(sp["goal"]) == 29
    assert sp["labels"][4 * 29 + 10] == S.LABELS[4 * 29 + 10] == f"{sp['ball'][4]} {sp['goal'][10]}"
    assert sp["actions"] == ["FF", "FS", "FB", "SF", "SS", "SB", "BF", "BS", "BB"]
    goal = sp["curricula"]["lem-goal-size"]
    assert [s["name"] for s in goal] == ["S1", "S2", "S3"] and [len(s["states"]) for s in goal] == [81, 81, 81]
    assert len(sp["curricula"]["lem-ball-position"]) == 2 and sp["curricula"]["none"] == []
    s = client.get("/api/status").json()
    assert s["recent_n"] == 0 and s["learner"]["recent_n"] == 0


def test_docs_are_local(client):
    html = client.get("/docs").text
    assert "swagger-ui-bundle.js" in html and not re.search(r"https?://", html)
    assert client.get("/docs-assets/swagger-ui-bundle.js").status_code == 200
    assert client.get("/docs-assets/swagger-ui.css").status_code == 200
    assert client.get("/redoc").status_code == 404


def test_serve_waits_at_step_0_and_prints_its_url_first_and_last(tmp_path):
    env = {**{k: v for k, v in os.environ.items() if not k.startswith("LEMSOCCER_")}, "LEMSOCCER_VISER": "0"}
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--port", "0", "--viser-port", "0",
                             "--run-dir", str(tmp_path / "run"), "--fields", "4"], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    try:
        for line in proc.stdout:
            lines.append(line)
            if "<- open this" in line:
                break
        text = "".join(lines)
        first = re.search(r"dashboard (http://\S+/)", lines[0])
        assert first, text
        assert first.group(1) in lines[-1] and "<- open this" in lines[-1], text
        assert "waiting at step 0" in text and "--autostart" in text
        import httpx

        s = httpx.get(first.group(1) + "api/status", timeout=10).json()
        assert s["run_state"] == "idle" and s["steps"] == 0 and "waiting at step 0" in s["message"]
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=30)
    assert proc.returncode == 0
