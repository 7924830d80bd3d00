import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import core  # noqa: F401  (registers LemSoccer-v0)
from core.spaces import states as S


def test_check_env_clean():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make("LemSoccer-v0")
        check_env(env.unwrapped)


def test_spaces_and_info_keys():
    env = gym.make("LemSoccer-v0")
    assert env.observation_space == gym.spaces.Discrete(319)
    assert env.action_space == gym.spaces.Discrete(9)
    obs, info = env.reset(seed=0)
    assert info["state_label"] == S.label(obs)
    obs, r, term, trunc, info = env.step(0)
    assert {"primitive_steps", "outcome", "state_label", "true_state", "true_state_label"} <= set(info)
    assert info["primitive_steps"] >= 1


def _trajectory(seed, n=60):
    env = gym.make("LemSoccer-v0")
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [obs]
    for _ in range(n):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        out.append((obs, r, info["primitive_steps"], info["robot_pose"]))
        if term or trunc:
            obs, _ = env.reset()
            out.append(obs)
    return out


def test_same_seed_same_trajectory():
    assert _trajectory(7) == _trajectory(7)
    assert _trajectory(7) != _trajectory(8)


def test_reset_places_robot_and_ball_and_a_straight_shot_scores():
    env = gym.make("LemSoccer-v0")
    obs, info = env.reset(options={"robot": (0.0, 0.9, math.pi / 2), "ball": (0.0, 1.2)})
    assert info["state_label"].startswith("(C,N)")
    total = 0.0
    for _ in range(20):
        obs, r, term, trunc, info = env.step(0)  # FF
        total += r
        if term or trunc:
            break
    assert info["outcome"] == "goal" and total == 1.0 and term


def test_reset_rejects_bad_options():
    env = gym.make("LemSoccer-v0")
    with pytest.raises(ValueError):
        env.reset(options={"robot": (0.0, 0.0, 0.0)})
    with pytest.raises(ValueError):
        env.reset(options={"robot": (5.0, 0.0, 0.0), "ball": (0.0, 0.0)})


def test_render_rgb_array():
    env = gym.make("LemSoccer-v0", render_mode="rgb_array")
    env.reset(seed=1)
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    # the goal is drawn blue at the top centre
    h, w, _ = img.shape
    top = img[: h // 10, w // 2 - 5: w // 2 + 5]
    assert (top[..., 2] > 150).any()
