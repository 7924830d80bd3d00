"""Q-table uploads: one table format (319 x 9, the state labels, a version) in three
files, .npz, .csv and .json, told apart by their first bytes and validated as
core/files/qtable.py validates its own .npz (``validate_qtable``: numeric, shape, finite,
labels). Anything else is refused with a ``ValueError`` that says what is wrong; the
router turns it into a 400 and leaves the running table alone.

* **.npz** (``GET /api/qtable.npz``, ``numpy.savez``): read with ``allow_pickle=False``
  after a look at the zip directory, so a small file that unpacks to gigabytes (a zip
  bomb) is refused before anything is unpacked;
* **.csv** (``GET /api/qtable.csv``): the header ``state,label,FF,...,BB``, then the 319
  states in order, each with its label and 9 numbers;
* **.json** (``GET /api/qtable.json``): ``{"version": 1, "labels": [...], "actions":
  [...], "q": [[...], ...]}``; ``labels`` and ``actions`` are optional, and checked if given.

A pickle or a bare .npy is named as such (pickles can run code: never loaded).
"""
from __future__ import annotations

import csv
import io
import json
import zipfile

import numpy as np

from core.files.qtable import (
    MAX_QTABLE_BYTES,
    QTABLE_VERSION,
    load_qtable_bytes,
    validate_qtable,
)
from core.spaces import states as S
from core.spaces.actions import ACTION_LABELS

FORMATS = ("npz", "csv", "json")
MAX_UNPACKED_BYTES = 4 * MAX_QTABLE_BYTES
"chosen: an .npz may unpack to at most this much (our own unpacks to about 60 kB)."
MAX_MEMBERS = 16
CSV_HEADER = ["state", "label", *ACTION_LABELS]


def sniff(data: bytes) -> str:
    """The format of an upload from its first bytes: npz, csv or json (ValueError otherwise)."""
    if not data:
        raise ValueError("the upload is empty")
    if data.startswith(b"PK"):
        return "npz"
    if data.startswith(b"\x93NUMPY"):
        raise ValueError("this is a bare .npy array; upload an .npz (numpy.savez(f, q=q)), .csv or .json table")
    if data[0] == 0x80 and len(data) > 1 and 2 <= data[1] <= 5:
        raise ValueError("this is a Python pickle, which is never loaded (it can run code); "
                         "upload an .npz, .csv or .json table")
    head = data[:64].lstrip(b"\xef\xbb\xbf \t\r\n")
    if head.startswith((b"{", b"[")):
        return "json"
    try:
        data[:4096].decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError("not a Q-table file: expected an .npz (a zip), or a .csv or .json table in UTF-8") from None
    return "csv"


def parse_qtable(data: bytes) -> np.ndarray:
    """A validated (319, 9) float table from the bytes of an .npz, .csv or .json upload."""
    if len(data) > MAX_QTABLE_BYTES:
        raise ValueError(f"file larger than {MAX_QTABLE_BYTES} bytes")
    kind = sniff(data)
    if kind == "npz":
        return parse_npz(data)
    if kind == "json":
        return parse_json(data)
    return parse_csv(data)


def parse_npz(data: bytes) -> np.ndarray:
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            infos = z.infolist()
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:
        raise ValueError(f"not a readable .npz file (a truncated or damaged zip?): {exc}") from None
    if len(infos) > MAX_MEMBERS:
        raise ValueError(f"the .npz holds {len(infos)} arrays; a Q-table has at most {MAX_MEMBERS}")
    unpacked = sum(i.file_size for i in infos)
    if unpacked > MAX_UNPACKED_BYTES:
        raise ValueError(f"the .npz unpacks to {unpacked} bytes, more than {MAX_UNPACKED_BYTES}")
    try:
        return load_qtable_bytes(data)
    except ValueError as exc:
        if "allow_pickle" in str(exc):
            raise ValueError("the .npz holds Python objects (pickled arrays), which are never loaded; "
                             "q must be a numeric array") from None
        raise


def _check_version(v) -> None:
    if isinstance(v, bool) or not isinstance(v, int):
        raise ValueError(f"version must be an integer, got {v!r}")
    if v > QTABLE_VERSION:
        raise ValueError(f"Q-table version {v} is newer than this program's {QTABLE_VERSION}")


def parse_json(data: bytes) -> np.ndarray:
    try:
        doc = json.loads(data.decode("utf-8-sig"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ValueError(f"not valid JSON: {exc}") from None
    if not isinstance(doc, dict) or "q" not in doc:
        raise ValueError('a JSON Q-table is an object with "q" (319 lists of 9 numbers), as GET /api/qtable.json gives')
    if "version" in doc:
        _check_version(doc["version"])
    if "actions" in doc and doc["actions"] != list(ACTION_LABELS):
        raise ValueError(f"actions must be {list(ACTION_LABELS)}")
    rows = doc["q"]
    if not isinstance(rows, list) or not all(isinstance(r, list) for r in rows):
        raise ValueError("q must be a list of rows (lists of numbers)")
    if any(not isinstance(v, (int, float)) or isinstance(v, bool) for r in rows for v in r):
        raise ValueError("q must hold numbers only")
    if len({len(r) for r in rows}) > 1:
        raise ValueError("q rows have different lengths")
    labels = doc.get("labels")
    if labels is not None and (not isinstance(labels, list) or not all(isinstance(x, str) for x in labels)):
        raise ValueError("labels must be a list of strings")
    try:
        q = np.array(rows, dtype=np.float64) if rows else np.zeros((0,))
    except OverflowError:  # a huge integer
        raise ValueError("q contains NaN or infinite values") from None
    return validate_qtable(q, labels)


def parse_csv(data: bytes) -> np.ndarray:
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"a CSV table must be UTF-8 text ({exc.reason} at byte {exc.start})") from None
    rows = list(csv.reader(io.StringIO(text)))
    if not rows or [c.strip() for c in rows[0]] != CSV_HEADER:
        raise ValueError("not an .npz, .json or .csv Q-table: the first line is not the CSV header "
                         f"{','.join(CSV_HEADER)} (as GET /api/qtable.csv gives)")
    body = [r for r in rows[1:] if any(c.strip() for c in r)]
    if len(body) > S.N_STATES:
        raise ValueError(f"q must have shape ({S.N_STATES}, {len(ACTION_LABELS)}), got {len(body)} rows")
    q = np.empty((len(body), len(ACTION_LABELS)))
    for i, r in enumerate(body):
        line = i + 2
        if len(r) != len(CSV_HEADER):
            raise ValueError(f"line {line}: {len(r)} columns, expected {len(CSV_HEADER)} (a truncated file?)")
        if r[0].strip() != str(i):
            raise ValueError(f"line {line}: state {r[0]!r}, expected {i} (states in order 0..{S.N_STATES - 1})")
        if r[1].strip() != S.LABELS[i]:
            raise ValueError(f"line {line}: label {r[1]!r} does not match state {i}'s {S.LABELS[i]!r}")
        try:
            q[i] = [float(c) for c in r[2:]]
        except ValueError:
            raise ValueError(f"line {line}: Q values must be numbers") from None
    if len(body) != S.N_STATES:
        raise ValueError(f"q must have shape ({S.N_STATES}, {len(ACTION_LABELS)}), got {len(body)} rows"
                         " (a truncated file?)")
    return validate_qtable(q)
