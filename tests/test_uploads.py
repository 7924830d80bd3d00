"""PUT /api/qtable: the three formats round-trip, and every kind of bad file is refused
with a 4xx whose message says what is wrong, the running table left as it was."""
from __future__ import annotations

import io
import json
import pickle
import zipfile

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.api import create_app
from app.services import Services
from app.settings import ServeSettings, TrainSettings
from app.uploads import parse_qtable
from core.files.qtable import (
    MAX_QTABLE_BYTES,
    QTABLE_VERSION,
    load_qtable_bytes,
    qtable_csv,
    qtable_json,
    qtable_npz_bytes,
)
from core.spaces import states as S

SHAPE = (S.N_STATES, 9)
TABLE = np.random.default_rng(7).normal(size=SHAPE)


@pytest.fixture(scope="module")
def client():
    services = Services(ServeSettings(viser=False, autostart=False), TrainSettings(fields=4))
    with TestClient(create_app(services=services)) as c:
        yield c


@pytest.fixture
def loaded(client):
    """The client with TABLE as its running Q-table."""
    r = client.put("/api/qtable", content=qtable_npz_bytes(TABLE))
    assert r.status_code == 200, r.text
    return client


def running_table(client) -> np.ndarray:
    return load_qtable_bytes(client.get("/api/qtable.npz").content)


def npz(**arrays) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def with_value(v) -> np.ndarray:
    q = TABLE.copy()
    q[5, 3] = v
    return q


def csv_bytes(q) -> bytes:
    return qtable_csv(q).encode()


def json_bytes(doc) -> bytes:
    return json.dumps(doc).encode()  # json.dumps writes NaN and Infinity (allow_nan): the loader must refuse them


def csv_lines(q=TABLE) -> list[str]:
    return qtable_csv(q).splitlines()


bomb = io.BytesIO()
np.savez_compressed(bomb, q=np.zeros(SHAPE), junk=np.zeros(2_000_000))  # 16 MB unpacked, a few kB packed
new_labels = list(S.LABELS)
new_labels[0] = "nonsense"

BAD = {
    # .npz
    "npz wrong shape": (npz(q=np.zeros((10, 9))), 400, "shape"),
    "npz transposed": (npz(q=np.zeros((9, S.N_STATES))), 400, "shape"),
    "npz NaN": (npz(q=with_value(np.nan)), 400, "NaN"),
    "npz inf": (npz(q=with_value(np.inf)), 400, "infinite"),
    "npz -inf": (npz(q=with_value(-np.inf)), 400, "infinite"),
    "npz object array": (npz(q=np.array([[object()] * 9] * S.N_STATES, dtype=object)), 400, "Python objects"),
    "npz strings": (npz(q=np.full(SHAPE, "x")), 400, "numeric"),
    "npz complex": (npz(q=np.zeros(SHAPE, complex)), 400, "numeric"),
    "npz no q": (npz(table=TABLE), 400, "no array 'q'"),
    "npz wrong labels": (npz(q=TABLE, labels=np.array(new_labels)), 400, "labels"),
    "npz newer version": (npz(q=TABLE, version=np.array(QTABLE_VERSION + 1)), 400, "newer"),
    "npz truncated": (qtable_npz_bytes(TABLE)[:4000], 400, "truncated"),
    "npz cut to its header": (qtable_npz_bytes(TABLE)[:100], 400, "npz"),
    "npz zip bomb": (bomb.getvalue(), 400, "unpacks to"),
    "zip that is no npz": (b"PK\x03\x04 this is no zip archive", 400, "npz"),
    "bare npy": (b"\x93NUMPY\x01\x00" + b" " * 100, 400, ".npy"),
    "pickle": (pickle.dumps(TABLE), 400, "pickle"),
    "pickle of a dict": (pickle.dumps({"q": TABLE}, protocol=2), 400, "pickle"),
    "binary junk": (bytes(range(256)) * 8, 400, "not a Q-table file"),
    "empty": (b"", 400, "empty"),
    "over the size limit": (b"x" * (MAX_QTABLE_BYTES + 1), 413, "larger"),
    # .csv
    "csv wrong shape (rows)": ("\n".join(csv_lines()[:100]).encode(), 400, "shape"),
    "csv wrong shape (columns)": ("\n".join(line + ",0" for line in csv_lines()).encode(), 400, "header"),
    "csv NaN": (csv_bytes(with_value(np.nan)), 400, "NaN"),
    "csv inf": (csv_bytes(with_value(np.inf)), 400, "infinite"),
    "csv truncated": (csv_bytes(TABLE)[: len(csv_bytes(TABLE)) // 2], 400, "line"),
    "csv no header": ("\n".join(csv_lines()[1:]).encode(), 400, "header"),
    "csv wrong label": (csv_bytes(TABLE).replace(S.LABELS[3].encode(), S.LABELS[10].encode(), 1), 400, "label"),
    "csv states out of order": ("\n".join([csv_lines()[0], csv_lines()[2], csv_lines()[1], *csv_lines()[3:]]).encode(),
                                400, "in order"),
    "csv not a number": (csv_bytes(with_value(123.25)).replace(b"123.25", b"lots"), 400, "line 7: Q values must be numbers"),
    "csv not UTF-8": (csv_lines()[0].encode() + b"\n0,\xff\xfe\n", 400, "UTF-8"),
    # .json
    "json wrong shape": (json_bytes({"version": 1, "q": [[0.0] * 9] * 10}), 400, "shape"),
    "json ragged": (json_bytes({"version": 1, "q": [[0.0] * 9] * 318 + [[0.0] * 8]}), 400, "lengths"),
    "json NaN": (json_bytes({"version": 1, "q": with_value(np.nan).tolist()}), 400, "NaN"),
    "json Infinity": (json_bytes({"version": 1, "q": with_value(np.inf).tolist()}), 400, "infinite"),
    "json 1e999": (json_bytes({"version": 1, "q": with_value(123.25).tolist()}).replace(b"123.25", b"1e999"), 400,
                   "infinite"),
    "json huge integer": (json_bytes({"version": 1, "q": [[10**400] + [0] * 8] * S.N_STATES}), 400, "infinite"),
    "json strings": (json_bytes({"version": 1, "q": [["1"] * 9] * S.N_STATES}), 400, "numbers"),
    "json booleans": (json_bytes({"version": 1, "q": [[True] * 9] * S.N_STATES}), 400, "numbers"),
    "json nulls": (json_bytes({"version": 1, "q": [[None] * 9] * S.N_STATES}), 400, "numbers"),
    "json newer version": (json_bytes({**qtable_json(TABLE), "version": QTABLE_VERSION + 1}), 400, "newer"),
    "json version not a number": (json_bytes({**qtable_json(TABLE), "version": "1"}), 400, "version"),
    "json wrong labels": (json_bytes({**qtable_json(TABLE), "labels": new_labels}), 400, "labels"),
    "json wrong actions": (json_bytes({**qtable_json(TABLE), "actions": ["FF"] * 9}), 400, "actions"),
    "json no q": (json_bytes({"version": 1, "table": TABLE.tolist()}), 400, '"q"'),
    "json a list": (json_bytes(TABLE.tolist()), 400, '"q"'),
    "json truncated": (json_bytes(qtable_json(TABLE))[:5000], 400, "not valid JSON"),
    "json nested too deep": (b"[" * 200_000 + b"]" * 200_000, 400, "JSON"),
}


@pytest.mark.parametrize("name", list(BAD))
def test_bad_upload_refused_with_reason_and_table_unchanged(loaded, name):
    payload, code, words = BAD[name]
    r = loaded.put("/api/qtable", content=payload, headers={"content-type": "application/octet-stream"})
    assert r.status_code == code, (name, r.text)
    detail = r.json()["detail"]
    assert isinstance(detail, str) and words in detail, (name, detail)
    np.testing.assert_array_equal(running_table(loaded), TABLE)


@pytest.mark.parametrize("name", ["npz NaN", "csv wrong label", "json Infinity", "pickle", "npz truncated",
                                  "over the size limit"])
def test_bad_multipart_upload_refused_too(loaded, name):
    payload, code, words = BAD[name]
    r = loaded.put("/api/qtable", files={"file": ("q.bin", payload, "application/octet-stream")})
    assert r.status_code == code and words in r.json()["detail"], (name, r.text)
    np.testing.assert_array_equal(running_table(loaded), TABLE)


def test_malformed_multipart_refused(loaded):
    r = loaded.put("/api/qtable", content=b"--x\r\n\r\n", headers={"content-type": "multipart/form-data"})
    assert r.status_code == 400 and "multipart" in r.json()["detail"]
    r = loaded.put("/api/qtable", files={"other": ("q.npz", qtable_npz_bytes(TABLE * 2))})
    assert r.status_code == 400 and "'file'" in r.json()["detail"]
    np.testing.assert_array_equal(running_table(loaded), TABLE)


def test_content_length_over_the_limit_is_refused_before_reading(loaded):
    def body():  # a generator: the client sends the declared length, the server must not wait for it
        yield b"x" * 10

    r = loaded.put("/api/qtable", content=body(), headers={"content-length": str(50 * MAX_QTABLE_BYTES)})
    assert r.status_code == 413
    np.testing.assert_array_equal(running_table(loaded), TABLE)


@pytest.mark.parametrize("fmt", ["npz", "csv", "json"])
def test_each_format_round_trips(loaded, fmt):
    q = TABLE[::-1].copy()
    raw = loaded.get(f"/api/qtable.{fmt}").content  # the download of the running table
    assert parse_qtable(raw).tobytes() == TABLE.tobytes()  # exact: CSV and JSON write repr(float)
    data = {"npz": qtable_npz_bytes(q), "csv": csv_bytes(q), "json": json_bytes(qtable_json(q))}[fmt]
    r = loaded.put("/api/qtable", content=data)
    assert r.status_code == 200 and r.json()["format"] == fmt, r.text
    np.testing.assert_array_equal(running_table(loaded), q)
    r = loaded.put("/api/qtable", files={"file": (f"q.{fmt}", data, "application/octet-stream")})
    assert r.status_code == 200


def test_minimal_json_and_integer_tables_accepted(loaded):
    r = loaded.put("/api/qtable", json={"q": [[1] * 9] * S.N_STATES})
    assert r.status_code == 200, r.text
    np.testing.assert_array_equal(running_table(loaded), np.ones(SHAPE))
    r = loaded.put("/api/qtable", content=npz(q=np.full(SHAPE, 2, dtype=np.int32)))
    assert r.status_code == 200
    np.testing.assert_array_equal(running_table(loaded), np.full(SHAPE, 2.0))


def test_zip_bomb_is_refused_without_unpacking():
    with zipfile.ZipFile(io.BytesIO(BAD["npz zip bomb"][0])) as z:
        assert sum(i.file_size for i in z.infolist()) > 10 * MAX_QTABLE_BYTES
    with pytest.raises(ValueError, match="unpacks to"):
        parse_qtable(BAD["npz zip bomb"][0])
