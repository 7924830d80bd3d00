"""Pins the exact results of short runs, so that a change of layout cannot change behaviour.

Each hash is of the raw bytes of a Q-table or of per-attempt outcome arrays. A change that
moves code must leave every one as it is; a change that means to alter behaviour (a new
reading of the paper) updates them in the same commit and says so. Last such change: at
a LEM shift every field restarts from the new set and S_k's first window opens then, and
k updates of one cell in a batch step move it as k sequential Eqn 3 steps (the hashes of
the learned tables and of the learned policy's evaluations changed; servo, fuzzy, random,
the grid world and the env did not).
"""
import hashlib

import gymnasium as gym
import numpy as np

import core  # noqa: F401  (registers LemSoccer-v0)
from core.experiments import gridworld as gw
from core.experiments.controllers import make_controller
from core.experiments.evaluate import evaluate
from core.learning.config import TrainConfig
from core.learning.training import Trainer


def digest(*arrays) -> str:
    m = hashlib.sha256()
    for a in arrays:
        m.update(np.ascontiguousarray(a).tobytes())
    return m.hexdigest()[:16]


def _trained():
    t = Trainer(TrainConfig(steps=150_000, fields=48, seed=3, dt=200))
    t.run()
    return t


def test_short_training_run_is_pinned():
    t = _trained()
    assert [s["step"] for s in t.summary()["shifts"]] == [14112, 23952]
    assert digest(t.q) == "1666de69918612ed"


def test_short_vision_training_run_is_pinned():
    t = Trainer(TrainConfig(steps=60_000, fields=32, seed=5, dt=300, mapper="vision", noise="paper",
                            curriculum="lem-ball-position"))
    t.run()
    assert digest(t.q) == "cfed076ba95ab4be"


def test_two_worker_training_run_is_pinned():
    t = Trainer(TrainConfig(steps=40_000, fields=40, seed=2, dt=200, workers=2, chunk=8))
    t.run()
    assert digest(t.q) == "4580eaa8b620c701"


def test_short_evaluations_are_pinned():
    q = _trained().q
    expected = {"learned": "8f52c6e2d88b2a3e", "servo1": "a7e5f0233b2a42a2", "servo2": "83342392230c3d3c",
                "fuzzy": "7ce626080da6e227", "random": "e845d2bca46531ec"}
    got = {}
    for name in expected:
        r = evaluate(make_controller(name, qtable=q), episodes=60, seed=2)
        got[name] = digest(r.outcome, r.actions, r.primitives)
    assert got == expected
    r = evaluate(make_controller("learned", qtable=q), episodes=30, seed=1, mapper="vision", noise="paper",
                 delay_frames=2)
    assert digest(r.outcome, r.actions, r.primitives) == "8a88ceaf66379cf5"


def test_grid_world_search_is_pinned():
    res = gw.search_time(5, "lem", np.random.default_rng(4))
    assert (res["steps"], res["shifts"], digest(res["Q"])) == (736, [26, 221, 624], "2a570ac27255ce8b")


def test_env_trajectory_is_pinned():
    env = gym.make("LemSoccer-v0", mapper="geometric", noise="paper")
    obs, info = env.reset(seed=7)
    rng = np.random.default_rng(0)
    trace = [obs]
    for _ in range(300):
        obs, r, term, trunc, info = env.step(int(rng.integers(9)))
        trace += [obs, r, term, info["true_state"]]
        if term or trunc:
            obs, info = env.reset()
            trace.append(obs)
    assert digest(np.array(trace, dtype=float)) == "560e6107b76ea55c"

