"""Tasks: the cartesian grid of parameter values times the seeds, and one task run.

A task's id hashes its experiment, seed and *resolved* parameters (adapter defaults
filled in), so the same task always has the same id. ``run_task`` runs one task in
whatever process it lands in and never raises: a crash becomes a row with
``status=error`` and the error text.
"""
from __future__ import annotations

import functools
import hashlib
import itertools
import json
import os
import socket
import subprocess
import time
import traceback
from dataclasses import dataclass
from datetime import datetime, timezone
from importlib import metadata

import numpy as np

from core.experiments.sweep.registry import (
    BASE_COLUMNS,
    PARAM_PREFIX,
    get_experiment,
)


# ------------------------------------------------------------------ tasks
@dataclass(frozen=True)
class Task:
    experiment: str
    seed: int
    params: tuple  # sorted (name, value) pairs, adapter defaults included

    @property
    def config(self) -> dict:
        return dict(self.params)

    @property
    def task_id(self) -> str:
        key = json.dumps([self.experiment, int(self.seed), sorted(self.params)], sort_keys=True)
        return hashlib.sha1(key.encode()).hexdigest()[:16]


def parse_seeds(text: str) -> list[int]:
    """``"0..9"`` (inclusive), ``"0,3,7"`` or a mix such as ``"0..4,10"``."""
    seeds: list[int] = []
    for item in str(text).split(","):
        item = item.strip()
        if not item:
            continue
        try:
            if ".." in item:
                lo, hi = (int(x) for x in item.split("..", 1))
                if hi < lo:
                    raise ValueError
                seeds.extend(range(lo, hi + 1))
            else:
                seeds.append(int(item))
        except ValueError:
            raise ValueError(f"seeds must look like 0..99 or 0,1,5, got {text!r}") from None
    if not seeds:
        raise ValueError("no seeds given")
    if min(seeds) < 0:
        raise ValueError("seeds must be non-negative")
    return list(dict.fromkeys(seeds))


def parse_param(text: str) -> tuple[str, list[str]]:
    """``"alpha=0.1,0.25"`` -> ``("alpha", ["0.1", "0.25"])``."""
    name, sep, values = str(text).partition("=")
    name = name.strip()
    vals = [v.strip() for v in values.split(",") if v.strip()]
    if not sep or not name or not vals:
        raise ValueError(f"--param must look like name=v1,v2, got {text!r}")
    return name, vals


def _coerce(name: str, value, default):
    """A grid value as the type of the adapter's default (so 1 and 1.0 are one task)."""
    try:
        if isinstance(default, bool):
            if str(value).lower() in ("1", "true", "yes"):
                return True
            if str(value).lower() in ("0", "false", "no"):
                return False
            raise ValueError
        if isinstance(default, int):
            f = float(value)
            if not f.is_integer():
                raise ValueError
            return int(f)
        if isinstance(default, float):
            return float(value)
    except ValueError:
        raise ValueError(f"parameter {name}: {value!r} is not a {type(default).__name__}") from None
    if default is None:  # optional numeric settings, e.g. stop_after
        if str(value).lower() == "none":
            return None
        try:
            f = float(value)
            return int(f) if f.is_integer() else f
        except ValueError:
            return str(value)
    return str(value)


def resolve_grid(experiment: str, grid: dict) -> list[dict]:
    """Every point of the grid, each with the adapter's defaults filled in."""
    exp = get_experiment(experiment)
    unknown = sorted(set(grid) - set(exp.defaults))
    if unknown:
        raise ValueError(f"{experiment} has no parameter {', '.join(unknown)}; "
                         f"it takes {', '.join(sorted(exp.defaults))}")
    names = list(grid)
    typed = [[_coerce(n, v, exp.defaults[n]) for v in grid[n]] for n in names]
    points = []
    for combo in itertools.product(*typed):
        point = dict(exp.defaults)
        point.update(zip(names, combo))
        points.append(point)
    return points


def tasks_for(experiment: str, seeds, grid: dict | None = None) -> list[Task]:
    """Tasks in point-major order: all seeds of the first point, then the next."""
    out = []
    for point in resolve_grid(experiment, dict(grid or {})):
        for seed in seeds:
            out.append(Task(experiment, int(seed), tuple(sorted(point.items()))))
    return out


# ------------------------------------------------------------------ one task
def run_task(task: Task) -> dict:
    """Run one task here; never raises. Returns its row (results are numbers)."""
    t0 = time.perf_counter()
    row = {"task_id": task.task_id, "experiment": task.experiment, "seed": task.seed,
           "config": json.dumps(task.config, sort_keys=True), "host": socket.gethostname()}
    try:
        results = get_experiment(task.experiment).run(task.seed, **task.config)
        bad = [k for k in results if k in BASE_COLUMNS or k.startswith(PARAM_PREFIX)]
        if bad:
            raise RuntimeError(f"adapter result names clash with sweep columns: {bad}")
        row.update({k: _number(v) for k, v in results.items()})
        row.update(status="ok", error="")
    except BaseException as exc:  # noqa: BLE001 - a crash is a result of the sweep, not its end
        if isinstance(exc, KeyboardInterrupt):
            raise
        last = traceback.extract_tb(exc.__traceback__)[-1:] or [None]
        where = f" at {os.path.basename(last[0].filename)}:{last[0].lineno}" if last[0] else ""
        row.update(status="error", error=one_line(f"{type(exc).__name__}: {exc}{where}"))
    row["wall_s"] = round(time.perf_counter() - t0, 4)
    row["finished_utc"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
    return row


def _number(v):
    if isinstance(v, (bool, np.bool_)):
        return int(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if v is None:
        return float("nan")
    return float(v)


def one_line(text: str, limit: int = 500) -> str:
    text = " | ".join(s.strip() for s in str(text).splitlines() if s.strip())
    return text if len(text) <= limit else text[: limit - 3] + "..."


@functools.lru_cache(maxsize=1)
def provenance() -> dict:
    """Package version and git commit (``+dirty`` with uncommitted changes), once per sweep."""

    try:
        version = metadata.version("lem-soccer")
    except metadata.PackageNotFoundError:
        version = "unknown"
    here = os.path.dirname(os.path.abspath(__file__))
    commit = ""
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True,
                                timeout=10).stdout.strip()
        if commit:
            dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                                   capture_output=True, text=True, timeout=10).stdout.strip()
            commit += "+dirty" if dirty else ""
    except (OSError, subprocess.SubprocessError):
        commit = ""
    return {"package_version": version, "git_commit": commit}
