"""Exposed mode: with a token, every route that changes something refuses a missing or
wrong one (the routes are read off the app, so a new one cannot slip through), watching
stays open, serve refuses to bind another address without a token, the viser panel is
view only when exposed, and the Docker image stops without its token. What a client can
make the server hold is capped. And availability: a serve that is stopped, killed or
restarted continues from its last checkpoint (app/checkpoints.py)."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from fastapi.routing import APIRoute
from fastapi.testclient import TestClient

from app.api import create_app
from app.api.security import require_token
from app.services import Services
from app.settings import ServeSettings, TrainSettings
from core.files.qtable import load_qtable_bytes, qtable_npz_bytes
from core.spaces import states as S

ROOT = Path(__file__).resolve().parents[1]
TOKEN = "class-token-7f3a9c"
READ_ONLY = {"GET", "HEAD"}
BODIES = {("PUT", "/api/settings"): {"json": {"alpha": 0.2}},
          ("PUT", "/api/qtable"): {"content": qtable_npz_bytes(np.ones((S.N_STATES, 9)))}}


@pytest.fixture(scope="module")
def app():
    services = Services(ServeSettings(viser=False, autostart=False, token=TOKEN), TrainSettings(fields=4))
    return create_app(services=services)


@pytest.fixture(scope="module")
def client(app):
    with TestClient(app) as c:
        yield c


def depends_on(dependant, fn) -> bool:
    return any(d.call is fn or depends_on(d, fn) for d in dependant.dependencies)


def walk(routes):
    for r in routes:
        if isinstance(r, APIRoute):
            yield r
        sub = getattr(r, "original_router", None)  # newer FastAPI keeps an included router as one node
        if sub is not None:
            yield from walk(sub.routes)


def api_routes(app) -> list[APIRoute]:
    return list(walk(app.routes))


def protected(app) -> list[tuple[str, str]]:
    return sorted((m, r.path) for r in api_routes(app) if depends_on(r.dependant, require_token) for m in r.methods)


def changing(app) -> list[tuple[str, str]]:
    return sorted((m, r.path) for r in api_routes(app) for m in r.methods - READ_ONLY)


def test_the_walk_finds_every_route_of_the_schema(client, app):
    spec = client.get("/openapi.json").json()["paths"]
    in_schema = sorted((m.upper(), p) for p, ops in spec.items() for m in ops)
    walked = {(m, r.path) for r in api_routes(app) for m in r.methods}
    assert set(in_schema) <= walked, set(in_schema) - walked


def test_every_route_that_changes_something_needs_the_token(app):
    assert len(changing(app)) >= 8, changing(app)  # 6 controls, settings, Q-table
    missing = set(changing(app)) - set(protected(app))
    assert not missing, f"routes that change something without Depends(require_token): {sorted(missing)}"
    assert {("POST", "/api/control/start"), ("POST", "/api/control/step"), ("POST", "/api/control/reset"),
            ("PUT", "/api/settings"), ("PUT", "/api/qtable"), ("GET", "/api/auth")} <= set(protected(app))


def test_nothing_else_takes_requests_that_change_something(app, client):
    # the other routes are the docs (GET) and the static files, a mount that answers GET alone
    for r in app.routes:
        if not isinstance(r, APIRoute) and getattr(r, "original_router", None) is None:
            assert getattr(r, "methods", None) in (None, {"GET", "HEAD"}), r
    for method in ("POST", "PUT", "DELETE", "PATCH"):
        assert client.request(method, "/static/dashboard.js").status_code == 405
        assert client.request(method, "/").status_code == 405


def send(client, method, path, headers):
    return client.request(method, path, headers=headers, **BODIES.get((method, path), {}))


@pytest.mark.parametrize("headers, why", [
    ({}, "needs its token"),
    ({"Authorization": "Bearer wrong-token-123"}, "wrong token"),
    ({"X-Token": "wrong-token-123"}, "wrong token"),
    ({"Authorization": f"Basic {TOKEN}"}, "needs its token"),  # the token, but not as a bearer token
    ({"Authorization": "Bearer"}, "needs its token"),
    ({"Authorization": f"Bearer {TOKEN}x"}, "wrong token"),
    ({"Authorization": f"Bearer {TOKEN[:-1]}"}, "wrong token"),
    ({"X-Token": ""}, "needs its token"),
])
def test_protected_routes_refuse_missing_or_wrong_token_and_change_nothing(app, client, headers, why):
    worker = app.state.services.worker
    before_q = client.get("/api/qtable.npz").content
    before_settings = client.get("/api/settings").json()
    for method, path in sorted(set(protected(app)) | set(changing(app))):
        version = worker.snapshot.version
        r = send(client, method, path, headers)
        assert r.status_code == 401, (method, path, r.status_code, r.text)
        assert why in r.json()["detail"] and r.headers["www-authenticate"].startswith("Bearer"), (method, path)
        assert worker.snapshot.version == version, f"{method} {path} ran a command without the token"
    assert worker.run_state == "idle"
    assert client.get("/api/settings").json() == before_settings
    np.testing.assert_array_equal(load_qtable_bytes(client.get("/api/qtable.npz").content),
                                  load_qtable_bytes(before_q))


@pytest.mark.parametrize("headers", [{"Authorization": f"Bearer {TOKEN}"}, {"authorization": f"bearer {TOKEN}"},
                                     {"X-Token": TOKEN}])
def test_protected_routes_accept_the_token(app, client, headers):
    for method, path in protected(app):
        r = send(client, method, path, headers)
        assert r.status_code not in (401, 403) and r.status_code < 500, (method, path, r.status_code, r.text)
    assert client.put("/api/settings", json={"alpha": 0.3}, headers=headers).json()["alpha"] == 0.3
    client.post("/api/control/reset", headers=headers)


def test_watching_needs_no_token(client):
    for path in ("/", "/api/status", "/api/config", "/api/settings", "/api/qtable.npz", "/api/qtable.csv",
                 "/api/qtable.json", "/api/metrics", "/api/metrics?format=csv", "/api/camera.png",
                 "/api/stream?limit=1&interval=0.02", "/static/dashboard.js", "/docs", "/openapi.json"):
        assert client.get(path).status_code == 200, path
    cfg = client.get("/api/config").json()
    assert cfg["token_required"] is True and cfg["viser_controls"] is True  # loopback: shown unless told otherwise


def test_openapi_documents_the_token(client):
    spec = client.get("/openapi.json").json()
    assert {"HTTPBearer", "APIKeyHeader"} <= set(spec["components"]["securitySchemes"])
    assert spec["paths"]["/api/control/start"]["post"]["security"]
    assert "security" not in spec["paths"]["/api/status"]["get"]


def test_no_token_no_guard():
    services = Services(ServeSettings(viser=False, autostart=False), TrainSettings(fields=4))
    with TestClient(create_app(services=services)) as c:
        assert c.post("/api/control/step").status_code == 200
        assert c.get("/api/auth").json() == {"ok": True, "token_required": False}
        assert c.get("/api/config").json()["token_required"] is False


def test_exposed_and_viser_controls_follow_the_host():
    assert not ServeSettings().exposed and ServeSettings().show_viser_controls
    for host in ("127.0.0.1", "127.0.0.2", "::1", "localhost"):
        assert not ServeSettings(host=host).exposed, host
    for host in ("0.0.0.0", "::", "192.168.1.20", "10.0.0.5", "lab-pc.example.org"):
        s = ServeSettings(host=host)
        assert s.exposed and not s.show_viser_controls, host
    assert ServeSettings(host="0.0.0.0", viser_controls=True).show_viser_controls
    assert not ServeSettings(viser_controls=False).show_viser_controls
    for bad in ("short", "has space in it", ""):
        with pytest.raises(ValueError):
            ServeSettings(token=bad)


def test_token_from_the_environment(monkeypatch):
    monkeypatch.setenv("LEMSOCCER_TOKEN", TOKEN)
    assert ServeSettings.from_env().token == TOKEN
    assert ServeSettings.from_env(token="another-token-1").token == "another-token-1"
    monkeypatch.setenv("LEMSOCCER_TOKEN", "")
    assert ServeSettings.from_env().token is None


def serve(*args, env_token=None, timeout=60):
    env = {k: v for k, v in os.environ.items() if k != "LEMSOCCER_TOKEN"}
    if env_token is not None:
        env["LEMSOCCER_TOKEN"] = env_token
    return subprocess.run([sys.executable, "-m", "app.cli", "serve", *args, "--port", "0", "--viser-port", "0",
                           "--paused"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("host", ["0.0.0.0", "::", "192.0.2.1"])
def test_serve_refuses_to_start_exposed_without_a_token(host):
    res = serve("--host", host)  # exits before binding anything
    assert res.returncode == 2, res.stderr
    assert "needs a token" in res.stderr or "need a token" in res.stderr
    assert "--token" in res.stderr and "LEMSOCCER_TOKEN" in res.stderr and "127.0.0.1" in res.stderr


def test_serve_refuses_a_weak_token():
    res = serve("--host", "192.0.2.1", "--token", "abc")
    assert res.returncode == 2 and "token" in res.stderr and "at least 8" in res.stderr


def test_docker_image_stops_without_its_token():
    text = (ROOT / "Dockerfile").read_text()
    entry = json.loads(re.search(r"^ENTRYPOINT (\[.*\])$", text, re.M).group(1))
    assert entry[:2] == ["sh", "-c"] and "exec lemsoccer serve --host 0.0.0.0" in entry[2]
    env = {k: v for k, v in os.environ.items() if k != "LEMSOCCER_TOKEN"}
    res = subprocess.run(entry, env=env, capture_output=True, text=True, timeout=10)
    assert res.returncode == 2
    assert "docker run -e LEMSOCCER_TOKEN" in res.stderr and "token" in res.stderr
    # with a token the check passes on to the server (here a stand-in that reports its arguments),
    # and arguments after the image name reach it
    fake = [*entry[:2], entry[2].replace("exec lemsoccer serve", "echo serve"), *entry[3:], "--fresh"]
    res = subprocess.run(fake, env={**env, "LEMSOCCER_TOKEN": TOKEN}, capture_output=True, text=True, timeout=10)
    assert res.returncode == 0 and res.stdout.strip() == "serve --host 0.0.0.0 --fresh"


def viser_labels(services) -> set[str]:
    gui = services.viser.server.gui
    return {getattr(h, "label", None) for h in gui._gui_input_handle_from_uuid.values()}


@pytest.mark.parametrize("controls, shown", [(None, True), (False, False), (True, True)])
def test_viser_panel_view_only_unless_told(controls, shown):
    services = Services(ServeSettings(viser_port=0, autostart=False, viser_controls=controls), TrainSettings(fields=4))
    services.start()
    try:
        labels = viser_labels(services)
        assert ("apply settings" in labels) is shown and ("step" in labels) is shown
        assert "download qtable.npz" in labels  # watching (and taking the table home) stays
        assert (services.viser.gui.inputs != {}) is shown
    finally:
        services.stop()


def test_what_a_client_can_make_the_server_hold_is_bounded():
    """Queued commands, open event streams, request bodies and the watch-mode start
    sequence have caps: one more is refused (429, 413) instead of growing."""
    import threading

    from app.session import MAX_STARTS, PolicyPlayer
    from app.worker import MAX_PENDING_COMMANDS, Busy
    from core.params import Params

    services = Services(ServeSettings(viser=False, autostart=False, max_streams=2, stream_max_s=0.5),
                        TrainSettings(fields=4))
    worker = services.worker
    with TestClient(create_app(services=services)) as c:
        gate = threading.Event()
        worker.session.step = lambda: gate.wait(10) or worker.session.trainer.step()  # the worker stuck in a step
        first = worker.submit("step")
        time.sleep(0.2)
        queued = [worker.submit("pause") for _ in range(MAX_PENDING_COMMANDS)]
        over = worker.submit("pause")
        assert isinstance(over.exception(timeout=1), Busy)
        r = c.post("/api/control/pause")
        assert r.status_code == 429 and "waiting" in r.json()["detail"]
        gate.set()
        first.result(10)
        for f in queued:
            f.exception(10)
        del worker.session.step
        with c.stream("GET", "/api/stream") as one, c.stream("GET", "/api/stream") as two:
            r = c.get("/api/stream", params={"limit": 1})
            assert r.status_code == 429 and "streams" in r.json()["detail"]
            for s in (one, two):  # read to the end (stream_max_s): the test client tells no disconnect
                assert [line for line in s.iter_lines() if line.startswith("retry")]
        assert services.streams.open == 0
        assert c.get("/api/stream", params={"limit": 1}).status_code == 200
        big = c.put("/api/settings", content=b"{" + b" " * 3_000_000 + b"}",
                    headers={"content-type": "application/json"})
        assert big.status_code == 413
    player = PolicyPlayer(TrainSettings(mode="watch", policy="fuzzy"), "fuzzy", np.zeros((S.N_STATES, 9)), Params())
    first_start = player.start
    for _ in range(MAX_STARTS - 1):
        player._take_start()
    assert len(player.starts[2]) == MAX_STARTS
    again = player._take_start()  # start MAX_STARTS + 1 is the first once more
    assert len(player.starts[2]) == MAX_STARTS
    np.testing.assert_array_equal(again[0], first_start[0])


# ------------------------------------------------------------ restarts keep the run
# (availability: a serve that is stopped, killed or restarted continues from its last
# checkpoint; app/checkpoints.py)

def serve_on(run_dir, *args):
    """A real ``lemsoccer serve`` on loopback (no viser) for the run folder; (proc, url, lines)."""
    env = {**{k: v for k, v in os.environ.items() if k != "LEMSOCCER_TOKEN"}, "LEMSOCCER_VISER": "0"}
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--port", "0", "--viser-port", "0",
                             "--run-dir", str(run_dir), *args], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    for line in proc.stdout:
        lines.append(line)
        m = re.search(r"dashboard (http://\S+/)", line)
        if m:
            return proc, m.group(1), lines
    proc.wait(10)
    pytest.fail("serve did not start:\n" + "".join(lines))


def stop(proc, lines, sig=None):
    import signal

    proc.send_signal(sig or signal.SIGINT)
    out, _ = proc.communicate(timeout=30)
    lines.append(out)
    return proc.returncode


def newest_checkpoint(run_dir):
    from core.files.checkpoints import list_checkpoints, read_checkpoint

    step, path = list_checkpoints(str(run_dir / "checkpoints"))[0]
    arrays, meta = read_checkpoint(path)
    return step, arrays["q"]


def wait_steps(url, n, timeout=30):
    import httpx

    deadline = time.time() + timeout
    while time.time() < deadline:
        s = httpx.get(url + "api/status", timeout=10).json()
        if s["steps"] >= n:
            return s
        time.sleep(0.2)
    pytest.fail(f"fewer than {n} steps in {timeout} s")


def test_a_restarted_serve_continues_from_its_last_checkpoint(tmp_path):
    import signal

    import httpx

    run = tmp_path / "run"
    proc, url, lines = serve_on(run, "--fields", "16", "--checkpoint-every-s", "0.5", "--autostart")
    wait_steps(url, 20_000)
    assert httpx.put(url + "api/settings", json={"alpha": 0.1, "mode": "watch"}).status_code == 200
    time.sleep(1.0)
    assert stop(proc, lines) == 0, "".join(lines)
    step, q = newest_checkpoint(run)  # the one written on the way out
    assert step >= 20_000
    proc, url, lines = serve_on(run, "--paused", "--checkpoint-every-s", "0.5")
    try:
        s = httpx.get(url + "api/status").json()
        assert s["steps"] == step and s["run_state"] == "idle"
        assert s["settings"]["alpha"] == 0.1 and s["settings"]["mode"] == "watch" and s["settings"]["fields"] == 16
        np.testing.assert_array_equal(load_qtable_bytes(httpx.get(url + "api/qtable.npz").content), q)
        assert any("resuming from" in line for line in lines)
        httpx.post(url + "api/control/start")
        wait_steps(url, step + 30)  # and it trains on from there
        time.sleep(1.0)
    finally:
        stop(proc, lines, signal.SIGKILL)  # killed: no checkpoint on the way out, the periodic ones stay
    killed_step, _ = newest_checkpoint(run)
    assert killed_step > step
    res = serve("--run-dir", str(run), "--seed", "5")  # another experiment: refused, and says how
    assert res.returncode == 2 and "--fresh" in res.stderr and "seed 0" in res.stderr
    proc, url, lines = serve_on(run, "--paused", "--fresh")
    try:
        assert httpx.get(url + "api/status").json()["steps"] == 0
        assert any(p.name.startswith("checkpoints-") for p in run.iterdir())  # put aside, not deleted
    finally:
        stop(proc, lines)


def test_resume_in_process_settings_uploads_and_new_experiments(tmp_path):
    from app.checkpoints import SETTINGS_FILE, resume
    from app.commands.serve import open_run
    from core.files.checkpoints import list_checkpoints
    from core.params import Params

    run = str(tmp_path / "run")
    serve = ServeSettings(viser=False, autostart=False, run_dir=run, checkpoint_interval_s=3600)
    services = Services(serve, TrainSettings(fields=8, dt=100))
    table = np.random.default_rng(3).random((S.N_STATES, 9))
    with TestClient(create_app(services=services)) as c:
        for _ in range(3):
            c.post("/api/control/step", params={"unit": "attempt"})
        assert c.put("/api/qtable", content=qtable_npz_bytes(table)).status_code == 200
        assert c.put("/api/settings", json={"mode": "watch", "policy": "uploaded"}).status_code == 200
        steps = c.get("/api/status").json()["learner"]["steps"]
    found = resume(run, Params())
    assert found.trainer.primitives == steps and found.settings.policy == "uploaded"
    np.testing.assert_array_equal(found.uploaded_q, table)
    np.testing.assert_array_equal(found.trainer.q, table)

    # a reset: the new experiment's step-0 checkpoint replaces the old run's (larger steps)
    session = open_run(run, {}, False, Params())
    services = Services(serve, session=session)
    with TestClient(create_app(services=services)) as c:
        assert c.get("/api/status").json()["driver"] == "uploaded"
        c.post("/api/control/reset")
        time.sleep(0.5)
    assert [s for s, _ in list_checkpoints(str(tmp_path / "run" / "checkpoints"))] == [0]
    assert resume(run, Params()).trainer.primitives == 0

    # damaged newest file: passed over (and set aside); serve.json not matching: the checkpoint's own config
    ck = tmp_path / "run" / "checkpoints"
    newest = sorted(ck.glob("ckpt-*.npz"))[-1]
    (ck / "ckpt-999999999999999.npz").write_bytes(newest.read_bytes()[:1000])
    (tmp_path / "run" / SETTINGS_FILE).write_text("{not json")
    found = resume(run, Params())
    assert found.refused and "999999999999999" in found.refused[0][0]
    assert (ck / "ckpt-999999999999999.npz.refused").exists()
    assert found.settings.mode == "fast"  # from the config: serve.json was unreadable
