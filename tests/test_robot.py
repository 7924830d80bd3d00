"""The real robot's effects (paper 6.2, 7): each preset switches on what it says, and every
effect is deterministic for a seed."""
import gymnasium as gym
import numpy as np
import pytest

import core  # noqa: F401  (registers LemSoccer-v0)
from core.experiments.controllers import make_controller
from core.experiments.evaluate import evaluate
from core.perception.factory import make_mapper, persistent_noise
from core.perception.noise import NOISE_PRESETS, NoiseModel
from core.sim.robot import ROBOTS, robot_model
from core.sim.world import World
from core.spaces import states as S


def test_each_preset_switches_on_one_effect_and_real_all():
    ideal = robot_model("ideal")
    assert not (ideal.image or ideal.noise or ideal.delay_frames or ideal.physical)
    effects = {"image": "image", "noise": "noise", "delay": "delay_frames", "eccentric-ball": "eccentric_turn",
               "wheels": "wheel_mismatch"}
    for name, attr in effects.items():
        m = robot_model(name)
        on = {a for a in effects.values() if getattr(m, a)}
        assert on == {attr}, name
    real = robot_model("real")
    assert all(getattr(real, a) for a in effects.values())
    assert set(ROBOTS) == {"ideal", "real", *effects}
    with pytest.raises(ValueError, match="robot must be one of"):
        robot_model("android")


def test_persistent_transmitter_errors_keep_the_share_and_come_in_bursts():
    n, frames = 4000, 60
    plain = NoiseModel(n, NOISE_PRESETS["paper"], rng=np.random.default_rng(1))
    lasting = NoiseModel(n, persistent_noise(0.5), rng=np.random.default_rng(1))
    states = np.full(n, S.encode(S.ball_substate(1, 1), S.goal_substate(1, 1, 1)))
    hits = {}
    for name, model in (("plain", plain), ("lasting", lasting)):
        seq = np.array([model.transmit(states.copy(), np.arange(n)) != states for _ in range(frames)])
        hits[name] = seq
    share = {k: v.mean() for k, v in hits.items()}
    assert abs(share["lasting"] - share["plain"]) < 0.01  # the same share of garbage frames ...
    again = {k: (v[1:] & v[:-1]).mean() / v[:-1].mean() for k, v in hits.items()}
    assert again["plain"] < 0.2 and again["lasting"] > 0.4  # ... but a garbage frame is followed by another


def test_a_new_attempt_ends_a_burst():
    m = NoiseModel(8, persistent_noise(1.0), rng=np.random.default_rng(0))
    m._garbage[:] = True
    m.reset(np.arange(8))
    assert not m._garbage.any()


def _rollout(seed, robot):
    world = World(16, None, robot_model(robot), np.random.default_rng(seed))
    world.place_many(np.arange(16), np.zeros((16, 2)), np.full(16, np.pi / 2), np.tile([0.0, 0.3], (16, 1)),
                     np.tile([0.0, 1.0], (16, 1)))
    out = []
    for _ in range(20):
        world.step(np.ones(16), np.ones(16))
        out.append(world.ball_xy.copy())
    return np.array(out)


def test_the_eccentric_ball_is_random_but_seeded_and_the_ideal_ball_rolls_straight():
    a, b, c = _rollout(3, "eccentric-ball"), _rollout(3, "eccentric-ball"), _rollout(4, "eccentric-ball")
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    straight = _rollout(3, "ideal")
    assert np.allclose(straight[:, :, 0], 0.0)  # kicked straight up the field, it stays on x = 0
    assert np.abs(a[-1, :, 0]).max() > 1e-3     # the eccentric one drifts off the line
    with pytest.raises(ValueError, match="needs a random generator"):
        World(1, None, robot_model("eccentric-ball"))


def test_unequal_wheels_turn_a_robot_driving_straight():
    v, w = World(1, None, robot_model("wheels")).wheel_velocities(np.array([1]), np.array([1]))
    assert w[0] > 0 and v[0] > 0
    assert World(1).wheel_velocities(np.array([1]), np.array([1]))[1][0] == 0.0


def test_the_real_robot_maps_the_camera_image_with_lasting_noise_and_delay():
    m = make_mapper("geometric", 2, robot=robot_model("real"))
    assert type(m).__name__ == "VisionMapper"
    assert m.noise.params.delay_frames == 2 and m.noise.params.transmitter_persist == 0.5


def test_evaluation_and_env_on_the_real_robot_are_seeded():
    q = np.zeros((319, 9))
    q[:, 0] = 1.0  # always forward
    r1 = evaluate(make_controller("learned", qtable=q), episodes=20, seed=5, robot="eccentric-ball")
    r2 = evaluate(make_controller("learned", qtable=q), episodes=20, seed=5, robot="eccentric-ball")
    np.testing.assert_array_equal(r1.primitives, r2.primitives)
    assert r1.summary()["robot"] == "eccentric-ball"
    trails = []
    for _ in range(2):
        env = gym.make("LemSoccer-v0", robot="eccentric-ball")
        env.reset(seed=2, options={"robot": (0.0, -0.5, np.pi / 2), "ball": (0.0, -0.1)})
        trails.append([tuple(env.step(0)[4]["ball_xy"]) for _ in range(5)])
    assert trails[0] == trails[1]
