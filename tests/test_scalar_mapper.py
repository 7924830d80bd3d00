"""The scalar one-pose mapper (core.perception.scalar) pinned to the numpy one it copies
(core.perception.mapper): the same projection, features, true sides, states and memory over
thousands of random poses, on every class boundary and on the projection's edge cases; the
noise model's one-field methods pinned to its array methods (the same draws, the same
results); the vision mapper's one-image measurement equal to its batch one, and its
buffers attached again after a copy."""
import copy
import math
import pickle
from dataclasses import replace

import numpy as np
import pytest

from core.params import Params
from core.perception.factory import make_field_mapper, make_mapper, persistent_noise
from core.perception.mapper import (
    _classify_projection,
    _project,
    _Projection,
    classify,
    project_features,
)
from core.perception.noise import NoiseModel, NoiseParams
from core.perception.scalar import FEATURES, Projector
from core.perception.vision import VisionMapper
from core.sim.field import Field
from core.sim.starts import sample_focused
from core.sim.world import World

P = Params()
PR = Projector(P.field, P.camera, P.states)
H, NEAR_R = P.field.half, P.camera.near + P.field.ball_radius


def poses(rng, n):
    """Random poses, a fifth of them each with an edge case: headings along the axes (the
    goal segment parallel to a clipping line), robots on and around the goal line, balls at
    the robot centre, at the near limit of depth and around the robot, far outside."""
    robot = rng.uniform(-1.6, 1.6, (n, 2))
    ball = rng.uniform(-1.7, 1.7, (n, 2))
    theta = rng.uniform(-4.0, 4.0, n)
    k = n // 6
    theta[:k] = rng.choice([0.0, math.pi / 2, -math.pi / 2, math.pi, -math.pi, math.pi / 4, 3 * math.pi / 2], k)
    robot[k:2 * k, 1] = rng.choice([H, np.nextafter(H, 0), np.nextafter(H, 9), 1.48, 1.4, 1.6], k)
    theta[k:2 * k:2] = rng.choice([math.pi / 2, -math.pi / 2, 0.0, math.pi], len(theta[k:2 * k:2]))
    robot[2 * k:3 * k, 0] = rng.choice([0.45, -0.45, 0.0, 0.9, -0.9], k)
    ball[3 * k:4 * k] = robot[3 * k:4 * k] + rng.normal(0.0, 0.05, (k, 2))
    ball[3 * k:3 * k + k // 4] = robot[3 * k:3 * k + k // 4]  # at the camera: depth 0
    # depth exactly the near limit, and one float either side, straight ahead along +x
    m = 4 * k + np.arange(k)
    robot[m], theta[m] = 0.0, 0.0
    ball[m, 0] = rng.choice([NEAR_R, np.nextafter(NEAR_R, 0), np.nextafter(NEAR_R, 1), 0.0, -NEAR_R], k)
    ball[m, 1] = rng.choice([0.0, 0.01, -0.01, 0.2], k)
    ball[5 * k:6 * k] *= 3.0
    return robot, theta, ball


def _scalar_map(robot, theta, ball, memory):
    """Scalar projection + classification of every pose; memory (2, n) updated like numpy's."""
    states, feats, sides = [], [], []
    mem = memory.T.tolist()
    for (x, y), th, (bx, by), m in zip(robot.tolist(), theta.tolist(), ball.tolist(), mem):
        raw = PR.project(x, y, math.cos(th), math.sin(th), bx, by)
        states.append(PR.classify_projection(raw, m))
        feats.append(PR.features(raw))
        sides.append(PR.sides(raw))
    return states, feats, sides, np.array(mem, dtype=np.int8).T


@pytest.mark.parametrize("seed", range(4))
def test_scalar_projection_and_states_equal_numpy(seed):
    rng = np.random.default_rng(seed)
    n = 6000
    robot, theta, ball = poses(rng, n)
    memory = rng.choice(np.array([-1, 1], dtype=np.int8), (2, n))
    expected_memory = memory.copy()
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        expected = _classify_projection(_project(robot, theta, ball, P.field, P.camera, P.states), expected_memory,
                                        P.states, P.camera)
    states, feats, sides, got_memory = _scalar_map(robot, theta, ball, memory)
    assert states == expected.tolist()
    assert np.array_equal(got_memory, expected_memory)
    f = project_features(robot, theta, ball, P.field, P.camera, P.states)
    table = [f[k].tolist() for k in FEATURES]
    assert feats == [list(row) for row in zip(*table)]  # float for float
    assert sides == np.stack([f["ball_side"], f["goal_side"]], axis=1).tolist()
    # and classify of the features, scalar and numpy
    bm, gm = memory[0].copy(), memory[1].copy()
    from_features = classify(f, bm, gm, P.states)
    mem = memory.T.tolist()
    assert [PR.classify(ft, m) for ft, m in zip(feats, mem)] == from_features.tolist() == expected.tolist()
    assert np.array_equal(np.array(mem, dtype=np.int8).T, np.stack([bm, gm]))
    # the edge cases were there: balls at the camera, goals clipped away by a parallel line
    assert not f["ball_seen"][3 * (n // 6):3 * (n // 6) + n // 24].any() and f["goal_seen"].any()


def _boundary(value, rng, n):
    """The value, the floats either side of it, and values around it."""
    choices = [value, np.nextafter(value, -np.inf), np.nextafter(value, np.inf)]
    return np.where(rng.random(n) < 0.7, rng.choice(choices, n), value + rng.normal(0, 0.05 * (abs(value) + 1), n))


def test_classify_equals_numpy_on_every_class_boundary():
    sp = P.states
    rng = np.random.default_rng(11)
    n = 20000
    s = sp.position_split
    feat = {
        "ball_seen": rng.random(n) < 0.8, "goal_seen": rng.random(n) < 0.8,
        "ball_x": _boundary(rng.choice([-s, s, 0.0, -0.0]), rng, n) * rng.choice([1, -1], n),
        "ball_d": _boundary(1.0, rng, n) * rng.choice([sp.ball_near_px, sp.ball_far_px], n),
        "goal_x": _boundary(s, rng, n) * rng.choice([1.0, -1.0, 0.0], n),
        "goal_h": _boundary(1.0, rng, n) * rng.choice([sp.goal_near_px, sp.goal_far_px], n),
        "goal_o": _boundary(sp.orientation_split, rng, n) * rng.choice([1.0, -1.0, 0.0], n),
    }
    for k in ("ball_x", "ball_d", "goal_x", "goal_h", "goal_o"):  # exact boundary values, not scaled copies
        exact = rng.random(n) < 0.3
        feat[k][exact] = rng.choice({"ball_x": [-s, s, 0.0], "ball_d": [sp.ball_near_px, sp.ball_far_px],
                                     "goal_x": [-s, s, 0.0], "goal_h": [sp.goal_near_px, sp.goal_far_px],
                                     "goal_o": [-sp.orientation_split, sp.orientation_split]}[k], int(exact.sum()))
    memory = rng.choice(np.array([-1, 1], dtype=np.int8), (2, n))
    bm, gm = memory[0].copy(), memory[1].copy()
    expected = classify(feat, bm, gm, sp)
    rows = [feat[k].tolist() for k in FEATURES]
    mem = memory.T.tolist()
    assert [PR.classify(list(f), m) for f, m in zip(zip(*rows), mem)] == expected.tolist()
    assert np.array_equal(np.array(mem, dtype=np.int8).T, np.stack([bm, gm]))


@pytest.mark.parametrize("heights_positive", [True, False])
def test_classify_projection_equals_numpy_on_every_class_boundary(heights_positive):
    sp, half_w = P.states, P.camera.width / 2.0
    rng = np.random.default_rng(12)
    n = 20000
    s = sp.position_split
    raw = _Projection()
    raw.seen = rng.random((2, n)) < 0.8
    raw.ball_u = _boundary(s * half_w, rng, n) * rng.choice([1.0, -1.0, 0.0], n)
    raw.goal_u = np.stack([_boundary(s * half_w, rng, n) * rng.choice([1.0, -1.0], n), rng.normal(0, 20, n)])
    raw.goal_u[1] = np.where(rng.random(n) < 0.5, raw.goal_u[1], 2 * s * half_w * rng.choice([1, -1], n) - raw.goal_u[0])
    h1 = _boundary(1.0, rng, n) * rng.choice([sp.goal_near_px, sp.goal_far_px, 0.0], n)
    h2 = np.where(rng.random(n) < 0.5, h1 * (1 + rng.choice([sp.orientation_split, -sp.orientation_split, 0.0], n)),
                  _boundary(1.0, rng, n) * rng.choice([sp.goal_near_px, sp.goal_far_px], n))
    raw.goal_h = np.stack([h1, h2])
    raw.size = np.stack([_boundary(1.0, rng, n) * rng.choice([sp.ball_near_px / 2, sp.ball_far_px / 2], n),
                         np.maximum(h1, h2)])
    raw.lateral = rng.normal(0, 1, (3, n))
    raw.heights_positive = heights_positive
    if heights_positive:  # then every seen goal has a positive height
        raw.seen[1] &= raw.size[1] > 0
    memory = rng.choice(np.array([-1, 1], dtype=np.int8), (2, n))
    expected_memory = memory.copy()
    with np.errstate(divide="ignore", invalid="ignore"):  # unseen goals of height 0
        expected = _classify_projection(raw, expected_memory, sp, P.camera)
    pr = Projector(P.field, P.camera, sp)
    pr.heights_positive = heights_positive
    mem = memory.T.tolist()
    got = []
    for i in range(n):
        t = (bool(raw.seen[0, i]), float(raw.ball_u[i]), float(raw.size[0, i]), bool(raw.seen[1, i]),
             float(raw.goal_u[0, i]), float(raw.goal_u[1, i]), float(raw.goal_h[0, i]), float(raw.goal_h[1, i]),
             float(raw.size[1, i]))
        got.append(pr.classify_projection(t, mem[i]))
    assert got == expected.tolist()
    assert np.array_equal(np.array(mem, dtype=np.int8).T, expected_memory)


def _random_features(rng, n):
    seen_b, seen_g = rng.random(n) < 0.7, rng.random(n) < 0.7
    return {"ball_seen": seen_b, "ball_x": np.where(seen_b, rng.uniform(-1.2, 1.2, n), 0.0),
            "ball_d": np.where(seen_b, rng.uniform(0.5, 40, n), 0.0), "goal_seen": seen_g,
            "goal_x": np.where(seen_g, rng.uniform(-1.2, 1.2, n), 0.0),
            "goal_h": np.where(seen_g, rng.uniform(0.5, 60, n), 0.0),
            "goal_o": np.where(seen_g, rng.choice([0.0, 0.3, -0.3, 0.12, -0.12, 1.0], n) * rng.random(n), 0.0)}


NOISES = [NoiseParams(ball_edge_miss=0.5, goal_edge_miss=0.5, phantom=0.3, transmitter=0.3, delay_frames=3),
          "paper", persistent_noise(0.5), replace(persistent_noise(0.9), delay_frames=2), None]


@pytest.mark.parametrize("noise", NOISES)
def test_the_noise_models_one_field_methods_equal_its_array_methods(noise):
    rng = np.random.default_rng(4)
    n = 4000
    feats = _random_features(rng, n)
    arrays, scalar = NoiseModel(1, noise, rng=np.random.default_rng(9)), NoiseModel(1, noise, rng=np.random.default_rng(9))
    bm, gm = np.ones(1, np.int8), np.ones(1, np.int8)
    mem = [1, 1]
    for i in range(n):
        if i % 97 == 0:
            arrays.reset([0])
            scalar.reset(0)
        one = {k: v[i:i + 1] for k, v in feats.items()}
        expected, _ = arrays.states(one, None, bm, gm, P.states)
        got = scalar.state_one([one[k][0].item() for k in FEATURES], mem, PR)
        assert got == int(expected[0]), i
        assert mem == [int(bm[0]), int(gm[0])]
        assert scalar.rng.bit_generator.state == arrays.rng.bit_generator.state
    assert arrays._line.tolist() == scalar._line.tolist()


@pytest.mark.parametrize("noise", NOISES[:4])
def test_perturb_one_transmit_one_and_delay_one_draw_like_the_array_methods(noise):
    rng = np.random.default_rng(5)
    n = 3000
    feats = _random_features(rng, n)
    a, b = NoiseModel(1, noise, rng=np.random.default_rng(2)), NoiseModel(1, noise, rng=np.random.default_rng(2))
    states = rng.integers(0, 319, n)
    for i in range(n):
        one = {k: v[i:i + 1] for k, v in feats.items()}
        expected = a.perturb(one)
        got = b.perturb_one([one[k][0].item() for k in FEATURES])
        assert got == [expected[k][0].item() for k in FEATURES], i
        assert a.transmit(states[i:i + 1]).tolist() == [b.transmit_one(int(states[i]))]
        if i % 50 == 0:
            a.reset([0])
            b.reset(0)
        assert a.delay(states[i:i + 1]).tolist() == [b.delay_one(int(states[i]))]
        assert a.rng.bit_generator.state == b.rng.bit_generator.state
    assert a._line.tolist() == b._line.tolist() and a._garbage.tolist() == b._garbage.tolist()


@pytest.mark.parametrize("noise,delay", [("none", 0), ("paper", 0), ("none", 2), ("paper", 2)])
def test_the_field_mapper_follows_the_batched_mapper_along_a_run(noise, delay):
    """``make_field_mapper`` on a Field against ``make_mapper`` on World(1), placed and
    driven alike: states, memories and generator draws stay equal."""
    world, field = World(1), Field()
    batched = make_mapper("geometric", 1, P, noise, delay, np.random.default_rng(1))
    one = make_field_mapper("geometric", P, noise, delay, np.random.default_rng(1))
    rng = np.random.default_rng(8)
    for episode in range(40):
        r, t, b = sample_focused(rng, 1, P)
        world.place(0, r[0], t[0], b[0])
        field.place(r[0], t[0], b[0])
        if hasattr(batched, "reset_and_map"):
            expected = batched.reset_and_map(world, [0])
        else:
            batched.reset(world, [0])
            expected = batched.map(world, [0])
        assert one.reset_and_map(field) == int(expected[0])
        for _ in range(40):
            v, w = rng.uniform(-1.1, 1.1), rng.uniform(-4.8, 4.8)
            world.drive(np.array([v]), np.array([w]))
            field.drive(v, w)
            assert one.map(field) == int(batched.map(world)[0])
            assert one.memory == [int(batched.ball_memory[0]), int(batched.goal_memory[0])]
    if one.noise is not None:
        assert one.noise.rng.bit_generator.state == batched.noise.rng.bit_generator.state


def test_measure_one_equals_the_vision_mappers_features():
    m = VisionMapper(1, P)
    r, t, b = sample_focused(np.random.default_rng(6), 400, P)
    for i in range(len(t)):
        f = m.features(r[i:i + 1], t[i:i + 1], b[i:i + 1])
        assert m.measure_one(r[i], t[i], b[i]) == [f[k][0].item() for k in FEATURES]


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_a_copied_vision_mapper_has_its_buffers_attached(how):
    m = VisionMapper(2, P, noise="paper", delay_frames=2, rng=np.random.default_rng(0))
    c = copy.deepcopy(m) if how == "deepcopy" else pickle.loads(pickle.dumps(m))
    for x in (m, c):
        assert np.shares_memory(x._hsv_up, x._hsv) and np.shares_memory(x._hue_low, x._hue)
        assert x._batch.shape[0] > 1
    assert not np.shares_memory(c._hsv, m._hsv) and c.noise.rng is not m.noise.rng
    r, t, b = sample_focused(np.random.default_rng(7), 300, P)
    for i in range(len(t)):
        assert m.measure_one(r[i], t[i], b[i]) == c.measure_one(r[i], t[i], b[i])
