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


# ------------------------------------------------------------------ saved runs
RUNS_FOLDER = "runs"
RUN_ID = r"^[0-9A-Za-z][0-9A-Za-z_.-]{0,63}$"
"What a saved run's id looks like (its folder name): no slashes, no leading dot."
RUN_FILES = {"qtable.npz": "application/octet-stream", "metrics.csv": "text/csv", "settings.json": "application/json"}
MAX_MEMORY_RUNS = 16
"chosen: without a run folder (tests, --run-dir unset in-process) this many saved runs are kept in memory."


def metrics_csv(rows: list[dict]) -> str:
    """The learning curve records as CSV, in train's column order (``lemsoccer train`` writes the same)."""
    import csv
    import io

    from .commands.train import METRIC_COLUMNS

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=METRIC_COLUMNS, extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def run_label(settings: dict) -> str:
    """A saved run in a few words: what sets one experiment apart from another."""
    parts = [settings.get("curriculum", "?"), f"seed {settings.get('seed', '?')}"]
    for key, plain in (("mapper", "geometric"), ("noise", "none"), ("robot", "ideal")):
        if settings.get(key, plain) != plain:
            parts.append(f"{key} {settings[key]}")
    parts.append(f"alpha {settings.get('alpha')} gamma {settings.get('gamma')} dt {settings.get('dt')}")
    return ", ".join(str(p) for p in parts)


class RunArchive:
    """The runs a new experiment (or a reset, or an upload) replaced, each kept whole:
    ``<run_dir>/runs/<id>/`` with ``qtable.npz`` (core's Q-table file), ``metrics.csv``
    (the learning curve) and ``settings.json`` (the settings, counters, LEM shifts and
    why it was replaced). Every file is written atomically; a run whose folder lacks
    ``settings.json`` is not listed. Without a run folder the runs are kept in memory
    (the newest ``MAX_MEMORY_RUNS``). The worker thread saves; the servers list and read."""

    def __init__(self, run_dir: str | None):
        self.folder = None if run_dir is None else os.path.join(run_dir, RUNS_FOLDER)
        self._memory: dict[str, dict[str, bytes]] = {}

    @staticmethod
    def worth_keeping(trainer) -> bool:
        """Anything learned or counted: a run at step 0 with an all-zero table is not saved."""
        return trainer.primitives > 0 or bool(np.any(trainer.q))

    def _new_id(self) -> str:
        base = time.strftime("%Y%m%d-%H%M%S")
        taken = set(self._memory) | (set(os.listdir(self.folder)) if self.folder and os.path.isdir(self.folder) else set())
        rid, n = base, 1
        while rid in taken:
            n += 1
            rid = f"{base}-{n}"
        return rid

    def save(self, trainer, settings: dict, reason: str) -> dict:
        """Keep ``trainer``'s run (worker thread; the trainer is between steps). Returns its record."""
        from .snapshot import finite, learner_summary

        rid = self._new_id()
        lr = learner_summary(trainer)
        rows = list(trainer.metrics)
        doc = {"id": rid, "saved": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "reason": reason,
               "label": run_label(settings), "settings": settings,
               "steps": lr["steps"], "updates": lr["updates"], "attempts": lr["attempts"], "goals": lr["goals"],
               "success_recent": lr["success_recent"], "stage": lr["stage"], "stages": lr["stages"],
               "converged": lr["converged"], "shifts": lr["shifts"], "sum_max_q": finite(lr["sum_max_q"]),
               "checks": len(rows), "files": list(RUN_FILES)}
        meta = {"settings": settings, "steps": lr["steps"], "updates": lr["updates"], "stage": lr["stage"], "run": rid}
        files = {"qtable.npz": None, "metrics.csv": metrics_csv(rows).encode(),
                 "settings.json": json.dumps(doc, indent=1).encode()}
        if self.folder is None:
            from core.files.qtable import qtable_npz_bytes

            files["qtable.npz"] = qtable_npz_bytes(trainer.q, meta)
            self._memory[rid] = files
            while len(self._memory) > MAX_MEMORY_RUNS:
                self._memory.pop(next(iter(self._memory)))
            return doc
        folder = os.path.join(self.folder, rid)
        os.makedirs(folder, exist_ok=True)
        save_qtable(os.path.join(folder, "qtable.npz"), trainer.q, meta)
        atomic_write(os.path.join(folder, "metrics.csv"), files["metrics.csv"])
        atomic_write(os.path.join(folder, "settings.json"), files["settings.json"])  # last: the run is whole now
        return doc

    def discard(self, rid: str) -> None:
        """Undo a save whose change was then refused (the run it holds is still the current one)."""
        if self.folder is None:
            self._memory.pop(rid, None)
            return
        folder = os.path.join(self.folder, rid)
        for name in RUN_FILES:
            try:
                os.unlink(os.path.join(folder, name))
            except FileNotFoundError:
                pass
        try:
            os.rmdir(folder)
        except OSError:
            pass

    def list(self) -> list[dict]:
        """The saved runs, oldest first (their settings.json)."""
        if self.folder is None:
            docs = [json.loads(f["settings.json"]) for f in self._memory.values()]
        else:
            docs = []
            if os.path.isdir(self.folder):
                for name in sorted(os.listdir(self.folder)):
                    doc = _read_json(os.path.join(self.folder, name, "settings.json"))
                    if doc is not None and doc.get("id") == name:
                        docs.append(doc)
        return sorted(docs, key=lambda d: (str(d.get("saved", "")), str(d.get("id", ""))))

    def read(self, rid: str, name: str) -> bytes:
        """One file of a saved run; KeyError if there is no such run or file."""
        import re

        if name not in RUN_FILES or not re.match(RUN_ID, rid):
            raise KeyError(name)
        if self.folder is None:
            return self._memory[rid][name]
        path = os.path.join(self.folder, rid, name)
        if not os.path.exists(os.path.join(self.folder, rid, "settings.json")):
            raise KeyError(rid)
        try:
            with open(path, "rb") as fh:
                return fh.read()
        except FileNotFoundError:
            raise KeyError(name) from None
