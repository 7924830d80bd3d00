"""The Q-table file: an .npz with ``q`` (319, 9), ``labels``, ``actions``, ``version`` and a
JSON ``meta`` string; no pickled objects. Also its CSV and JSON forms, and the one loader
every reader uses (the CLI's ``--qtable``, the dashboard's upload, the checkpoints):
``parse_qtable_bytes`` for bytes, ``load_qtable_any`` for a path.

The three forms, told apart by their first bytes (not the file's name):

* **.npz** (``save_qtable``, ``GET /api/qtable.npz``): read with ``allow_pickle=False``
  after a look at the zip directory, so a small file that unpacks to gigabytes (a zip
  bomb) is refused before anything is unpacked;
* **.csv** (``qtable_csv``, ``GET /api/qtable.csv``): the header ``state,label,FF,...,BB``,
  then the 319 states in order, each with its label and 9 numbers;
* **.json** (``qtable_json``, ``GET /api/qtable.json``): ``{"version": 1, "labels": [...],
  "actions": [...], "q": [[...], ...]}``; ``labels`` and ``actions`` are optional, and
  checked if given.

Every refusal is a ``ValueError`` of one line that says what is wrong (``load_qtable_any``
puts the path in front). A pickle or a bare .npy is named as such (pickles can run code:
never loaded).
"""
from __future__ import annotations

import csv
import errno
import io
import json
import os
import zipfile

import numpy as np

from core.files.atomic import atomic_write
from core.spaces import states as S
from core.spaces.actions import ACTION_LABELS, N_ACTIONS

QTABLE_VERSION = 1
MAX_QTABLE_BYTES = 1_000_000
MAX_UNPACKED_BYTES = 4 * MAX_QTABLE_BYTES
"chosen: an .npz may unpack to at most this much (our own unpacks to about 60 kB)."
MAX_MEMBERS = 16
FORMATS = ("npz", "csv", "json")
CSV_HEADER = ["state", "label", *ACTION_LABELS]
RUN_QTABLE = "qtable.npz"
"the Q-table of a run folder (lemsoccer train --out DIR writes DIR/qtable.npz)."
PICKLED = "holds pickled Python objects, which are never loaded (they can run code)"


def validate_qtable(q, labels=None) -> np.ndarray:
    """Raise ValueError unless q is a finite float (319, 9) table with matching labels."""
    q = np.asarray(q)
    if q.dtype == object or not np.issubdtype(q.dtype, np.floating) and not np.issubdtype(q.dtype, np.integer):
        raise ValueError(f"q must be a numeric array, got dtype {q.dtype}")
    if q.shape != (S.N_STATES, N_ACTIONS):
        raise ValueError(f"q must have shape ({S.N_STATES}, {N_ACTIONS}), got {q.shape}")
    q = q.astype(np.float64)
    if not np.all(np.isfinite(q)):
        raise ValueError("q contains NaN or infinite values")
    if labels is not None:
        labels = [str(x) for x in np.asarray(labels).reshape(-1)]
        if len(labels) != S.N_STATES or any(a != b for a, b in zip(labels, S.LABELS)):
            raise ValueError("state labels do not match this program's 319 states")
    return q


def qtable_npz_bytes(q: np.ndarray, meta: dict | None = None) -> bytes:
    """The .npz file's bytes: ``q`` (319, 9), ``labels``, ``actions``, ``version``, JSON ``meta``."""
    buf = io.BytesIO()
    np.savez(buf, q=validate_qtable(q), labels=np.array(S.LABELS, dtype="U16"),
             actions=np.array(ACTION_LABELS, dtype="U2"), version=np.array(QTABLE_VERSION),
             meta=np.array(json.dumps(meta or {})))
    return buf.getvalue()


def save_qtable(path: str, q: np.ndarray, meta: dict | None = None) -> None:
    """Write the Q-table file atomically (write, fsync, rename). No pickled objects."""
    atomic_write(path, qtable_npz_bytes(q, meta))


def qtable_csv(q: np.ndarray) -> str:
    out = io.StringIO()
    w = csv.writer(out)
    w.writerow(CSV_HEADER)
    for s in range(S.N_STATES):
        w.writerow([s, S.LABELS[s], *(repr(float(v)) for v in q[s])])
    return out.getvalue()


def qtable_json(q: np.ndarray) -> dict:
    return {"version": QTABLE_VERSION, "labels": list(S.LABELS), "actions": list(ACTION_LABELS),
            "q": [[float(v) for v in row] for row in q]}


# ----------------------------------------------------------------- reading


def sniff(data: bytes) -> str:
    """The format of a Q-table file from its first bytes: npz, csv or json (ValueError otherwise)."""
    if not data:
        raise ValueError("the file is empty")
    if data.startswith(b"PK"):
        return "npz"
    if data.startswith(b"\x93NUMPY"):
        raise ValueError("this is a bare .npy array; give an .npz (numpy.savez(f, q=q)), .csv or .json table")
    if data[0] == 0x80 and len(data) > 1 and 2 <= data[1] <= 5:
        raise ValueError("this is a Python pickle, which is never loaded (it can run code); "
                         "give an .npz, .csv or .json table")
    head = data[:64].lstrip(b"\xef\xbb\xbf \t\r\n")
    if head.startswith((b"{", b"[")):
        return "json"
    try:
        data[:4096].decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError("not a Q-table file: expected an .npz (a zip), or a .csv or .json table in UTF-8") from None
    return "csv"


def parse_qtable_bytes(data: bytes, filename: str | None = None) -> np.ndarray:
    """A validated (319, 9) float table from the bytes of an .npz, .csv or .json file (the
    format read from the bytes). A refusal is a one-line ValueError, after ``filename: `` if given."""
    try:
        if len(data) > MAX_QTABLE_BYTES:
            raise ValueError(f"file larger than {MAX_QTABLE_BYTES} bytes")
        kind = sniff(data)
        return {"npz": load_qtable_bytes, "json": _parse_json, "csv": _parse_csv}[kind](data)
    except ValueError as exc:
        if filename is None:
            raise
        raise ValueError(f"{filename}: {exc}") from None


def load_qtable_bytes(data: bytes) -> np.ndarray:
    """Parse and validate an .npz Q-table from bytes (zip directory checked first, allow_pickle=False)."""
    if len(data) > MAX_QTABLE_BYTES:
        raise ValueError(f"file larger than {MAX_QTABLE_BYTES} bytes")
    if not data.startswith(b"PK\x03\x04"):
        raise ValueError("not an .npz file (an .npz is a zip archive)")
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
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            if "q" not in z.files:
                raise ValueError("npz has no array 'q'")
            q = z["q"]
            labels = z["labels"] if "labels" in z.files else None
            version = z["version"] if "version" in z.files else None
    except ValueError as exc:
        if "allow_pickle" in str(exc):  # numpy's words for an object array
            raise ValueError(f"the .npz {PICKLED}; its arrays must hold numbers or text") from None
        raise ValueError(" ".join(str(exc).split())) from None  # one line
    except Exception as exc:  # zipfile.BadZipFile, EOFError, OSError ...
        raise ValueError(f"not a readable .npz file: {' '.join(str(exc).split())}") from None
    if version is not None:
        if version.shape != () or not np.issubdtype(version.dtype, np.integer):
            raise ValueError(f"version must be an integer, got {version.dtype} of shape {version.shape}")
        _check_version(int(version))
    return validate_qtable(q, labels)


def _check_version(v) -> None:
    if isinstance(v, bool) or not isinstance(v, int):
        raise ValueError(f"version must be an integer, got {v!r}")
    if v > QTABLE_VERSION:
        raise ValueError(f"Q-table version {v} is newer than this program's {QTABLE_VERSION}")


def _parse_json(data: bytes) -> np.ndarray:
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


def _parse_csv(data: bytes) -> np.ndarray:
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"a CSV table must be UTF-8 text ({exc.reason} at byte {exc.start})") from None
    try:
        rows = list(csv.reader(io.StringIO(text)))
    except csv.Error as exc:
        raise ValueError(f"not a readable CSV table: {exc}") from None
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


def qtable_path(path: str) -> str:
    """The file a ``--qtable PATH`` means: PATH itself, or PATH/qtable.npz for a (run) folder."""
    if os.path.isdir(path):
        inner = os.path.join(path, RUN_QTABLE)
        if not os.path.lexists(inner):
            raise ValueError(f"{path}: a folder without {RUN_QTABLE} (give a run folder of lemsoccer train, "
                             "or an .npz, .csv or .json file)")
        return inner
    return path


def load_qtable_any(path: str) -> np.ndarray:
    """The validated table of a run folder (its qtable.npz), an .npz, a .csv or a .json file.
    Every refusal, an unreadable file included, is a one-line ValueError naming the file."""
    path = os.fspath(path)
    file = qtable_path(path)
    try:
        with open(file, "rb") as fh:
            data = fh.read(MAX_QTABLE_BYTES + 1)
    except OSError as exc:
        why = {errno.ENOENT: "no such file or folder", errno.EACCES: "permission denied",
               errno.EPERM: "permission denied", errno.EISDIR: "a folder, not a Q-table file",
               }.get(exc.errno, exc.strerror or str(exc))
        if exc.errno == errno.ENOENT and os.path.islink(file):
            why = "a broken link"
        raise ValueError(f"{file}: {why}") from None
    return parse_qtable_bytes(data, file)


load_qtable = load_qtable_any
"the one loader under its old name (core/experiments, app/checkpoints.py)."
