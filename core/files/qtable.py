"""The Q-table file: an .npz with ``q`` (319, 9), ``labels``, ``actions``, ``version`` and a
JSON ``meta`` string; no pickled objects. Also its CSV and JSON forms, and the checks
every reader applies (the CLI's ``--qtable`` and the dashboard's upload alike)."""
from __future__ import annotations

import csv
import io
import json

import numpy as np

from core.files.atomic import atomic_write
from core.spaces import states as S
from core.spaces.actions import ACTION_LABELS, N_ACTIONS

QTABLE_VERSION = 1
MAX_QTABLE_BYTES = 1_000_000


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


def load_qtable_bytes(data: bytes) -> np.ndarray:
    """Parse and validate an .npz Q-table from bytes (allow_pickle=False)."""
    if len(data) > MAX_QTABLE_BYTES:
        raise ValueError(f"file larger than {MAX_QTABLE_BYTES} bytes")
    if not data.startswith(b"PK\x03\x04"):
        raise ValueError("not an .npz file (an .npz is a zip archive)")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            if "q" not in z.files:
                raise ValueError("npz has no array 'q'")
            q = z["q"]
            labels = z["labels"] if "labels" in z.files else None
            if "version" in z.files and int(z["version"]) > QTABLE_VERSION:
                raise ValueError(f"Q-table version {int(z['version'])} is newer than this program's {QTABLE_VERSION}")
    except ValueError:
        raise
    except Exception as exc:  # zipfile.BadZipFile, EOFError, OSError ...
        raise ValueError(f"not a readable .npz file: {exc}") from None
    return validate_qtable(q, labels)


def load_qtable(path: str) -> np.ndarray:
    with open(path, "rb") as fh:
        data = fh.read(MAX_QTABLE_BYTES + 1)
    return load_qtable_bytes(data)


def qtable_csv(q: np.ndarray) -> str:
    out = io.StringIO()
    w = csv.writer(out)
    w.writerow(["state", "label", *ACTION_LABELS])
    for s in range(S.N_STATES):
        w.writerow([s, S.LABELS[s], *(repr(float(v)) for v in q[s])])
    return out.getvalue()


def qtable_json(q: np.ndarray) -> dict:
    return {"version": QTABLE_VERSION, "labels": list(S.LABELS), "actions": list(ACTION_LABELS),
            "q": [[float(v) for v in row] for row in q]}
