"""LemSoccer-v0 on its scalar one-field engine against the batched machinery (engine="batched"):
the same observations, rewards, flags, infos and poses over long runs with goals, outs and
timeouts; the truth's lost-side memory following every primitive; reset options refused
when impossible; copies and pickles that continue exactly like the original."""
import copy
import itertools
import math
import pickle
from collections import Counter

import gymnasium as gym
import numpy as np
import pytest

import core  # noqa: F401  (registers LemSoccer-v0)
from core.learning.env import LemSoccerEnv

CONFIGS = {"geometric": {}, "noise": {"noise": "paper"}, "delay": {"delay_frames": 2},
           "eccentric-ball": {"robot": "eccentric-ball"}, "wheels": {"robot": "wheels"}}


def _exact(x):
    """Floats by their bits (hex keeps the sign of zero), containers element by element."""
    if isinstance(x, float):
        return float.hex(x)
    if isinstance(x, (tuple, list)):
        return type(x)(_exact(v) for v in x)
    if isinstance(x, dict):
        return {k: _exact(v) for k, v in x.items()}
    return x


def _run(env, seed, steps):
    """Random actions; every fourth attempt a shot at the goal (mostly FF from behind a
    ball), every eighth one mostly stop-stop (it runs into the 1000-primitive cap)."""
    rng = np.random.default_rng(seed + 100)
    obs, info = env.reset(seed=seed)
    trace, outcomes, attempt = [_exact((obs, info))], Counter(), 0
    for _ in range(steps):
        kind = attempt % 8
        if kind % 4 == 1 and rng.random() < 0.85:
            a = 0
        elif kind == 2 and rng.random() < 0.9:
            a = 4
        else:
            a = int(rng.integers(9))
        step = env.step(a)
        trace.append(_exact(step))
        if step[2] or step[3]:
            outcomes[step[4]["outcome"]] += 1
            attempt += 1
            options = None
            if attempt % 4 == 1:
                x, y, e = rng.uniform(-0.3, 0.3), rng.uniform(-0.6, 1.0), rng.uniform(-0.08, 0.08)
                options = {"robot": (x, y, math.pi / 2 + e), "ball": (x + rng.uniform(-0.05, 0.05), y + 0.33)}
            trace.append(_exact(env.reset(options=options)))
    return trace, outcomes


def _compare(config, seeds, steps):
    seen = Counter()
    for seed in seeds:
        scalar, outcomes = _run(LemSoccerEnv(**config), seed, steps)
        batched, _ = _run(LemSoccerEnv(engine="batched", **config), seed, steps)
        assert len(scalar) == len(batched)
        for i, (a, b) in enumerate(zip(scalar, batched)):
            assert a == b, (seed, i)
        seen += outcomes
    assert {"goal", "out", "timeout"} <= set(seen), seen


@pytest.mark.parametrize("name", CONFIGS)
def test_the_scalar_engine_gives_the_batched_engines_results(name):
    # under noise the state changes nearly every frame: actions are short, attempts long in steps
    _compare(CONFIGS[name], range(5), 1500 if name == "noise" else 300)


@pytest.mark.slow
@pytest.mark.parametrize("name", [*CONFIGS, "vision", "real"])
def test_the_scalar_engine_gives_the_batched_engines_results_over_long_runs(name):
    # long runs: 5 seeds x 3,000 actions on the plain field, one seed on every other kind (the
    # batched engine runs about 5,000 primitives/s on one field, so these dominate the suite)
    config = {"vision": {"mapper": "vision"}, "real": {"robot": "real"}}.get(name, CONFIGS.get(name))
    _compare(config, range(5) if name == "geometric" else range(1), 3000)


@pytest.mark.parametrize("engine,steps", [("scalar", 3000), ("batched", 300)])
def test_without_noise_the_observation_is_the_truth_at_every_step(engine, steps):
    for seed in range(3):
        trace, _ = _run(LemSoccerEnv(engine=engine), seed, steps)
        for item in trace:
            obs, info = item[0], item[-1]
            assert obs == info["true_state"] and info["state_label"] == info["true_state_label"]


@pytest.mark.parametrize("options,match", [
    ({"robot": (0.0, 0.0, 0.0), "ball": (0.5, 0.5), "speed": 1}, "unknown reset options speed"),
    ({"robot": (0.0, 0.0, 0.0), "bal": (0.5, 0.5)}, "unknown reset options bal"),
    ({"robot": (0.0, 0.0, 0.0)}, "both"),
    ({"ball": (0.0, 0.0)}, "both"),
    ({"robot": (0.0, 0.0), "ball": (0.5, 0.5)}, r"\(x, y, theta\)"),
    ({"robot": (0.0, 0.0, 0.0), "ball": (0.5, 0.5, 0.0)}, r"\(x, y\)"),
    ({"robot": ("a", 0.0, 0.0), "ball": (0.5, 0.5)}, "numbers"),
    ({"robot": (0.0, 0.0, float("nan")), "ball": (0.5, 0.5)}, "finite"),
    ({"robot": (1.6, 0.0, 0.0), "ball": (0.5, 0.5)}, "robot .* outside the field"),
    ({"robot": (0.0, 0.0, 0.0), "ball": (0.5, -1.51)}, "ball .* outside the field"),
    ({"robot": (0.0, 0.0, 0.0), "ball": (0.0, 0.0)}, "overlaps the robot's box"),
    ({"robot": (0.0, 0.0, 0.0), "ball": (0.26, 0.0)}, "overlaps the robot's box"),         # front: 0.225 + 0.045
    ({"robot": (0.0, 0.0, math.pi / 2), "ball": (0.0, 0.26)}, "overlaps the robot's box"),
    ({"robot": (0.0, 0.0, 0.0), "ball": (0.0, 0.19)}, "overlaps the robot's box"),         # side: 0.155 + 0.045
    ({"robot": (0.0, 0.0, 0.0), "ball": (0.25, 0.17)}, "overlaps the robot's box"),        # at a corner
])
def test_reset_refuses_unknown_options_and_impossible_placements(options, match):
    env = gym.make("LemSoccer-v0")
    with pytest.raises(ValueError, match=match):
        env.reset(options=options)


def test_reset_takes_every_possible_placement():
    env = LemSoccerEnv()
    for robot, ball in [((0.0, 0.0, 0.0), (0.271, 0.0)), ((0.0, 0.0, 0.0), (0.0, 0.201)),
                        ((0.0, 0.0, math.pi / 2), (0.201, 0.0)), ((0.0, 0.0, 0.0), (0.27, 0.2)),
                        ((1.5, -1.5, 1.0), (-1.5, 1.5)), ((0.0, 0.9, math.pi / 2), (0.0, 1.2))]:
        obs, info = env.reset(options={"robot": robot, "ball": ball})
        assert info["robot_pose"] == robot and info["ball_xy"] == ball
    env.reset(options={})  # no placement asked for: a random start
    with pytest.raises(ValueError, match="engine"):
        LemSoccerEnv(engine="fast")


def _continue(env, rng, n):
    out = []
    for _ in range(n):
        a = 0 if rng.random() < 0.6 else int(rng.integers(9))
        step = env.step(a)
        out.append(_exact(step))
        if step[2] or step[3]:
            out.append(_exact(env.reset(options=_dribble_start(rng) if rng.random() < 0.7 else None)))
    return out


def _dribble_start(rng):
    x = rng.uniform(-0.3, 0.3)
    return {"robot": (x, -1.0, math.pi / 2 + rng.uniform(-0.2, 0.2)), "ball": (x + rng.uniform(-0.1, 0.1), -0.7)}


def _cloudpickle_copy(env):
    cloudpickle = pytest.importorskip("cloudpickle")
    return cloudpickle.loads(cloudpickle.dumps(env))


COPIES = {"deepcopy": copy.deepcopy, "pickle": lambda e: pickle.loads(pickle.dumps(e)), "cloudpickle": _cloudpickle_copy}
COPY_CONFIGS = {"geometric": {}, "geometric+noise+delay": {"noise": "paper", "delay_frames": 2},
                "vision": {"mapper": "vision"}, "vision+noise+delay": {"mapper": "vision", "noise": "paper",
                                                                          "delay_frames": 2},
                "real": {"robot": "real"}}


@pytest.mark.parametrize("how", COPIES)
@pytest.mark.parametrize("name", COPY_CONFIGS)
@pytest.mark.parametrize("made", [False, True])
def test_a_copy_of_the_env_continues_exactly_like_the_original(how, name, made):
    """Copies taken at every step of dribbles (contacts cached in pymunk), through
    ``gym.make``'s wrappers too."""
    env = gym.make("LemSoccer-v0", **COPY_CONFIGS[name]) if made else LemSoccerEnv(**COPY_CONFIGS[name])
    rng = np.random.default_rng(3)
    env.reset(seed=1, options=_dribble_start(rng))
    rounds = 4 if name.startswith("vision") or name == "real" else 12
    cached = 0
    for _ in range(rounds):
        cached += env.unwrapped.engine.field._log is not None  # pymunk holds contacts
        other = COPIES[how](env)
        seed = int(rng.integers(1 << 30))
        assert _continue(other, np.random.default_rng(seed), 8) == _continue(env, np.random.default_rng(seed), 8)
        env = other
    assert cached or rounds < 12
    base = env.unwrapped.engine.mapper.source
    if name.startswith("vision") or name == "real":
        assert np.shares_memory(base._hsv_up, base._hsv)


def test_the_batched_engine_says_it_does_not_pickle():
    env = LemSoccerEnv(engine="batched")
    env.reset(seed=0)
    with pytest.raises(TypeError, match="does not pickle"):
        pickle.dumps(env)


def _primitive_run(env, seed, steps):
    """(trace, per-step infos) of random play, a shot at the goal every other attempt."""
    trace, _ = _run(env, seed, steps)
    steps_only = [item for item in trace if len(item) == 5]
    return trace, steps_only


@pytest.mark.parametrize("seed", range(3))
def test_primitive_actions_are_one_primitive_and_the_engines_agree(seed):
    """``actions="primitive"`` (paper 4.2, Fig 3): every step is one 33 ms primitive, on both
    engines, with the same trajectory bit for bit; most steps leave the state as it was."""
    scalar, s_steps = _primitive_run(gym.make("LemSoccer-v0", actions="primitive"), seed, 400)
    batched, _ = _primitive_run(LemSoccerEnv(engine="batched", actions="primitive"), seed, 400)
    assert len(scalar) == len(batched) and len(s_steps) == 400
    for i, (a, b) in enumerate(zip(scalar, batched)):
        assert a == b, (seed, i)
    assert all(step[4]["primitive_steps"] == 1 for step in s_steps)
    obs = [item[0] for item in scalar]
    same = sum(a == b for a, b in itertools.pairwise(obs)) / (len(obs) - 1)
    assert same > 0.5  # one primitive mostly leaves the image state unchanged (a self-loop)
    # the default still repeats its primitive until the state changes: same start, longer actions
    _, d_steps = _primitive_run(LemSoccerEnv(), seed, 50)
    assert max(step[4]["primitive_steps"] for step in d_steps) > 1


def test_primitive_env_copies_continue_like_the_original():
    env = LemSoccerEnv(actions="primitive")
    env.reset(seed=2, options=_dribble_start(np.random.default_rng(2)))
    other = pickle.loads(pickle.dumps(env))
    assert other.engine.action_cap == 1
    assert _continue(other, np.random.default_rng(5), 30) == _continue(env, np.random.default_rng(5), 30)


@pytest.mark.parametrize("engine", ["scalar", "batched"])
@pytest.mark.parametrize("bad", ["primitives", "State-change", None, 1])
def test_unknown_action_modes_are_refused_by_the_env(engine, bad):
    with pytest.raises(ValueError, match="actions must be one of state-change, primitive"):
        gym.make("LemSoccer-v0", engine=engine, actions=bad)
