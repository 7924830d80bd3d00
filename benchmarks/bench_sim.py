"""Primitive steps per second of the field with the geometric mapper (issue: the field).

Prints one line per configuration: ``bench_sim fields=N workers=W steps_per_s=X``.
Each step is one 33 ms primitive on one field: pymunk physics, outcomes, the
pinhole mapper and the repeat-until-the-state-changes bookkeeping (random actions).
``workers=2`` runs two independent processes (one per core) and sums their rates.

Then the native vector environment, ``gym.make_vec("LemSoccer-v0", num_envs=1024)`` in
this process (random actions; field-primitives counted from ``info["primitive_steps"]``),
as ``key value`` lines:

* ``vector_env_n1024_primitives_per_s`` and ``vector_env_ratio``, to the ``fields=1024
  workers=1`` figure above, measured just after it;
* ``vector_env_cpu_ratio``: the same ratio in this process's CPU time, the two alternating
  in three rounds (steadier when other processes share the cores);
* ``vector_env_skipped_share``: the share of primitives that were still frames, fast-forwarded
  (``core.learning.vector_fields.SoloRunner``), and ``vector_env_stepped_*`` with every
  primitive stepped;
* ``pymunk_ceiling_n1024_primitives_per_s``: pymunk's own batched ceiling for 1024 fields
  (``World.drive`` at constant velocities: physics and batch I/O only), and
  ``vector_env_pymunk_ratio``; ``bench_sim_pymunk_ratio``: the training fields' own figure (mapper
  and action rule included) against it.
* the bounds: ``space_step_floor`` (``cpSpaceStep`` alone on 1024 one-field spaces),
  ``solo_drive`` (the exact design's physics and per-primitive arithmetic at full width),
  ``occupancy_bound_ratio`` (the training loop at the vector env's mean width), and where one
  vector step's time goes against the time it may take at 0.9 (``vector_env_*_ms_per_step``,
  ``run_vector_budget``): ``physics_bound_ratio`` if nothing but the physics and the env's
  own work outside the runner took time, ``physics_mapper_bound_ratio`` with the mapper too.
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
import time

import numpy as np

VECTOR_FIELDS = 1024


def run(fields: int, seconds: float, seed: int = 0, clock=time.perf_counter) -> float:
    from core.learning.runner import ActionRunner
    from core.perception.mapper import GeometricMapper
    from core.sim.starts import sample_anywhere
    from core.sim.world import World

    rng = np.random.default_rng(seed)
    world = World(fields)
    runner = ActionRunner(world, GeometricMapper(fields))
    idx = np.arange(fields)
    runner.place(idx, *sample_anywhere(rng, fields))
    runner.begin(idx, rng.integers(9, size=fields))
    steps = 0
    t0 = clock()
    while clock() - t0 < seconds:
        for _ in range(20):
            end = runner.step()
            steps += fields
            if len(end.idx):
                over = end.idx[end.attempt_over]
                if len(over):
                    runner.place(over, *sample_anywhere(rng, len(over)))
                runner.begin(end.idx, rng.integers(9, size=len(end.idx)))
    return steps / (clock() - t0)


def make_vector_env(fields: int, seed: int = 0):
    import gymnasium as gym

    import core  # noqa: F401  (registers LemSoccer-v0)

    env = gym.make_vec("LemSoccer-v0", num_envs=fields)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    env.step(rng.integers(9, size=fields))
    return env, rng


def run_vector_env(env, rng, seconds: float, clock=time.perf_counter, occupancy: dict | None = None):
    """(field-primitives per second, share fast-forwarded) of the vector env with random actions;
    ``occupancy`` gets the mean number of fields stepped together per primitive."""
    n, runner = env.num_envs, env.unwrapped.runner
    prims, skipped0, it0, st0 = 0, runner.skipped, runner.iterations, runner.stepped
    t0 = clock()
    while clock() - t0 < seconds:
        info = env.step(rng.integers(9, size=n))[4]
        prims += int(info["primitive_steps"].sum())
    rate = prims / (clock() - t0)
    if occupancy is not None:
        occupancy["in_flight"] = (runner.stepped - st0) / max(runner.iterations - it0, 1)
    return rate, (runner.skipped - skipped0) / max(prims, 1)


def run_pymunk(fields: int, seconds: float, seed: int = 0) -> float:
    """pymunk's batched ceiling: ``World.drive`` of every field at constant velocities."""
    from core.sim.starts import sample_anywhere
    from core.sim.world import World

    rng = np.random.default_rng(seed)
    world = World(fields)
    world.place_many(np.arange(fields), *sample_anywhere(rng, fields))
    v, w = world.wheel_velocities(rng.integers(-1, 2, size=fields), rng.integers(-1, 2, size=fields))
    steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(20):
            world.drive(v, w)
        steps += 20 * fields
    return steps / (time.perf_counter() - t0)


def run_space_floor(fields: int, seconds: float, seed: int = 0, clock=time.perf_counter) -> float:
    """The floor of an exact vector env: ``cpSpaceStep`` alone on ``fields`` one-field spaces
    (each a ``World(1)`` at the origin, what the single env steps), called from Python as
    ``core.learning.vector_fields`` does; no velocities set, no poses read, no mapper."""
    from pymunk._chipmunk_cffi import lib

    from core.sim.starts import sample_anywhere
    from core.sim.world import World

    rng = np.random.default_rng(seed)
    robot, theta, ball = sample_anywhere(rng, fields)
    worlds = [World(1, rng=np.random.default_rng(i)) for i in range(fields)]
    for i, w in enumerate(worlds):
        w.place(0, robot[i], float(theta[i]), ball[i])
    spaces = [w.space._space for w in worlds]
    step, dt = lib.cpSpaceStep, worlds[0].p.time_step
    steps = 0
    t0 = clock()
    while clock() - t0 < seconds:
        for _ in range(20):
            for sp in spaces:
                step(sp, dt)
        steps += 20 * fields
    return steps / (clock() - t0)


def run_solo_drive(fields: int, seconds: float, seed: int = 0, clock=time.perf_counter) -> float:
    """The exact design's physics and batch I/O alone: ``SoloFields.drive`` (set velocities, step,
    read poses, the ball's after-step rule, outcomes) of every field at once, every primitive, at
    constant actions: no mapper, no action rule, no field waiting for another."""
    from core.learning.vector_fields import SoloFields
    from core.params import Params
    from core.sim.robot import robot_model
    from core.sim.starts import sample_anywhere

    rng = np.random.default_rng(seed)
    params = Params()
    solo = SoloFields(fields, params, robot_model("ideal", params))
    robot, theta, ball = sample_anywhere(rng, fields)
    for i in range(fields):
        solo.place(i, robot[i], float(theta[i]), ball[i])
    idx = np.arange(fields)
    fl, it = solo.flight(idx, rng.integers(9, size=fields))
    spaces = [solo._spaces[i] for i in range(fields)]
    steps = 0
    t0 = clock()
    while clock() - t0 < seconds:
        for _ in range(20):
            solo.drive(fl, it, spaces)
        steps += 20 * fields
    return steps / (clock() - t0)


def run_vector_budget(env, rng, seconds: float, base: float, target: float = 0.9) -> dict:
    """Where one vector step's time goes, with random actions, against the time it may take at
    ``target`` x ``base`` field-primitives/s: the physics (``SoloFields.step_spaces``: three C
    calls per field in flight), the mapper, and the env's own work outside ``SoloRunner.run``
    (resets, infos). Timed by wrapping those calls (about 1 us each, a few a primitive)."""
    u = env.unwrapped
    runner, fields, mapping = u.runner, u.fields, u.runner.mapping
    spent = {"physics": 0.0, "mapper": 0.0, "run": 0.0}

    def timed(key, fn):
        def call(*a):
            t = time.perf_counter()
            try:
                return fn(*a)
            finally:
                spent[key] += time.perf_counter() - t
        return call

    fields.step_spaces = timed("physics", fields.step_spaces)
    mapping.map = timed("mapper", mapping.map)
    runner.run = timed("run", runner.run)
    n, prims, steps, it0, st0 = env.num_envs, 0, 0, runner.iterations, runner.stepped
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        prims += int(env.step(rng.integers(9, size=n))[4]["primitive_steps"].sum())
        steps += 1
    total = time.perf_counter() - t0
    for name in ("step_spaces", "map", "run"):
        for obj in (fields, mapping, runner):
            obj.__dict__.pop(name, None)
    iters = (runner.iterations - it0) / steps
    width = max(1, round((runner.stepped - st0) / max(runner.iterations - it0, 1)))
    a, b, c = np.ones(width), np.ones(width), np.empty(width)
    reps = 20000
    t = time.perf_counter()
    for _ in range(reps):
        np.multiply(a, b, out=c)
    per_call = (time.perf_counter() - t) / reps
    ms = {k: 1e3 * v / steps for k, v in spent.items()}
    out = {"step": 1e3 * total / steps, "budget": 1e3 * prims / steps / (target * base), "iterations": iters,
           "physics": ms["physics"], "mapper": ms["mapper"], "outside": 1e3 * total / steps - ms["run"],
           "numpy_call_us": 1e6 * per_call, "width": width, "prims": prims / steps}
    fixed = out["physics"] + out["outside"]
    out["left_us"] = 1e3 * (out["budget"] - fixed) / iters
    out["physics_bound"] = out["prims"] / (fixed / 1e3) / base
    out["physics_mapper_bound"] = out["prims"] / ((fixed + out["mapper"]) / 1e3) / base
    return out


def _worker(args):
    return run(*args)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=3.0)
    args = ap.parse_args()
    vector = {}
    for fields, workers in ((1, 1), (1024, 1), (1024, 2)):
        if workers == 1:
            rate = run(fields, args.seconds)
        else:
            with mp.get_context("spawn").Pool(workers) as pool:
                rate = sum(pool.map(_worker, [(fields, args.seconds, s) for s in range(workers)]))
        print(f"bench_sim fields={fields} workers={workers} steps_per_s={rate:.0f}", flush=True)
        if (fields, workers) == (1024, 1):  # measured next to the figure it is compared with
            vector["base"] = rate
            env, rng = make_vector_env(VECTOR_FIELDS)
            occupancy = {}
            vector["fast"], vector["skipped"] = run_vector_env(env, rng, args.seconds, occupancy=occupancy)
            vector["in_flight"] = occupancy["in_flight"]
            vector["at_in_flight"] = run(max(1, round(occupancy["in_flight"])), args.seconds)
            env.unwrapped.runner.fast_forward = False
            vector["stepped"], _ = run_vector_env(env, rng, args.seconds)
            env.unwrapped.runner.fast_forward = True
            vector["budget"] = run_vector_budget(env, rng, args.seconds, rate)
            # the same comparison in this process's CPU time, the two alternating in rounds
            cpu = time.process_time
            rounds = [(run(fields, args.seconds / 3, clock=cpu), run_vector_env(env, rng, args.seconds / 3, cpu)[0])
                      for _ in range(3)]
            vector["cpu_ratio"] = sum(v for _, v in rounds) / sum(b for b, _ in rounds)
            env.close()
            vector["pymunk"] = run_pymunk(VECTOR_FIELDS, args.seconds)
            vector["floor"] = run_space_floor(VECTOR_FIELDS, args.seconds)
            vector["solo"] = run_solo_drive(VECTOR_FIELDS, args.seconds)
    n = VECTOR_FIELDS
    print(f"vector_env_n{n}_primitives_per_s {vector['fast']:.0f}")
    print(f"vector_env_ratio {vector['fast'] / vector['base']:.3f}")
    print(f"vector_env_cpu_ratio {vector['cpu_ratio']:.3f}")
    print(f"vector_env_skipped_share {vector['skipped']:.3f}")
    print(f"vector_env_stepped_n{n}_primitives_per_s {vector['stepped']:.0f}")
    print(f"vector_env_stepped_ratio {vector['stepped'] / vector['base']:.3f}")
    print(f"pymunk_ceiling_n{n}_primitives_per_s {vector['pymunk']:.0f}")
    print(f"vector_env_pymunk_ratio {vector['fast'] / vector['pymunk']:.3f}", flush=True)
    print(f"bench_sim_pymunk_ratio fields={n} {vector['base'] / vector['pymunk']:.3f}", flush=True)
    print(f"space_step_floor_n{n}_primitives_per_s {vector['floor']:.0f}")
    print(f"space_step_floor_ratio {vector['floor'] / vector['base']:.3f}")
    print(f"solo_drive_n{n}_primitives_per_s {vector['solo']:.0f}")
    print(f"solo_drive_ratio {vector['solo'] / vector['base']:.3f}")
    m = round(vector["in_flight"])
    print(f"vector_env_mean_fields_in_flight {vector['in_flight']:.0f}")
    print(f"bench_sim fields={m} workers=1 steps_per_s={vector['at_in_flight']:.0f}")
    bound = vector["at_in_flight"] / vector["base"] / (1.0 - vector["skipped"])
    print(f"occupancy_bound_ratio {bound:.3f}", flush=True)
    b = vector["budget"]
    print(f"vector_env_ms_per_step {b['step']:.2f}")
    print(f"vector_env_ms_per_step_at_0.9 {b['budget']:.2f}")
    print(f"vector_env_primitive_batches_per_step {b['iterations']:.1f}")
    print(f"vector_env_physics_ms_per_step {b['physics']:.2f}")
    print(f"vector_env_outside_run_ms_per_step {b['outside']:.2f}")
    print(f"vector_env_mapper_ms_per_step {b['mapper']:.2f}")
    print(f"vector_env_left_us_per_primitive_batch_at_0.9 {b['left_us']:.1f}")
    print(f"numpy_call_us_at_width_{b['width']} {b['numpy_call_us']:.2f}")
    print(f"physics_bound_ratio {b['physics_bound']:.3f}")
    print(f"physics_mapper_bound_ratio {b['physics_mapper_bound']:.3f}", flush=True)


if __name__ == "__main__":
    main()
