"""The Q-table and Eqn 3, batched; the Q-table file format.

Eqn 3: Q(s,a) <- (1 - alpha) Q(s,a) + alpha (r + gamma max_a' Q(s',a')).
Many fields update in one step; when several updates land on the same (s, a) their
errors are averaged, so the cell moves by alpha times the mean error: a sound Q-learning
update (summing them would multiply the step size and can diverge).
"""
from __future__ import annotations

import csv
import io
import json
import os
import tempfile

import numpy as np

from . import states as S
from .actions import ACTION_LABELS, N_ACTIONS

QTABLE_VERSION = 1
MAX_QTABLE_BYTES = 1_000_000


def new_qtable() -> np.ndarray:
    """Zero-initialised 319 x 9 table (paper 3: 'usually 0')."""
    return np.zeros((S.N_STATES, N_ACTIONS))


def q_update(q: np.ndarray, s, a, r, s_next, terminal, alpha: float, gamma: float) -> np.ndarray:
    """Eqn 3 for a batch of transitions, in place; returns the TD errors.
    ``terminal``: no bootstrap from s_next (goal or out). Errors on one cell are averaged."""
    s = np.asarray(s, dtype=np.int64)
    a = np.asarray(a, dtype=np.int64)
    if s.size == 0:
        return np.zeros(0)
    target = np.asarray(r, dtype=float) + np.where(terminal, 0.0, gamma * q[s_next].max(axis=1))
    err = target - q[s, a]
    cell = s * q.shape[1] + a
    if s.size == 1:
        q[s[0], a[0]] += alpha * err[0]
        return err
    total = np.bincount(cell, weights=err, minlength=q.size)
    count = np.bincount(cell, minlength=q.size)
    hit = count > 0
    flat = q.reshape(-1)
    flat[hit] += alpha * total[hit] / count[hit]
    return err


def greedy(q: np.ndarray, s):
    return np.argmax(q[np.asarray(s)], axis=-1)


# ------------------------------------------------------------------- files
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


def save_qtable(path: str, q: np.ndarray, meta: dict | None = None) -> None:
    """Write ``q`` (319, 9), ``labels``, ``actions``, ``version`` and a JSON ``meta`` string
    to an .npz, atomically (write, fsync, rename). No pickled objects."""
    q = validate_qtable(q)
    buf = io.BytesIO()
    np.savez(buf, q=q, labels=np.array(S.LABELS, dtype="U16"), actions=np.array(ACTION_LABELS, dtype="U2"),
             version=np.array(QTABLE_VERSION), meta=np.array(json.dumps(meta or {})))
    atomic_write(path, buf.getvalue())


def qtable_npz_bytes(q: np.ndarray, meta: dict | None = None) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, q=validate_qtable(q), labels=np.array(S.LABELS, dtype="U16"),
             actions=np.array(ACTION_LABELS, dtype="U2"), version=np.array(QTABLE_VERSION),
             meta=np.array(json.dumps(meta or {})))
    return buf.getvalue()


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


def atomic_write(path: str, data: bytes, prefix: str = ".tmp-") -> None:
    """Write a whole file or nothing: temp file in the same folder, fsync, rename, then
    fsync the folder so the rename itself survives a crash."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=prefix)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    fsync_folder(folder)


def fsync_folder(folder: str) -> None:
    """fsync a folder so a rename or append in it survives a crash (best effort)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
