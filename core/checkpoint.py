"""Checkpoints of a training run: the plain state of a ``Trainer``, and its checks.

What is saved: the Q-table, the LEM state, the counters and metrics, every generator's
``bit_generator.state``, and for each ``FieldSim`` (one, or one per worker process) the
poses and ball velocities, the ``ActionRunner`` arrays, the mappers' lost-side memories,
the noise model's delay line, and the pool of drawn starts: numeric arrays, plus one
JSON-able dict for the rest. ``pack`` makes them the members of one ``.npz`` (the dict
as UTF-8 JSON bytes in ``state_json``, with ``format`` and ``version``); no pickle
anywhere, since a checkpoint may come from anyone, so everything read is checked
before anything is changed. Files: core/checkpoint_files.py.

The pymunk trap: a Space caches its contact arbiters between steps (warm-started
impulses), so a world rebuilt from saved poses does not continue bit-identically to the
one the poses came from. So the running trainer itself rebuilds its simulation from the
plain state at every checkpoint (``Trainer.checkpoint``: ``unpack(pack(state))`` ->
``load_state_dict``), and an uninterrupted run and a resumed one pass through the same
rebuild and stay identical. That makes ``checkpoint_every`` part of the run's config.
"""
from __future__ import annotations

import json
import time
from dataclasses import asdict

import numpy as np

from . import states as S
from .actions import N_ACTIONS
from .world import World

FORMAT = "lemsoccer-checkpoint"
VERSION = 1


# ------------------------------------------------------------- one FieldSim
def _noise_model(mapper):
    return getattr(mapper, "noise", None)  # NoisyMapper and VisionMapper hold a NoiseModel, or None


def sim_state(sim) -> tuple[dict[str, np.ndarray], dict]:
    """The plain state of a ``FieldSim``: (arrays, JSON-able dict). Copies; no side effects."""
    w, r, m = sim.world, sim.runner, sim.mapper
    arrays = {
        "robot_xy": w.robot_xy, "robot_theta": w.robot_theta, "ball_xy": w.ball_xy, "ball_v": w.ball_v,
        "state": r.state, "action": r.action, "start_state": r.start_state,
        "action_primitives": r.action_primitives, "attempt_primitives": r.attempt_primitives,
        "attempt_actions": r.attempt_actions, "last_outcome": r.last_outcome,
        "ball_memory": m.ball_memory, "goal_memory": m.goal_memory,
    }
    base = getattr(m, "base", None)
    if base is not None:
        arrays["base_ball_memory"], arrays["base_goal_memory"] = base.ball_memory, base.goal_memory
    noise = _noise_model(m)
    if noise is not None:
        arrays["noise_line"], arrays["noise_empty"] = noise._line, noise._empty
    if sim._pool is not None:
        arrays["pool_robot"], arrays["pool_theta"], arrays["pool_ball"] = sim._pool
    arrays = {k: np.array(v, copy=True) for k, v in arrays.items()}
    meta = {
        "n": int(sim.n), "world_steps": int(w.steps), "total_primitives": int(r.total_primitives),
        "mapper": type(m).__name__, "noise": noise is not None,
        "delay_frames": None if noise is None else int(noise.params.delay_frames),
        "rng": sim.rng.bit_generator.state, "noise_rng": None if noise is None else noise.rng.bit_generator.state,
        "pool_key": None if sim._pool is None else int(sim._pool_key), "pool_pos": int(sim._pool_pos),
    }
    return arrays, meta


def sim_layout(config, n: int) -> dict:
    """What a FieldSim of ``n`` fields built for ``config`` holds (core/fieldsim.py, make_mapper)."""
    noisy = config.noise != "none" or config.delay_frames > 0
    mapper = "VisionMapper" if config.mapper == "vision" else ("NoisyMapper" if noisy else "GeometricMapper")
    return {"n": int(n), "mapper": mapper, "base": mapper == "NoisyMapper", "noise": noisy,
            "delay_frames": int(config.delay_frames) if noisy else None}


def layout_of(sim) -> dict:
    noise = _noise_model(sim.mapper)
    return {"n": int(sim.n), "mapper": type(sim.mapper).__name__, "base": getattr(sim.mapper, "base", None) is not None,
            "noise": noise is not None, "delay_frames": None if noise is None else int(noise.params.delay_frames)}


def _sim_spec(layout: dict) -> dict[str, tuple[np.dtype, tuple]]:
    """name -> (dtype, shape) of every array ``sim_state`` gives for this layout, pool aside."""
    n = layout["n"]
    spec = {"robot_xy": (np.float64, (n, 2)), "robot_theta": (np.float64, (n,)), "ball_xy": (np.float64, (n, 2)),
            "ball_v": (np.float64, (n, 2)), "last_outcome": (np.int8, (n,)),
            "ball_memory": (np.int8, (n,)), "goal_memory": (np.int8, (n,))}
    for k in ("state", "action", "start_state", "action_primitives", "attempt_primitives", "attempt_actions"):
        spec[k] = (np.int64, (n,))
    if layout["base"]:
        spec["base_ball_memory"] = spec["base_goal_memory"] = (np.int8, (n,))
    if layout["noise"]:
        spec["noise_line"] = (np.int64, (layout["delay_frames"] + 1, n))
        spec["noise_empty"] = (np.bool_, (n,))
    return spec


def check_sim_state(layout: dict, arrays: dict, meta: dict) -> None:
    """Raise ValueError unless (arrays, meta) is a whole, sane state of a FieldSim with this layout."""
    spec = _sim_spec(layout)
    if not isinstance(meta, dict):
        raise ValueError("simulation state is not a JSON object")
    for k, what in (("n", "fields"), ("mapper", "mapper"), ("noise", "noise model"), ("delay_frames", "delay")):
        if meta.get(k) != layout[k]:
            raise ValueError(f"simulation state has {what} {meta.get(k)!r}, this run {layout[k]!r}")
    has_pool = meta.get("pool_key") is not None
    pool_names = {"pool_robot", "pool_theta", "pool_ball"}
    expected = set(spec) | (pool_names if has_pool else set())
    if set(arrays) != expected:
        missing, extra = sorted(expected - set(arrays)), sorted(set(arrays) - expected)
        raise ValueError(f"simulation arrays: missing {missing}, unexpected {extra}")
    if has_pool:
        m = arrays["pool_theta"].shape[0] if arrays["pool_theta"].ndim == 1 else -1
        spec.update(pool_robot=(np.float64, (m, 2)), pool_theta=(np.float64, (m,)), pool_ball=(np.float64, (m, 2)))
    for k, (dtype, shape) in spec.items():
        a = arrays[k]
        if a.dtype != dtype or a.shape != tuple(shape):
            raise ValueError(f"array {k}: {a.dtype} {a.shape}, expected {np.dtype(dtype)} {tuple(shape)}")
        if a.dtype == np.float64 and not (np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1e3)):
            raise ValueError(f"array {k}: values not finite or far off the field")
    for k in ("state", "start_state"):
        _in_range(arrays, k, 0, S.N_STATES - 1)
    if "noise_line" in arrays:
        _in_range(arrays, "noise_line", 0, S.N_STATES - 1)
    _in_range(arrays, "action", -1, N_ACTIONS - 1)
    _in_range(arrays, "last_outcome", 0, 2)
    for k in ("action_primitives", "attempt_primitives", "attempt_actions"):
        _in_range(arrays, k, 0, np.iinfo(np.int64).max)
    for k in ("ball_memory", "goal_memory", "base_ball_memory", "base_goal_memory"):
        if k in arrays and not np.all(np.abs(arrays[k]) == 1):
            raise ValueError(f"array {k}: lost-side memory must be -1 or +1")
    for k in ("world_steps", "total_primitives", "pool_pos"):
        _count(meta, k)
    if has_pool:
        _count(meta, "pool_key")
        if meta["pool_pos"] > len(arrays["pool_theta"]):
            raise ValueError("pool_pos is past the end of the start pool")
    check_rng_state(meta.get("rng"), "rng")
    if layout["noise"]:
        check_rng_state(meta.get("noise_rng"), "noise_rng")


def set_sim_state(sim, arrays: dict, meta: dict) -> None:
    """Rebuild ``sim`` from a plain state: a new pymunk World with every field placed at
    its saved pose (no cached contacts), then the runner, mapper, generators and pool.
    ``sim.runner`` and ``sim.mapper`` stay the same objects; ``sim.world`` is new."""
    check_sim_state(layout_of(sim), arrays, meta)
    world = World(sim.n, sim.params.field)
    rxy, rth, bxy, bv = arrays["robot_xy"], arrays["robot_theta"], arrays["ball_xy"], arrays["ball_v"]
    for i in range(sim.n):
        world.place(i, rxy[i], float(rth[i]), bxy[i], bv[i])
    world.steps = int(meta["world_steps"])
    sim.world = world
    r = sim.runner
    r.world = world
    for k in ("state", "action", "start_state", "action_primitives", "attempt_primitives", "attempt_actions",
              "last_outcome"):
        setattr(r, k, arrays[k].copy())
    r.total_primitives = int(meta["total_primitives"])
    m = sim.mapper
    m.ball_memory[:], m.goal_memory[:] = arrays["ball_memory"], arrays["goal_memory"]
    if "base_ball_memory" in arrays:
        m.base.ball_memory[:], m.base.goal_memory[:] = arrays["base_ball_memory"], arrays["base_goal_memory"]
    noise = _noise_model(m)
    if noise is not None:
        noise._line[...] = arrays["noise_line"]
        noise._empty[:] = arrays["noise_empty"]
        noise.rng.bit_generator.state = meta["noise_rng"]
    sim.rng.bit_generator.state = meta["rng"]
    if meta["pool_key"] is None:
        sim._pool, sim._pool_key = None, None
    else:
        sim._pool = (arrays["pool_robot"].copy(), arrays["pool_theta"].copy(), arrays["pool_ball"].copy())
        sim._pool_key = int(meta["pool_key"])
    sim._pool_pos = int(meta["pool_pos"])


def _in_range(arrays, k, lo, hi) -> None:
    a = arrays[k]
    if a.size and (a.min() < lo or a.max() > hi):
        raise ValueError(f"array {k}: values outside {lo}..{hi}")


def _count(d: dict, k: str) -> int:
    v = d.get(k)
    if not isinstance(v, int) or isinstance(v, bool) or v < 0:
        raise ValueError(f"{k} must be a non-negative integer, got {v!r}")
    return v


def check_rng_state(state, what: str) -> None:
    """Raise ValueError unless ``state`` is a PCG64 ``bit_generator.state`` (tried on a scratch generator)."""
    if not isinstance(state, dict) or state.get("bit_generator") != "PCG64":
        raise ValueError(f"{what}: not a PCG64 generator state")
    try:
        np.random.PCG64().state = state
    except (TypeError, ValueError, KeyError) as exc:
        raise ValueError(f"{what}: bad generator state ({exc})") from None


# ------------------------------------------------------------- the Trainer
def params_dict(params) -> dict:
    return json.loads(json.dumps(asdict(params)))


def trainer_state(trainer) -> tuple[dict[str, np.ndarray], dict]:
    """The plain state of a ``Trainer`` (with workers > 1, asked of the worker processes)."""
    t = trainer
    arrays = {"q": t.q.copy(), "recent": t.recent.copy()}
    cur = t.curriculum.state_dict()
    prev = cur.pop("prev_max")
    if prev is not None:
        arrays["curriculum_prev_max"] = np.asarray(prev, dtype=np.float64)
    cur["last"] = dict(t.curriculum.last)
    if t.sim is not None:
        sims = [sim_state(t.sim)]
    else:
        from .parallel import worker_states

        sims = worker_states(t)
    for j, (a, _) in enumerate(sims):
        arrays.update({f"sim{j}.{k}": v for k, v in a.items()})
    running = 0.0 if t._run_t0 is None else time.perf_counter() - t._run_t0
    meta = {
        "format": FORMAT, "version": VERSION, "config": t.config.to_dict(), "params": params_dict(t.params),
        "counters": {"primitives": t.primitives, "updates": t.updates, "attempts": t.attempts, "goals": t.goals,
                     "outs": t.outs, "timeouts": t.timeouts, "recent_n": t.recent_n, "next_check": t._next_check,
                     "next_checkpoint": t._next_checkpoint},
        "wall_s": t.wall_s + running,
        "curriculum": cur, "rng": t.rng.bit_generator.state,
        "metrics": [dict(m) for m in t.metrics], "sims": [m for _, m in sims],
    }
    return arrays, meta


def check_trainer_state(config, params, arrays: dict, meta: dict, recent_len: int = 1000) -> None:
    """Raise ValueError unless (arrays, meta) is a whole state of a run with ``config``
    (the step budget aside) and ``params``. Checks everything, simulations included."""
    from .lem import Curriculum
    from .parallel import worker_sizes

    check_header(meta)
    saved = config_of(meta).to_dict()
    mine = config.to_dict()
    differ = [k for k in mine if k != "steps" and mine[k] != saved[k]]
    if differ:
        raise ValueError("checkpoint config differs from this run's in " + ", ".join(
            f"{k} ({saved[k]!r} vs {mine[k]!r})" for k in differ))
    if meta.get("params") != params_dict(params):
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
    for k in ("primitives", "updates", "attempts", "goals", "outs", "timeouts", "recent_n", "next_check"):
        _count(c, k)
    if config.checkpoint_every:
        _count(c, "next_checkpoint")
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
    for j, (n, sm) in enumerate(zip(worker_sizes(config.fields, config.workers), sims)):
        try:
            check_sim_state(sim_layout(config, n), sim_arrays(arrays, j), sm)
        except ValueError as exc:
            raise ValueError(f"simulation {j}: {exc}") from None


def sim_arrays(arrays: dict, j: int) -> dict:
    p = f"sim{j}."
    return {k[len(p):]: v for k, v in arrays.items() if k.startswith(p)}


def load_trainer_state(trainer, arrays: dict, meta: dict) -> None:
    """Put a plain state into ``trainer``; everything is checked before anything changes."""
    t = trainer
    check_trainer_state(t.config, t.params, arrays, meta, len(t.recent))
    sims = meta["sims"]
    states = [(sim_arrays(arrays, j), sm) for j, sm in enumerate(sims)]
    if t.sim is not None and layout_of(t.sim) != sim_layout(t.config, t.sim.n):
        raise RuntimeError(f"sim_layout is out of date: {layout_of(t.sim)} != {sim_layout(t.config, t.sim.n)}")
    t.q[...] = arrays["q"]
    t.recent[...] = arrays["recent"]
    c = meta["counters"]
    t.primitives, t.updates, t.attempts = c["primitives"], c["updates"], c["attempts"]
    t.goals, t.outs, t.timeouts, t.recent_n = c["goals"], c["outs"], c["timeouts"], c["recent_n"]
    t._next_check, t._next_checkpoint = c["next_check"], c["next_checkpoint"]
    t.wall_s = float(meta["wall_s"])
    cur = dict(meta["curriculum"])
    prev = arrays.get("curriculum_prev_max")
    cur["prev_max"] = None if prev is None else prev.copy()
    t.curriculum.load_state_dict(cur)
    t.curriculum.last = dict(cur["last"])
    t.rng.bit_generator.state = meta["rng"]
    t.metrics = [dict(r) for r in meta["metrics"]]
    if t.sim is not None:
        set_sim_state(t.sim, *states[0])
    else:
        from .parallel import set_worker_states

        set_worker_states(t, states)


# ------------------------------------------------------------- pack / unpack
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


def config_of(meta: dict):
    """The TrainConfig a checkpoint was made with (validated)."""
    from .training import TrainConfig

    d = meta.get("config")
    if not isinstance(d, dict):
        raise ValueError("checkpoint has no config")
    try:
        return TrainConfig.from_dict(d)
    except TypeError as exc:
        raise ValueError(f"checkpoint config malformed ({exc})") from None
