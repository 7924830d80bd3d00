"""Checkpoints of a training run: the plain state of a ``Trainer``, and its checks.

What is saved: the Q-table, the LEM state, the counters and metrics, every generator's
``bit_generator.state``, and for each ``FieldSim`` (one, or one per worker process) the
poses and ball velocities, the ``ActionRunner`` arrays, the mappers' lost-side memories,
the noise model's delay line, and the pool of drawn starts: numeric arrays, plus one
JSON-able dict for the rest. ``pack`` makes them the members of one ``.npz`` (the dict
as UTF-8 JSON bytes in ``state_json``, with ``format`` and ``version``); no pickle
anywhere, since a checkpoint may come from anyone, so everything read is checked
before anything is changed. Files: core/files/checkpoints.py; one simulation: core/learning/sim_state.py.

The pymunk trap: a Space caches its contact arbiters between steps (warm-started
impulses), so a world rebuilt from saved poses does not continue bit-identically to the
one the poses came from. So the running trainer itself rebuilds its simulation from the
plain state at every checkpoint (``Trainer.checkpoint``: ``unpack(pack(state))`` ->
``load_state_dict``), and an uninterrupted run and a resumed one pass through the same
rebuild and stay identical. That makes ``checkpoint_every`` part of the run's config.
"""
from __future__ import annotations

import json
from dataclasses import asdict, replace

import numpy as np

from core.files.checkpoints import FORMAT, VERSION, check_header, find_checkpoint
from core.learning.config import TrainConfig
from core.learning.lem import Curriculum
from core.learning.sim_state import (
    check_rng_state,
    check_sim_state,
    count_of,
    sim_layout,
)
from core.params import Params
from core.spaces import states as S
from core.spaces.actions import N_ACTIONS

COUNTERS = ("primitives", "updates", "attempts", "goals", "outs", "timeouts", "recent_n", "next_check",
            "next_checkpoint", "self_loops")
"""The Trainer's counters, listed once: ``Trainer.counters()`` reads them, checkpoints store them."""
LATER_COUNTERS = {"self_loops": 0}
"""Counters added after checkpoints were first written, with the value an older checkpoint
resumes them at (self_loops: updates with s' == s, counted again from the resume)."""


def params_dict(params) -> dict:
    return json.loads(json.dumps(asdict(params)))


def trainer_state(trainer) -> tuple[dict[str, np.ndarray], dict]:
    """The plain state of a ``Trainer``, read through its public methods."""
    t = trainer
    arrays = {"q": t.q.copy(), "recent": t.recent.copy()}
    cur = t.curriculum.state_dict()
    prev = cur.pop("prev_max")
    if prev is not None:
        arrays["curriculum_prev_max"] = np.asarray(prev, dtype=np.float64)
    cur["last"] = dict(t.curriculum.last)
    sims = t.simulation_states()
    for j, (a, _) in enumerate(sims):
        arrays.update({f"sim{j}.{k}": v for k, v in a.items()})
    meta = {
        "format": FORMAT, "version": VERSION, "config": t.config.to_dict(), "params": params_dict(t.params),
        "counters": t.counters(), "wall_s": t.wall_seconds(),
        "curriculum": cur, "rng": t.rng.bit_generator.state,
        "metrics": [dict(m) for m in t.metrics], "sims": [m for _, m in sims],
    }
    return arrays, meta


def check_trainer_state(config, params, arrays: dict, meta: dict, recent_len: int = 1000) -> None:
    """Raise ValueError unless (arrays, meta) is a whole state of a run with ``config``
    (the step budget aside) and ``params``. Checks everything, simulations included."""
    check_header(meta)
    saved = TrainConfig.from_state(meta).to_dict()
    mine = config.to_dict()
    differ = [k for k in mine if k != "steps" and mine[k] != saved[k]]
    if differ:
        raise ValueError("checkpoint config differs from this run's in " + ", ".join(
            f"{k} ({saved[k]!r} vs {mine[k]!r})" for k in differ))
    mine_params = params_dict(params)
    if isinstance(meta.get("params"), dict) and "robot" not in meta["params"]:
        mine_params.pop("robot")  # made before the real-robot effects existed: they were all off
    if meta.get("params") != mine_params:
        raise ValueError("checkpoint was made with other physical/learning parameters (Params)")
    n_sims = config.workers
    allowed = {"q", "recent", "curriculum_prev_max"}
    unknown = [k for k in arrays if k not in allowed and not any(k.startswith(f"sim{j}.") for j in range(n_sims))]
    if unknown:
        raise ValueError(f"unexpected arrays {unknown[:5]}")
    q = arrays.get("q")
    if q is None or q.dtype != np.float64 or q.shape != (S.N_STATES, N_ACTIONS) or not np.all(np.isfinite(q)):
        raise ValueError(f"q must be a finite float64 ({S.N_STATES}, {N_ACTIONS}) array")
    rec = arrays.get("recent")
    if rec is None or rec.dtype != np.int8 or rec.shape != (recent_len,) or rec.min() < 0 or rec.max() > 3:
        raise ValueError(f"recent must be int8 ({recent_len},) with codes 0..3")
    c = meta.get("counters")
    if not isinstance(c, dict):
        raise ValueError("counters missing")
    for k in COUNTERS:
        if k != "next_checkpoint" and not (k in LATER_COUNTERS and k not in c):
            count_of(c, k)
    if config.checkpoint_every:
        count_of(c, "next_checkpoint")
    elif c.get("next_checkpoint") is not None:
        raise ValueError("next_checkpoint set, but checkpoint_every is 0")
    if not isinstance(meta.get("wall_s"), (int, float)) or isinstance(meta.get("wall_s"), bool):
        raise ValueError("wall_s must be a number")
    cur = meta.get("curriculum")
    m = Curriculum(config.curriculum, config.alpha, config.gamma, config.dt, config.stop_after).m
    if (not isinstance(cur, dict) or not isinstance(cur.get("stage"), int) or not isinstance(cur.get("shifts"), list)
            or not isinstance(cur.get("converged"), bool) or not isinstance(cur.get("last"), dict)):
        raise ValueError("curriculum state missing or malformed")
    if not 1 <= cur["stage"] <= max(m, 1):
        raise ValueError(f"curriculum stage {cur['stage']} out of range 1..{max(m, 1)}")
    prev = arrays.get("curriculum_prev_max")
    if prev is not None and (prev.dtype != np.float64 or prev.shape != (S.N_STATES,)
                             or not np.all(np.isfinite(prev))):
        raise ValueError(f"curriculum_prev_max must be finite float64 ({S.N_STATES},)")
    check_rng_state(meta.get("rng"), "rng")
    metrics = meta.get("metrics")
    if not isinstance(metrics, list) or len(metrics) > config.metrics_cap + 1 or not all(
            isinstance(r, dict) and all(isinstance(v, (int, float, bool)) or v is None for v in r.values())
            for r in metrics):
        raise ValueError("metrics must be a list of flat records of numbers")
    sims = meta.get("sims")
    if not isinstance(sims, list) or len(sims) != n_sims:
        raise ValueError(f"checkpoint must hold {n_sims} simulation state(s)")
    for j, (n, sm) in enumerate(zip(config.worker_sizes(), sims)):
        try:
            check_sim_state(sim_layout(config, n, params), sim_arrays(arrays, j), sm)
        except ValueError as exc:
            raise ValueError(f"simulation {j}: {exc}") from None


def sim_arrays(arrays: dict, j: int) -> dict:
    p = f"sim{j}."
    return {k[len(p):]: v for k, v in arrays.items() if k.startswith(p)}


def load_trainer_state(trainer, arrays: dict, meta: dict) -> None:
    """Put a plain state into ``trainer`` through its public methods; everything is
    checked before anything changes."""
    t = trainer
    check_trainer_state(t.config, t.params, arrays, meta, len(t.recent))
    states = [(sim_arrays(arrays, j), sm) for j, sm in enumerate(meta["sims"])]
    t.q[...] = arrays["q"]
    t.recent[...] = arrays["recent"]
    t.set_counters(LATER_COUNTERS | meta["counters"])
    t.wall_s = float(meta["wall_s"])
    cur = dict(meta["curriculum"])
    prev = arrays.get("curriculum_prev_max")
    cur["prev_max"] = None if prev is None else prev.copy()
    t.curriculum.load_state_dict(cur)
    t.curriculum.last = dict(cur["last"])
    t.rng.bit_generator.state = meta["rng"]
    t.metrics = [dict(r) for r in meta["metrics"]]
    t.set_simulation_states(states)


def resume_trainer(trainer_class, folder: str, params=None, steps: int | None = None):
    """A Trainer continuing from the newest usable checkpoint in ``folder``. ``steps``
    sets a new budget (the only setting that may change). Returns (trainer, path, refused)."""
    params = params or Params()

    def config_for(meta):
        config = TrainConfig.from_state(meta)
        return config if steps is None else replace(config, steps=int(steps)).validate()

    def accept(arrays, meta):
        check_trainer_state(config_for(meta), params, arrays, meta)

    arrays, meta, path, refused = find_checkpoint(folder, accept)
    trainer = trainer_class(config_for(meta), params)
    trainer.load_state_dict(arrays, meta)
    return trainer, path, refused
