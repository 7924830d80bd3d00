"""The OpenAPI schema documents every route's answer: a JSON route names its model, a
file or stream route its content type; and the answers the app really gives fit the
models (the status route and the metrics send pre-encoded JSON, so nothing else checks
them)."""
from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.api import create_app
from app.api.schemas import Auth, Config, Field0, Learner, Metrics, QTableJSON, Status, Uploaded
from app.services import Services
from app.settings import ServeSettings, TrainSettings
from core.files.qtable import qtable_npz_bytes
from core.spaces import states as S

FILE_TYPES = {"application/octet-stream", "image/png", "text/csv", "text/event-stream", "text/html"}


@pytest.fixture(scope="module")
def client():
    services = Services(ServeSettings(viser=False, autostart=False), TrainSettings(fields=4, dt=50))
    with TestClient(create_app(services=services)) as c:
        yield c


@pytest.fixture(scope="module")
def spec(client) -> dict:
    return client.get("/openapi.json").json()


def operations(spec):
    for path, ops in spec["paths"].items():
        for method, op in ops.items():
            yield method.upper(), path, op


def test_every_route_documents_its_200_answer(spec):
    schemas = spec["components"]["schemas"]
    ops = list(operations(spec))
    assert len(ops) >= 19, [(m, p) for m, p, _ in ops]
    for method, path, op in ops:
        content = op["responses"].get("200", {}).get("content")
        assert content, f"{method} {path}: no content for 200"
        for media_type, body in content.items():
            schema = body.get("schema")
            assert schema, f"{method} {path}: {media_type} without a schema"
            if media_type == "application/json":
                assert "$ref" in schema, f"{method} {path}: JSON without a named model: {schema}"
                model = schemas[schema["$ref"].rsplit("/", 1)[-1]]
                assert model.get("properties"), f"{method} {path}: model without fields"
                for name, field in model["properties"].items():
                    assert field.get("description") or "$ref" in field, f"{method} {path}: {name} has no description"
            else:
                assert media_type in FILE_TYPES and schema.get("type") == "string", (method, path, media_type)


def test_the_documented_pages_and_files(spec):
    content = {(m, p): set(op["responses"]["200"]["content"]) for m, p, op in operations(spec)}
    assert content[("GET", "/")] == {"text/html"}
    assert content[("GET", "/api/camera.png")] == {"image/png"}
    assert content[("GET", "/api/qtable.npz")] == {"application/octet-stream"}
    assert content[("GET", "/api/qtable.csv")] == {"text/csv"}
    assert content[("GET", "/api/stream")] == {"text/event-stream"}
    assert content[("GET", "/api/metrics")] == {"application/json", "text/csv"}
    ref = spec["paths"]["/api/status"]["get"]["responses"]["200"]["content"]["application/json"]["schema"]["$ref"]
    assert ref.endswith("/Status")


def names_every_key(model, payload: dict) -> None:
    assert set(payload) == set(model.model_fields), (model.__name__, set(payload) ^ set(model.model_fields))


def test_the_answers_fit_their_models(client):
    for _ in range(3):
        step = client.post("/api/control/step", params={"unit": "attempt"})
        assert step.status_code == 200
    status = client.get("/api/status").json()
    for payload in (status, step.json()):
        Status.model_validate(payload)
        names_every_key(Status, payload)
        names_every_key(Learner, payload["learner"])
        names_every_key(Field0, payload["field0"])
    assert step.json()["version"] <= status["version"]
    names_every_key(Config, Config.model_validate(client.get("/api/config").json()).model_dump())
    Auth.model_validate(client.get("/api/auth").json())
    TrainSettings.model_validate(client.get("/api/settings").json())
    QTableJSON.model_validate(client.get("/api/qtable.json").json())
    metrics = client.get("/api/metrics").json()
    Metrics.model_validate(metrics)
    assert metrics["metrics"] and set(metrics["metrics"][0]) == set(metrics["columns"])
    r = client.put("/api/qtable", content=qtable_npz_bytes(np.full((S.N_STATES, 9), 0.25)))
    assert r.status_code == 200, r.text
    names_every_key(Uploaded, Uploaded.model_validate(r.json()).model_dump())
    with client.stream("GET", "/api/stream", params={"limit": 1, "interval": 0.02}) as s:
        data = next(line for line in s.iter_lines() if line.startswith("data: "))
    Status.model_validate_json(data[len("data: "):])
