"""``TaskStore``: the sweep's CSV, one row per finished task, appended and fsynced row by
row, so a sweep killed at any moment keeps every row it finished; a torn last line is
dropped on reopening. Rerunning skips the tasks whose row says ``ok``.
"""
from __future__ import annotations

import csv
import io
import os

from core.experiments.sweep.registry import BASE_COLUMNS, PARAM_PREFIX
from core.experiments.sweep.tasks import one_line
from core.files.atomic import atomic_write


# ------------------------------------------------------------------ the store
class TaskStore:
    """The sweep's CSV. Only the driving process writes it; each row is one line,
    appended, flushed and fsynced. A row with a column the header lacks rewrites the
    file (to a temporary file, fsynced, renamed over the old one)."""

    def __init__(self, path: str):
        self.path = path
        self.header: list[str] = []
        self.rows: list[dict] = []
        self._load()

    def _load(self) -> None:
        if not os.path.exists(self.path):
            return
        with open(self.path, "rb+") as fh:
            data = fh.read()
            if data and not data.endswith(b"\n"):  # killed while writing: drop the torn line
                fh.truncate(data.rfind(b"\n") + 1)
        with open(self.path, newline="") as fh:
            reader = csv.reader(fh)
            self.header = next(reader, [])
            for values in reader:
                if len(values) == len(self.header):
                    self.rows.append(dict(zip(self.header, values)))

    def done(self) -> set[str]:
        return {r["task_id"] for r in self.rows if r.get("status") == "ok"}

    def latest(self) -> dict[str, dict]:
        """task id -> its row; an ok row wins over a later error of the same task."""
        out: dict[str, dict] = {}
        for r in self.rows:
            old = out.get(r["task_id"])
            if old is None or r.get("status") == "ok" or old.get("status") != "ok":
                out[r["task_id"]] = r
        return out

    def append(self, row: dict) -> None:
        row = {k: _cell(v) for k, v in row.items()}
        new = [k for k in row if k not in self.header]
        self.rows.append(row)
        if new or not os.path.exists(self.path):
            self.header = _ordered_header(self.header + new)
            self._rewrite()
            return
        with open(self.path, "a", newline="") as fh:
            csv.writer(fh, lineterminator="\n").writerow([row.get(k, "") for k in self.header])
            fh.flush()
            os.fsync(fh.fileno())

    def _rewrite(self) -> None:
        out = io.StringIO()
        w = csv.writer(out, lineterminator="\n")
        w.writerow(self.header)
        for r in self.rows:
            w.writerow([r.get(k, "") for k in self.header])
        atomic_write(self.path, out.getvalue().encode())


def _cell(v) -> str:
    if isinstance(v, float):
        return repr(v)  # round-trips exactly: same numbers on every engine compare equal as text
    return one_line(v) if isinstance(v, str) else str(v)


def _ordered_header(cols: list[str]) -> list[str]:
    base = [c for c in BASE_COLUMNS if c in cols] + [c for c in BASE_COLUMNS if c not in cols]
    params = sorted(c for c in cols if c.startswith(PARAM_PREFIX))
    rest = [c for c in cols if c not in BASE_COLUMNS and not c.startswith(PARAM_PREFIX)]
    return ["task_id", "experiment", "seed"] + params + [c for c in base if c not in ("task_id", "experiment", "seed")] + rest

