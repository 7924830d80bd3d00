"""Checkpoint files: ``ckpt-<step>.npz`` in a folder, each whole or absent.

A checkpoint (core/learning/trainer_state.py ``pack``) is written to a temp file in the folder,
fsynced, renamed to its name and the folder fsynced; only then are older ones deleted
(the newest ``keep`` stay), so a kill at any moment leaves the previous checkpoint
whole, at worst beside a stale temp file that the next writer removes. Reading uses
``allow_pickle=False`` and checks everything; ``find_checkpoint`` takes the newest
file that reads and checks, and names the newer ones it refused and why.
"""
from __future__ import annotations

import glob
import io
import json
import os
import re
import time
import zipfile

import numpy as np

from core.files.atomic import atomic_write

FORMAT = "lemsoccer-checkpoint"
VERSION = 1
MAX_CHECKPOINT_BYTES = 1 << 30
_NAME = re.compile(r"^ckpt-(\d{15})\.npz$")
_TEMP_PREFIX = ".tmp-ckpt-"


def checkpoint_name(step: int) -> str:
    return f"ckpt-{int(step):015d}.npz"


def list_checkpoints(folder: str) -> list[tuple[int, str]]:
    """(step, path) of the checkpoint files in ``folder``, newest first."""
    found = []
    for path in glob.glob(os.path.join(glob.escape(folder), "ckpt-*.npz")):
        m = _NAME.match(os.path.basename(path))
        if m:
            found.append((int(m.group(1)), path))
    return sorted(found, reverse=True)


def npz_bytes(members: dict[str, np.ndarray]) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **members)
    return buf.getvalue()


class CheckpointWriter:
    """``writer(step, members)`` writes ``ckpt-<step>.npz`` into ``folder`` and then deletes
    all but the newest ``keep`` checkpoints (and temp files a killed run left behind).
    Pass it to ``Trainer.run(on_checkpoint=...)``."""

    def __init__(self, folder: str, keep: int = 2):
        if keep < 1:
            raise ValueError("keep must be at least 1")
        self.folder, self.keep = folder, keep
        os.makedirs(folder, exist_ok=True)
        self.written = 0
        self.write_s: list[float] = []
        self._remove_temps()

    def __call__(self, step: int, members: dict[str, np.ndarray]) -> str:
        t0 = time.perf_counter()
        path = os.path.join(self.folder, checkpoint_name(step))
        atomic_write(path, npz_bytes(members), prefix=_TEMP_PREFIX)
        for _, old in list_checkpoints(self.folder)[self.keep:]:
            os.unlink(old)
        self.written += 1
        self.write_s.append(time.perf_counter() - t0)
        return path

    def _remove_temps(self) -> None:
        for tmp in glob.glob(os.path.join(glob.escape(self.folder), _TEMP_PREFIX + "*")):
            os.unlink(tmp)


def read_checkpoint(path: str) -> tuple[dict[str, np.ndarray], dict]:
    """Arrays and state of one checkpoint file; ValueError (with the reason) if it is not whole."""
    size = os.path.getsize(path)
    if size > MAX_CHECKPOINT_BYTES:
        raise ValueError(f"file larger than {MAX_CHECKPOINT_BYTES} bytes")
    with open(path, "rb") as fh:
        data = fh.read()
    if not data.startswith(b"PK\x03\x04"):
        raise ValueError("not an .npz file (an .npz is a zip archive)")
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as zf:  # members may be compressed: bound what they unpack to
            if sum(info.file_size for info in zf.infolist()) > MAX_CHECKPOINT_BYTES:
                raise ValueError(f"members unpack to more than {MAX_CHECKPOINT_BYTES} bytes")
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            members = {k: z[k] for k in z.files}
    except Exception as exc:  # zipfile.BadZipFile (truncated, bad CRC), pickled objects refused, EOFError ...
        raise ValueError(f"not a readable .npz file ({type(exc).__name__}: {exc})") from None
    return unpack(members)


def find_checkpoint(folder: str, accept=None):
    """The newest checkpoint in ``folder`` that reads (and that ``accept(arrays, meta)``, if
    given, does not raise ValueError on). Returns (arrays, meta, path, refused) with
    refused = [(path, reason)] for the newer files passed over. Raises FileNotFoundError
    if there is none at all, ValueError (listing the reasons) if none is usable."""
    found = list_checkpoints(folder)
    if not found:
        raise FileNotFoundError(f"no checkpoint (ckpt-*.npz) in {folder}")
    refused = []
    for _, path in found:
        try:
            arrays, meta = read_checkpoint(path)
            if accept is not None:
                accept(arrays, meta)
            return arrays, meta, path, refused
        except ValueError as exc:
            refused.append((path, str(exc)))
    raise ValueError(f"no usable checkpoint in {folder}: " + "; ".join(
        f"{os.path.basename(p)}: {why}" for p, why in refused))


def set_aside(refused: list[tuple[str, str]]) -> list[str]:
    """Rename refused checkpoint files to ``<name>.refused`` so later runs do not try them
    again (nothing is deleted). Returns the new names."""
    moved = []
    for path, _ in refused:
        if os.path.exists(path):
            os.replace(path, path + ".refused")
            moved.append(path + ".refused")
    return moved


def _json_default(v):
    if isinstance(v, np.generic):
        return v.item()
    raise TypeError(f"not JSON-able: {type(v).__name__}")


def pack(arrays: dict[str, np.ndarray], meta: dict) -> dict[str, np.ndarray]:
    """The members of a checkpoint file: the arrays plus ``state_json`` (UTF-8 bytes as uint8)."""
    blob = json.dumps(meta, default=_json_default, separators=(",", ":")).encode()
    return {**arrays, "state_json": np.frombuffer(blob, dtype=np.uint8).copy()}


def unpack(members: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], dict]:
    blob = members.get("state_json")
    if blob is None or blob.dtype != np.uint8 or blob.ndim != 1:
        raise ValueError("no state_json member")
    try:
        meta = json.loads(blob.tobytes().decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"state_json is not valid JSON ({exc})") from None
    check_header(meta)
    return {k: v for k, v in members.items() if k != "state_json"}, meta


def check_header(meta) -> None:
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ValueError(f"not a {FORMAT} file")
    v = meta.get("version")
    if v != VERSION:
        raise ValueError(f"checkpoint version {v!r}; this program reads version {VERSION}")
