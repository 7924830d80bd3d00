"""The native vector environment: sub-env i is ``LemSoccer-v0`` seeded with seed + i.

Gymnasium 1.x ships no checker for vector environments (``gymnasium.utils.env_checker``
checks single envs only), so the API contract is checked here: spaces, dtypes, info masks,
seeding, and outputs equal to ``SyncVectorEnv`` over single envs (``data_equivalence``).
"""
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import core  # noqa: F401  (registers LemSoccer-v0)
from core.learning.vector_env import LemSoccerVectorEnv

N = 4
KEYS = {"primitive_steps", "outcome", "state_label", "action_label", "true_state", "true_state_label",
        "robot_pose", "ball_xy"}


def _same_as_single(i, obs, info, ref_obs, ref_info):
    assert obs[i] == ref_obs
    assert {k for k in info if not k.startswith("_")} - {"final_obs", "final_info"} == set(ref_info) == KEYS
    for k, v in ref_info.items():
        assert info["_" + k][i], k
        assert info[k][i] == v, (i, k, info[k][i], v)


def _actions(rng, n):
    """Random actions, stop-stop more often than uniform (it is the action the fast path skips)."""
    p = np.full(9, 0.75 / 8)
    p[4] = 0.25
    return rng.choice(9, size=n, p=p)


def _compare(steps, seed=11, n=N, **kw):
    """Step the vector env and n single envs alike (NEXT_STEP: an ended sub-env is reset by the
    next step, its action ignored, reward 0); every output of sub-env i must equal single env i's."""
    venv = gym.make_vec("LemSoccer-v0", num_envs=n, **kw)
    refs = [gym.make("LemSoccer-v0", **kw) for _ in range(n)]
    obs, info = venv.reset(seed=seed)
    for i, ref in enumerate(refs):
        _same_as_single(i, obs, info, *ref.reset(seed=seed + i))
    rng = np.random.default_rng(seed)
    ended = np.zeros(n, dtype=bool)
    resets = 0
    for _ in range(steps):
        actions = _actions(rng, n)
        obs, rew, term, trunc, info = venv.step(actions)
        assert obs.dtype == np.int64 and rew.dtype == np.float64 and term.dtype == trunc.dtype == np.bool_
        for i, ref in enumerate(refs):
            if ended[i]:
                ref_obs, ref_info = ref.reset()
                expected = (0.0, False, False)
                resets += 1
            else:
                ref_obs, *expected, ref_info = ref.step(int(actions[i]))
            _same_as_single(i, obs, info, ref_obs, ref_info)
            assert (rew[i], term[i], trunc[i]) == tuple(expected)
        ended = term | trunc
    venv.close()
    return resets


@pytest.mark.parametrize("kw", [{}, {"noise": "paper"}])
def test_sub_env_i_is_the_single_env_seeded_seed_plus_i(kw):
    assert _compare(300, **kw) > 0  # episodes ended and were reset along the way


def test_many_fields_ending_at_different_primitives_equal_the_single_envs():
    """48 sub-envs: the fields in flight shrink batch by batch (core.learning.vector_fields keeps
    them in compact tables), many ending together; each row must stay with its own field."""
    assert _compare(25, seed=2, n=48) > 0


@pytest.mark.parametrize("kw", [{"robot": "real"}, {"robot": "eccentric-ball"}, {"delay_frames": 2},
                                {"engine": "batched"}])
def test_per_field_mappers_and_physical_effects_equal_the_single_env(kw):
    """Camera image, persistent transmitter errors, delay, eccentric ball, unequal wheels: each
    sub-env draws from its own generator as the single env does."""
    _compare(40, seed=3, **kw)


def test_same_step_autoreset_equals_the_single_env():
    venv = gym.make_vec("LemSoccer-v0", num_envs=N, autoreset_mode="SameStep")
    assert venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    refs = [gym.make("LemSoccer-v0") for _ in range(N)]
    venv.reset(seed=5)
    for i, ref in enumerate(refs):
        ref.reset(seed=5 + i)
    rng = np.random.default_rng(5)
    finals = 0
    for _ in range(150):
        actions = _actions(rng, N)
        obs, rew, term, trunc, info = venv.step(actions)
        for i, ref in enumerate(refs):
            ref_obs, *expected, ref_info = ref.step(int(actions[i]))
            assert (rew[i], term[i], trunc[i]) == tuple(expected)
            if term[i] or trunc[i]:
                finals += 1
                assert info["_final_obs"][i] and info["final_obs"][i] == ref_obs
                _same_as_single(i, info["final_obs"], info["final_info"], ref_obs, ref_info)
                ref_obs, ref_info = ref.reset()
            else:
                assert "final_obs" not in info or not info["_final_obs"][i]
            _same_as_single(i, obs, info, ref_obs, ref_info)
    assert finals > 0


def test_make_vec_builds_the_native_env_and_sync_still_works():
    venv = gym.make_vec("LemSoccer-v0", num_envs=3)
    assert isinstance(venv, LemSoccerVectorEnv) and venv.unwrapped is venv
    assert venv.num_envs == 3
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert isinstance(venv.metadata["autoreset_mode"], AutoresetMode)
    assert venv.single_observation_space == gym.spaces.Discrete(319)
    assert venv.single_action_space == gym.spaces.Discrete(9)
    assert venv.observation_space == gym.spaces.MultiDiscrete([319] * 3)
    assert venv.action_space == gym.spaces.MultiDiscrete([9] * 3)
    assert venv.spec.id == "LemSoccer-v0" and venv.spec.kwargs["vectorization_mode"] == "vector_entry_point"
    sync = gym.make_vec("LemSoccer-v0", num_envs=3, vectorization_mode="sync")
    assert isinstance(sync, SyncVectorEnv)


@pytest.mark.parametrize("kw", [{}, {"max_episode_steps": 5}])
def test_outputs_equal_sync_vector_env_of_single_envs(kw):
    """The same observations, rewards, ends and infos (arrays, dtypes and ``_key`` masks) as
    Gymnasium's own SyncVectorEnv over N single envs (with gym.make's TimeLimit for
    ``max_episode_steps``): the vector API, value for value."""
    native = gym.make_vec("LemSoccer-v0", num_envs=N, **kw)
    sync = gym.make_vec("LemSoccer-v0", num_envs=N, vectorization_mode="sync", **kw)
    assert data_equivalence(native.reset(seed=2), sync.reset(seed=2), exact=True)
    native.action_space.seed(2)
    for _ in range(60):
        actions = native.action_space.sample()
        a, b = native.step(actions), sync.step(actions)
        assert data_equivalence(a, b, exact=True)
        assert native.observation_space.contains(a[0])


def test_vector_api_contract():
    venv = gym.make_vec("LemSoccer-v0", num_envs=N)
    with pytest.raises(RuntimeError):
        venv.step(np.zeros(N, dtype=np.int64))  # reset first
    obs, info = venv.reset(seed=0)
    assert venv.observation_space.contains(obs) and obs.dtype == np.int64
    assert all(info["_" + k].all() for k in KEYS)
    assert info["primitive_steps"].dtype == info["true_state"].dtype == np.int64
    obs2, *_ = venv.step(np.full(N, 4))
    assert obs2 is not obs and obs.base is None  # new data every call
    for bad in (np.full(N, 9), np.zeros(N + 1, dtype=int), np.zeros(N), [0] * (N - 1)):
        with pytest.raises(ValueError):
            venv.step(bad)
    with pytest.raises(ValueError):
        venv.reset(options={"robot": (0.0, 0.0, 0.0)})
    with pytest.raises(ValueError):
        venv.reset(options={"robot": (0.0, 0.0, 0.0), "ball": (0.1, 0.0)})  # the ball inside the robot
    with pytest.raises(ValueError):
        venv.reset(options={"speed": 1})
    with pytest.raises(ValueError):
        gym.make_vec("LemSoccer-v0", num_envs=2, mapper="sonar")
    with pytest.raises(ValueError):
        gym.make_vec("LemSoccer-v0", num_envs=2, render_mode="human")
    assert venv.render() == (None,) * N
    venv.close()
    assert venv.closed


def test_placement_options_and_render():
    venv = gym.make_vec("LemSoccer-v0", num_envs=2, render_mode="rgb_array")
    single = gym.make("LemSoccer-v0")
    shot = {"robot": (0.0, 0.9, np.pi / 2), "ball": (0.0, 1.2)}
    obs, info = venv.reset(seed=0, options=shot)
    ref_obs, ref_info = single.reset(seed=0, options=shot)
    for i in range(2):
        _same_as_single(i, obs, info, ref_obs, ref_info)
    for _ in range(20):
        obs, rew, term, _, info = venv.step([0, 0])  # FF into the goal
        if term.all():
            break
    assert term.all() and rew.tolist() == [1.0, 1.0] and list(info["outcome"]) == ["goal", "goal"]
    frames = venv.render()
    assert len(frames) == 2 and all(f.dtype == np.uint8 and f.ndim == 3 for f in frames)
    per_field = {"robot": [(0.0, 0.9, np.pi / 2), (0.5, -0.5, 0.0)], "ball": [(0.0, 1.2), (1.0, -0.5)]}
    _, info = venv.reset(options=per_field)
    assert info["robot_pose"][1] == (0.5, -0.5, 0.0) and info["ball_xy"][1] == (1.0, -0.5)


def test_seeding_same_seed_same_run():
    def run(seed, steps=40):
        venv = gym.make_vec("LemSoccer-v0", num_envs=N)
        out = [venv.reset(seed=seed)]
        rng = np.random.default_rng(0)
        out += [venv.step(rng.integers(9, size=N)) for _ in range(steps)]
        return out

    assert data_equivalence(run(7), run(7), exact=True)
    assert not data_equivalence(run(7), run(8))
    venv = gym.make_vec("LemSoccer-v0", num_envs=N)
    a, _ = venv.reset(seed=[3, 4, 5, 6])
    b, _ = venv.reset(seed=3)
    assert np.array_equal(a, b) and venv.np_random_seed == (3, 4, 5, 6)


def test_fast_forward_of_still_frames_changes_nothing():
    """Stop-stop before a resting ball ends at once with the primitives it would have stood
    through; stepping those frames gives the very same run."""
    def run(fast):
        venv = gym.make_vec("LemSoccer-v0", num_envs=8)
        venv.runner.fast_forward = fast
        out = [venv.reset(seed=1)]
        rng = np.random.default_rng(1)
        out += [venv.step(_actions(rng, 8)) for _ in range(100)]
        return out, venv.runner.skipped

    (fast, skipped), (slow, none) = run(True), run(False)
    assert skipped > 0 and none == 0
    assert data_equivalence(fast, slow, exact=True)


def test_disabled_autoreset_and_reset_mask():
    venv = gym.make_vec("LemSoccer-v0", num_envs=2, autoreset_mode=AutoresetMode.DISABLED)
    goal = {"robot": [(0.0, 0.9, np.pi / 2), (0.0, 0.0, 0.0)], "ball": [(0.0, 1.2), (-1.0, -1.0)]}
    venv.reset(seed=0, options=goal)
    while True:
        obs, _, term, _, _ = venv.step([0, 4])
        if term[0]:
            break
    with pytest.raises(RuntimeError):
        venv.step([0, 4])
    before = obs.copy()
    obs, info = venv.reset(options={"reset_mask": np.array([True, False])})
    assert info["_state_label"].tolist() == [True, False] and info["state_label"][1] is None
    assert obs[1] == before[1]
    venv.step([0, 4])


def test_primitive_actions_equal_the_single_env():
    """``actions="primitive"``: sub-env i steps one primitive an action, as the single env with
    the same kwarg; still frames fast-forwarded one primitive at a time change nothing."""
    assert _compare(300, seed=5, actions="primitive") >= 0
    venv = gym.make_vec("LemSoccer-v0", num_envs=N, actions="primitive")
    assert venv.runner.action_cap == 1
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    resetting = np.zeros(N, dtype=bool)
    for _ in range(200):
        _, _, term, trunc, info = venv.step(_actions(rng, N))
        assert info["_primitive_steps"].all()
        assert (info["primitive_steps"] == np.where(resetting, 0, 1)).all()  # 0: reset by this step
        resetting = term | trunc
    assert venv.runner.skipped > 0  # stop-stop before a resting ball took the fast path


@pytest.mark.parametrize("bad", ["primitives", None])
def test_vector_env_refuses_unknown_action_modes(bad):
    with pytest.raises(ValueError, match="actions must be one of state-change, primitive"):
        gym.make_vec("LemSoccer-v0", num_envs=2, actions=bad)
