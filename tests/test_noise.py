"""Sensor noise and delay of paper 7b: each source on its own, the delay, the paper preset."""
import math

import gymnasium as gym
import numpy as np
import pytest

import core  # noqa: F401  (registers LemSoccer-v0)
from core.experiments.table1 import mapping_rates
from core.params import Params
from core.perception.factory import make_mapper
from core.perception.mapper import GeometricMapper
from core.perception.noise import (
    NOISE_PRESETS,
    NoiseModel,
    NoiseParams,
    NoisyMapper,
    resolve_noise,
)
from core.perception.vision import VisionMapper
from core.sim.starts import sample_focused
from core.sim.world import World
from core.spaces import states as S

P = Params()
NORTH = math.pi / 2


def focused_features(n=2000, seed=0):
    r, t, b = sample_focused(np.random.default_rng(seed), n, P)
    return GeometricMapper(n, P.field, P.camera, P.states).features(r, t, b)


def test_presets_and_defaults():
    assert not NOISE_PRESETS["none"].active and NOISE_PRESETS["paper"].active
    assert NOISE_PRESETS["paper"].delay_frames == 0 and NOISE_PRESETS["paper+delay"].delay_frames == 2
    assert resolve_noise("paper", delay_frames=3).delay_frames == 3
    assert resolve_noise(None) == NoiseParams()
    with pytest.raises(ValueError):
        resolve_noise("static")
    # off by default: no options, a plain mapper
    assert isinstance(make_mapper("geometric", 2, P), GeometricMapper)
    assert VisionMapper(2, P).noise is None


def test_missed_ball_edge_makes_the_ball_smaller():
    feat = focused_features()
    model = NoiseModel(len(feat["ball_seen"]), NoiseParams(ball_edge_miss=1.0), rng=np.random.default_rng(1))
    out = model.perturb(feat)
    seen = feat["ball_seen"]
    ratio = out["ball_d"][seen] / feat["ball_d"][seen]
    lo, hi = NoiseParams().ball_shrink
    assert (ratio >= lo - 1e-12).all() and (ratio <= hi + 1e-12).all()
    shift = np.abs(out["ball_x"] - feat["ball_x"])[seen] * 40  # px
    assert shift == pytest.approx((feat["ball_d"] - out["ball_d"])[seen] / 2)  # half the lost width
    assert np.array_equal(out["ball_d"][~seen], feat["ball_d"][~seen])
    assert feat["ball_d"] is not out["ball_d"]  # the mapper's own features are left alone


def test_missed_goal_edge_shortens_one_side():
    feat = focused_features()
    model = NoiseModel(len(feat["goal_seen"]), NoiseParams(goal_edge_miss=1.0), rng=np.random.default_rng(2))
    out = model.perturb(feat)
    seen = feat["goal_seen"]
    assert (out["goal_h"][seen] <= feat["goal_h"][seen] + 1e-9).all()
    changed = np.abs(out["goal_o"] - feat["goal_o"])[seen]
    assert (changed > 0.05).mean() > 0.8  # one side shorter: the orientation moves
    sp = P.states
    orient = lambda o: np.digitize(o, [-sp.orientation_split, sp.orientation_split])  # noqa: E731
    assert (orient(out["goal_o"][seen]) != orient(feat["goal_o"][seen])).mean() > 0.3


def test_phantom_regions():
    feat = focused_features()
    out = NoiseModel(len(feat["goal_seen"]), NoiseParams(phantom=1.0), rng=np.random.default_rng(3)).perturb(feat)
    assert out["ball_seen"].all() and out["goal_seen"].all()  # lost objects appear
    seen = feat["ball_seen"]
    assert (out["ball_d"][seen] > feat["ball_d"][seen]).all()  # seen ones grow
    assert (np.abs(out["ball_x"][~seen]) <= 1).all()


def test_transmitter_gives_completely_wrong_states():
    n = 20000
    states = np.random.default_rng(4).integers(0, S.N_STATES, n)
    always = NoiseModel(n, NoiseParams(transmitter=1.0), rng=np.random.default_rng(5)).transmit(states)
    b0, g0 = S.decode(states)
    b1, g1 = S.decode(always)
    assert ((b1 != b0) & (g1 != g0)).all() and ((always >= 0) & (always < S.N_STATES)).all()
    sometimes = NoiseModel(n, NoiseParams(transmitter=0.15), rng=np.random.default_rng(6)).transmit(states)
    assert np.mean(sometimes != states) == pytest.approx(0.15, abs=0.01)


def test_delay_of_k_frames():
    world = World(2, P.field)
    clean = GeometricMapper(2, P.field, P.camera, P.states)
    late = make_mapper("geometric", 2, P, delay_frames=2, rng=np.random.default_rng(0))
    assert isinstance(late, NoisyMapper)
    world.place(0, (0.0, 0.0), NORTH, (0.0, 0.8))
    world.place(1, (0.0, 0.0), -NORTH, (0.0, 0.8))
    clean.reset(world, [0, 1]); late.reset(world, [0, 1])
    truth, seen = [], []
    for k in range(8):  # turn both robots a little every frame
        for i in range(2):
            world.place(i, (0.0, 0.0), world.robot_theta[i] + 0.15, (0.0, 0.8))
        truth.append(clean.map(world)); seen.append(late.map(world))
    truth, seen = np.array(truth), np.array(seen)
    assert len(set(truth[:, 0])) > 2  # the state does change
    assert np.array_equal(seen[2:], truth[:-2])  # what is seen now happened two frames ago
    assert np.array_equal(seen[:2], np.repeat(truth[:1], 2, axis=0))  # a new attempt starts full
    late.reset(world, [1])  # restarting one field refills only its line
    s = late.map(world)
    assert s[1] == clean.map(world)[1] and s[0] == truth[-2, 0]


def test_noise_is_reproducible_from_its_generator():
    def run(seed):
        world = World(8, P.field)
        r, t, b = sample_focused(np.random.default_rng(9), 8, P)
        for i in range(8):
            world.place(i, r[i], t[i], b[i])
        m = make_mapper("geometric", 8, P, noise="paper", rng=np.random.default_rng(seed))
        m.reset(world, np.arange(8))
        return np.array([m.map(world) for _ in range(30)])

    assert np.array_equal(run(1), run(1)) and not np.array_equal(run(1), run(2))


def test_vision_mapper_takes_noise_and_delay():
    world = World(4, P.field)
    r, t, b = sample_focused(np.random.default_rng(10), 4, P)
    for i in range(4):
        world.place(i, r[i], t[i], b[i])
    m = make_mapper("vision", 4, P, noise="paper", delay_frames=2, rng=np.random.default_rng(0))
    assert isinstance(m, VisionMapper) and m.noise.params.delay_frames == 2 and m.noise.params.transmitter > 0
    m.reset(world, np.arange(4))
    first = m.map(world)
    assert first.shape == (4,)
    wrapped = NoisyMapper(VisionMapper(4, P), noise="paper", rng=np.random.default_rng(0))
    wrapped.reset(world, np.arange(4))
    assert wrapped.map(world).shape == (4,) and wrapped.name == "vision"
    env = gym.make("LemSoccer-v0", mapper="vision", noise="paper", delay_frames=2)

    def trajectory(seed):
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        out = [obs]
        for _ in range(8):
            obs, _, term, trunc, _ = env.step(env.action_space.sample())
            out.append(obs)
            if term or trunc:
                env.reset()
        return out

    assert trajectory(3) == trajectory(3)  # the noise draws from the env's generator
    assert all(0 <= s < S.N_STATES for s in trajectory(4))


def test_paper_preset_lands_near_table_1():
    """Paper 6.2: about 60% of the time steps mapped completely correctly, about 15%
    completely wrongly (ball and goal sub-states both wrong)."""
    r = mapping_rates("paper", "geometric", n_fields=64, n_primitives=600, seed=0)
    assert r["correct"] == pytest.approx(0.60, abs=0.06), r
    assert r["completely_wrong"] == pytest.approx(0.15, abs=0.03), r
    assert r["correct_both_seen"] == pytest.approx(0.60, abs=0.08), r
    assert r["completely_wrong_both_seen"] == pytest.approx(0.15, abs=0.05), r
    clean = mapping_rates("none", "geometric", n_fields=16, n_primitives=100, seed=0)
    assert clean["correct"] == 1.0 and clean["completely_wrong"] == 0.0


def test_trace_with_vision_and_noise(tmp_path):
    from core.experiments.table1 import trace_attempt

    rows = trace_attempt(seed=2, mapper="vision", noise="paper", delay_frames=2, max_actions=6,
                         save_frames=str(tmp_path))
    assert rows and all(isinstance(r["errors"], int) and 0 <= r["errors"] <= 5 for r in rows)
    assert len(list(tmp_path.glob("frame_*.png"))) == len(rows)
    for r in rows:
        assert (r["errors"] == 0) == (r["state"] == r["true_state"])
