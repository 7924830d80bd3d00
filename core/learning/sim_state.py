"""The plain state of a ``FieldSim`` (the poses and ball velocities, the ``ActionRunner``
arrays, the mappers' lost-side memories, the noise model's delay line, the generators and
the pool of drawn starts), its checks, and the rebuild of a simulation from it.

The pymunk trap: a Space caches its contact arbiters between steps (warm-started
impulses), so a world rebuilt from saved poses does not continue bit-identically to the
one the poses came from; ``set_sim_state`` always builds a fresh World, and the trainer
rebuilds at every checkpoint (core/learning/trainer_state.py).
"""
from __future__ import annotations

import numpy as np

from core.perception.factory import is_noisy, mapper_class_name, with_robot
from core.sim.robot import robot_model
from core.sim.world import World
from core.spaces import states as S
from core.spaces.actions import N_ACTIONS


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
        if noise.params.transmitter_persist:
            arrays["noise_garbage"] = noise._garbage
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


def sim_layout(config, n: int, params=None) -> dict:
    """What a FieldSim of ``n`` fields built for ``config`` holds (core/learning/fieldsim.py, make_mapper)."""
    robot = robot_model(config.robot, params)
    name, noise, delay = with_robot(config.mapper, config.noise, config.delay_frames, robot)
    noisy = is_noisy(noise, delay)
    mapper = mapper_class_name(name, noise, delay)
    persist = bool(noisy and getattr(noise, "transmitter_persist", 0.0))
    return {"n": int(n), "mapper": mapper, "base": mapper == "NoisyMapper", "noise": noisy,
            "delay_frames": int(delay) if noisy else None, "persist": persist}


def layout_of(sim) -> dict:
    noise = _noise_model(sim.mapper)
    return {"n": int(sim.n), "mapper": type(sim.mapper).__name__, "base": getattr(sim.mapper, "base", None) is not None,
            "noise": noise is not None, "delay_frames": None if noise is None else int(noise.params.delay_frames),
            "persist": bool(noise is not None and noise.params.transmitter_persist)}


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
    if layout.get("persist"):
        spec["noise_garbage"] = (np.bool_, (n,))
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
        count_of(meta, k)
    if has_pool:
        count_of(meta, "pool_key")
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
    world = World(sim.n, sim.params.field, sim.robot, sim.rng)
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
        if "noise_garbage" in arrays:
            noise._garbage[:] = arrays["noise_garbage"]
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


def count_of(d: dict, k: str) -> int:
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
