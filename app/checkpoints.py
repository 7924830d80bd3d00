"""Checkpoints of the trainer inside ``lemsoccer serve``: a restarted serve continues where
the last one stopped.

A run folder (``--run-dir``, default runs/serve) holds

* ``checkpoints/ckpt-<step>.npz``: the trainer's plain state (core/learning/trainer_state.py, written
  by core/files/checkpoints.py's ``CheckpointWriter``: whole or absent, the newest two kept);
* ``serve.json``: the dashboard's settings (mode, fields, policy ...: the trainer's config
  alone cannot tell a watch-mode run of 2048 fields from a fast one of 1) and the name of
  the checkpoint they belong to;
* ``uploaded.npz``: the last uploaded Q-table, if any (the ``uploaded`` policy).

The worker saves every ``checkpoint_interval_s`` seconds while something changed, at once
when the trainer was replaced (a reset or a new experiment: its step count starts again,
so the old run's files, with larger steps, are removed first), and when the server stops.
Unlike ``lemsoccer train``, serve does not rebuild its simulation at a checkpoint: a
resumed serve continues from the saved state, not bit for bit as an uninterrupted one
would (commands arrive at wall-clock moments anyway).
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass

import numpy as np
from pydantic import ValidationError

from core.files.atomic import atomic_write
from core.files.checkpoints import (
    CheckpointWriter,
    find_checkpoint,
    list_checkpoints,
    pack,
    set_aside,
)
from core.files.qtable import load_qtable, save_qtable
from core.learning.config import TrainConfig
from core.learning.trainer_state import check_trainer_state
from core.learning.training import Trainer

from .session import train_config
from .settings import CONFIG_SETTINGS, TrainSettings

SETTINGS_FILE = "serve.json"
UPLOADED_FILE = "uploaded.npz"


def checkpoint_folder(run_dir: str) -> str:
    return os.path.join(run_dir, "checkpoints")


@dataclass
class Resumed:
    settings: TrainSettings
    trainer: Trainer
    uploaded_q: np.ndarray | None
    path: str
    refused: list[tuple[str, str]]
    notes: list[str]


def settings_for(meta: dict, saved: dict | None) -> TrainSettings:
    """The dashboard settings of a checkpoint: serve.json's if it belongs to this trainer
    config, else the config's own (fast mode)."""
    config = TrainConfig.from_state(meta)
    if saved is not None:
        try:
            s = TrainSettings.model_validate(saved)
            if train_config(s).to_dict() == {**config.to_dict(), "steps": train_config(s).steps}:
                return s
        except (ValidationError, ValueError):
            pass
    return TrainSettings(**{k: getattr(config, k) for k in CONFIG_SETTINGS}, mode="fast")


def _read_json(path: str) -> dict | None:
    try:
        with open(path, encoding="utf-8") as fh:
            doc = json.load(fh)
        return doc if isinstance(doc, dict) else None
    except (OSError, ValueError):
        return None


def resume(run_dir: str, params) -> Resumed | None:
    """The trainer and settings of the newest usable checkpoint in ``run_dir``, or None if
    it has none. Refused (damaged, foreign) files are renamed ``*.refused`` and named in
    ``refused``; ValueError if there were checkpoints but none is usable."""
    folder = checkpoint_folder(run_dir)
    if not list_checkpoints(folder):
        return None
    doc = _read_json(os.path.join(run_dir, SETTINGS_FILE)) or {}
    chosen = {}

    def accept(arrays, meta):
        saved = doc.get("settings") if isinstance(doc.get("settings"), dict) else None
        settings = settings_for(meta, saved)
        check_trainer_state(train_config(settings), params, arrays, meta)
        chosen["settings"] = settings

    try:
        arrays, meta, path, refused = find_checkpoint(folder, accept)
    except ValueError:
        set_aside([(p, "") for _, p in list_checkpoints(folder)])
        raise
    set_aside(refused)
    settings = chosen["settings"]
    notes = []
    if doc.get("checkpoint") != os.path.basename(path):
        notes.append(f"{SETTINGS_FILE} is not {os.path.basename(path)}'s: its settings were checked against it")
    trainer = Trainer(train_config(settings), params)
    trainer.load_state_dict(arrays, meta)
    uploaded = None
    up = os.path.join(run_dir, UPLOADED_FILE)
    if os.path.exists(up):
        try:
            uploaded = load_qtable(up)
        except (OSError, ValueError) as exc:
            notes.append(f"{UPLOADED_FILE} not loaded: {exc}")
    if settings.policy == "uploaded" and uploaded is None:
        settings = settings.merged({"policy": "learn"})
        notes.append("policy 'uploaded' without its table: back to 'learn'")
    return Resumed(settings, trainer, uploaded, path, refused, notes)


def start_fresh(run_dir: str) -> str | None:
    """Put an earlier run's checkpoints aside (renamed, nothing deleted); returns the new name."""
    folder = checkpoint_folder(run_dir)
    if not list_checkpoints(folder):
        return None
    aside = f"{folder}-{time.strftime('%Y%m%d-%H%M%S')}"
    os.replace(folder, aside)
    return aside


class ServeCheckpoints:
    """What the worker thread calls to save (``due`` and ``save``); no thread of its own."""

    def __init__(self, run_dir: str, interval_s: float, keep: int = 2):
        self.run_dir = run_dir
        self.interval_s = interval_s
        self.writer = CheckpointWriter(checkpoint_folder(run_dir), keep=keep)
        self.saved_at = time.monotonic()
        self.last_key = None
        self.last_path: str | None = None
        self.saves = 0
        self.save_s: list[float] = []

    @staticmethod
    def key(session) -> tuple:
        t = session.trainer
        return (id(t), t.primitives, t.updates, id(session.uploaded_q), tuple(session.settings.model_dump().items()))

    def adopt(self, session) -> None:
        """The state the worker starts from is on disk already (it was just resumed)."""
        self.last_key = self.key(session)

    def due(self, session, now: float | None = None) -> bool:
        key = self.key(session)
        if key == self.last_key:
            return False
        replaced = self.last_key is None or key[0] != self.last_key[0]
        now = time.monotonic() if now is None else now
        return replaced or now - self.saved_at >= self.interval_s

    def save(self, session) -> str:
        """Write the checkpoint of ``session`` (worker thread: the trainer is between steps)."""
        t0 = time.perf_counter()
        trainer = session.trainer
        step = int(trainer.primitives)
        folder = self.writer.folder
        for old_step, path in list_checkpoints(folder):  # another experiment's, further on: it goes first
            if old_step > step:
                os.unlink(path)
        members = pack(*trainer.state_dict())
        path = self.writer(step, members)
        if session.uploaded_q is not None and (self.last_key is None or self.last_key[3] != id(session.uploaded_q)):
            save_qtable(os.path.join(self.run_dir, UPLOADED_FILE), session.uploaded_q)
        doc = {"checkpoint": os.path.basename(path), "settings": session.settings.model_dump(),
               "saved": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        atomic_write(os.path.join(self.run_dir, SETTINGS_FILE), json.dumps(doc, indent=1).encode())
        self.last_key = self.key(session)
        self.last_path = path
        self.saved_at = time.monotonic()
        self.saves += 1
        self.save_s.append(time.perf_counter() - t0)
        del self.save_s[:-100]  # the recent ones are enough
        return path
