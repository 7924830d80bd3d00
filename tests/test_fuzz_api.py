"""Property-based fuzzing of the API from its own OpenAPI schema (schemathesis + hypothesis),
in process against the FastAPI app with its worker thread running: valid and invalid
requests to every operation, at least 1,000 of them, and not one 5xx answer. A command
that raised inside the worker comes back as a 400 "<command> failed: ..."; that is a bug
too, and fails here.

The budget is bounded (examples per operation, no shrinking past a failure's first
example, a small training set-up); the run takes about a minute on the 2-core CI machine.
"""
from __future__ import annotations

import time

import schemathesis
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from schemathesis import GenerationMode

from app.api import create_app
from app.services import Services
from app.settings import ServeSettings, TrainSettings

MIN_REQUESTS = 1000
TIME_BUDGET_S = 85.0
EXAMPLES = 90  # per operation (valid and invalid cases drawn together); one for an operation without inputs
# after a fuzzed settings change, back to a layout that steps in milliseconds, so the budget
# goes into requests rather than into 4096-field trainers with the vision mapper
SMALL = {"fields": 4, "mapper": "geometric", "mode": "fast", "noise": "none"}
TOKEN = "fuzz-token-0123"


def make_app(token=None):
    serve = ServeSettings(viser=False, autostart=False, snapshot_hz=20.0, step_budget_s=0.2, stream_max_s=0.1,
                          token=token)
    services = Services(serve, TrainSettings(fields=4, dt=50))
    return create_app(services=services), services


def fuzz(app, services, examples: int, deadline: float, headers=None) -> tuple[dict[str, int], dict[int, int]]:
    """Every operation, valid and invalid cases; returns (requests per operation, answers per status)."""
    schema = schemathesis.openapi.from_asgi("/openapi.json", app)
    counts: dict[str, int] = {}
    failures: list[str] = []
    times = {}
    codes: dict[int, int] = {}
    for result in schema.get_all_operations():
        op = result.ok()
        label = f"{op.method.upper()} {op.path}"
        strategy = st.one_of(op.as_strategy(generation_mode=GenerationMode.POSITIVE),
                             op.as_strategy(generation_mode=GenerationMode.NEGATIVE))

        @settings(max_examples=examples, deadline=None, database=None, derandomize=True,
                  phases=[Phase.explicit, Phase.generate], suppress_health_check=list(HealthCheck))
        @given(case=strategy)
        def run(case):
            if time.monotonic() > deadline:
                return
            response = case.call(headers=headers)
            counts[label] = counts.get(label, 0) + 1
            codes[response.status_code] = codes.get(response.status_code, 0) + 1
            text = response.content[:300].decode("utf-8", "replace")
            if response.status_code >= 500 or (response.status_code == 400 and " failed: " in text):
                failures.append(f"{label} -> {response.status_code} {text}\n  {case.as_curl_command()}")
            guarded = op.method.upper() != "GET" or op.path == "/api/auth"
            if services.settings.token and not headers and guarded and response.status_code < 300:
                failures.append(f"{label} accepted without the token: {case.as_curl_command()}")
            if op.path == "/api/settings" and op.method.upper() == "PUT" and response.status_code == 200:
                worker = services.worker
                small = {k: v for k, v in SMALL.items() if worker.snapshot.settings[k] != v}
                if small:
                    worker.call("settings", small)

        t_op = time.monotonic()
        run()
        times[label] = time.monotonic() - t_op
    print("fuzz_api per operation (requests, seconds):", {k: (counts.get(k), round(v, 1)) for k, v in times.items()})
    assert not failures, f"{len(failures)} bad answers:\n" + "\n".join(failures[:20])
    return counts, dict(sorted(codes.items()))


def test_fuzz_the_api_from_its_schema_no_5xx():
    app, services = make_app()
    t0 = time.monotonic()
    counts, codes = fuzz(app, services, EXAMPLES, t0 + TIME_BUDGET_S)
    total = sum(counts.values())
    print(f"fuzz_api requests={total} operations={len(counts)} seconds={time.monotonic() - t0:.1f} statuses={codes}")
    assert len(counts) == len(list(schemathesis.openapi.from_asgi("/openapi.json", app).get_all_operations()))
    assert total >= MIN_REQUESTS, counts


def test_fuzz_with_a_token_and_made_up_credentials_no_5xx():
    """With a token set, the generated requests carry whatever auth headers hypothesis
    makes up (or none): refusals are 401, never a 5xx."""
    app, services = make_app(TOKEN)
    counts, codes = fuzz(app, services, 8, time.monotonic() + 20.0)
    print(f"fuzz_api with token: requests={sum(counts.values())} statuses={codes}")
    assert sum(counts.values()) >= 100 and codes.get(401, 0) >= 50


def test_hot_paths_answer_as_the_routes_do():
    """GET /api/status and /api/camera.png skip FastAPI (app/api/hot.py); with a dependency
    override they go through the routes: the two answers must be the same bytes."""
    from fastapi.testclient import TestClient

    from app.api.dependencies import get_worker

    app, services = make_app()
    with TestClient(app) as c:
        c.post("/api/control/step")
        for path in ("/api/status", "/api/camera.png", "/api/camera.png?v=17"):
            hot = c.get(path)
            app.dependency_overrides[get_worker] = lambda: services.worker  # the same worker, through the route
            try:
                routed = c.get(path)
            finally:
                app.dependency_overrides.clear()
            assert hot.status_code == routed.status_code == 200
            assert hot.content == routed.content, path
            drop = {"date", "server"}
            assert {k: v for k, v in hot.headers.items() if k not in drop} == \
                   {k: v for k, v in routed.headers.items() if k not in drop}, path
        # other queries and HEAD go to the routes
        assert c.get("/api/camera.png", params={"annotated": "nonsense"}).status_code == 422
        assert c.get("/api/status", params={"x": "1"}).status_code == 200
