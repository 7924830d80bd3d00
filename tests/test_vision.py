"""The camera image and the vision mapper: same camera and same states as the geometric mapper."""
import math
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest

import core  # noqa: F401  (registers LemSoccer-v0)
from core.params import Params
from core.perception.agreement import agreement, boundary_check
from core.perception.camera import (
    BALL_RED,
    GOAL_BLUE,
    WALL,
    Camera,
    annotate,
    render_camera,
)
from core.perception.factory import make_mapper
from core.perception.mapper import GeometricMapper, project_features
from core.perception.measurement import FEATURE_KEYS, OUTLINE_KEYS
from core.perception.vision import VisionMapper
from core.sim.world import World
from core.spaces import states as S

P = Params()
NORTH = math.pi / 2  # robot at the origin facing the goal: lateral offset = x, depth = y


def features_both(robot_xy, theta, ball_xy):
    geo = project_features([robot_xy], [theta], [ball_xy], P.field, P.camera, P.states)
    vis = VisionMapper(1, P).features([robot_xy], [theta], [ball_xy])
    return {k: float(geo[k][0]) for k in FEATURE_KEYS}, {k: float(vis[k][0]) for k in FEATURE_KEYS + OUTLINE_KEYS}


def states_both(robot_xy, theta, ball_xy):
    g = GeometricMapper(1, P.field, P.camera, P.states).map_poses([robot_xy], [theta], [ball_xy])
    v = VisionMapper(1, P).map_poses([robot_xy], [theta], [ball_xy])
    return int(g[0]), int(v[0])


def ball_at(u_px, depth):
    """Ball position that a robot at the origin facing north sees at image column u (px from the centre)."""
    return (u_px * depth / P.camera.focal_px, depth)


# ------------------------------------------------------------------ the image
def test_image_is_a_camera_view():
    img = render_camera((0.0, 0.0), NORTH, (0.1, 0.8), P)
    assert img.shape == (P.camera.height_px, P.camera.width, 3) and img.dtype == np.uint8
    h = P.camera.height_px // 2
    assert (img[0, 0] == WALL).all()                      # wall/sky above the horizon
    floor = img[h:, 0].astype(int)
    assert (floor[:, 1] > floor[:, 0]).all() and (floor[:, 1] > floor[:, 2]).all()  # green floor below
    assert (img == GOAL_BLUE).all(axis=2).any() and (img == BALL_RED).all(axis=2).any()
    empty = render_camera((0.0, 0.0), -NORTH, (0.0, 0.5), P)  # facing away from goal and ball
    assert (empty[:h] == WALL).all() and not (empty == GOAL_BLUE).all(axis=2).any()
    assert np.array_equal(img, render_camera((0.0, 0.0), NORTH, (0.1, 0.8), P))


def test_camera_projection_is_the_geometric_one():
    cam = Camera(P)
    rng = np.random.default_rng(0)
    from core.sim.starts import sample_focused

    r, t, b = sample_focused(rng, 400, P)
    f = project_features(r, t, b, P.field, P.camera, P.states)
    half_w = P.camera.width / 2
    for i in range(len(r)):
        ball, goal = cam.project(r[i], t[i], b[i])
        if f["ball_seen"][i]:
            assert ball[0] / half_w == pytest.approx(f["ball_x"][i]) and 2 * ball[2] == pytest.approx(f["ball_d"][i])
        if f["goal_seen"][i]:
            assert (goal[0] + goal[1]) / (2 * half_w) == pytest.approx(f["goal_x"][i])


def test_near_plane_and_behind_camera():
    cam = Camera(P)
    ball, goal = cam.project((0.0, 0.0), -NORTH, (0.0, 0.5))  # both behind the camera
    assert ball is None and goal is None
    ball, _ = cam.project((0.0, 0.0), NORTH, (0.0, P.camera.near + P.field.ball_radius / 2))
    assert ball is None
    img = render_camera((0.0, 0.0), -NORTH, (0.0, 0.5), P)
    assert not (img == BALL_RED).all(axis=2).any()


# ------------------------------------------------------- agreement with geometry
@pytest.mark.parametrize("sampler", ["anywhere", "focused"])
def test_vision_state_equals_geometric_state(sampler):
    rates = agreement(3000, seed=11, sampler=sampler)
    assert rates["agreement"] >= 0.97, rates
    if sampler == "focused":
        assert rates["ball_seen"] > 0.3 and rates["goal_seen"] > 0.3


@pytest.mark.parametrize("sampler", ["anywhere", "focused"])
def test_every_disagreement_sits_at_a_class_boundary(sampler):
    """A turn of at most half a degree, or a move of the robot or the ball by at most
    3 cm, flips the geometric state too (half a degree is one pixel; 3 cm of depth is
    0.2 px of ball diameter at the Far/Middle limit, 1.2 m: the 80x60 camera cannot
    tell such poses apart)."""
    r = boundary_check(3000, seed=5, sampler=sampler)
    assert r["disagreements"] > 0  # something to check
    assert r["at_boundary"] == r["disagreements"], r
    assert r["to_vision_state"] >= 0.9 * r["disagreements"], r  # and mostly into the vision's state


# ------------------------------------------------------------------ occlusion
def test_ball_in_front_of_the_goal_hides_its_corner():
    # goal 2 m ahead (posts at u = -27.7 and +27.7 px); the ball, 1.2 m ahead, covers the
    # panel's lower left corner, its bottom edge and its left side below the horizon
    robot, ball = (0.0, -0.5), (ball_at(-26.0, 1.2)[0], 0.7)
    img = render_camera(robot, NORTH, ball, P)
    red = (img == BALL_RED).all(axis=2)
    blue_cols = np.flatnonzero((img == GOAL_BLUE).all(axis=2).any(axis=0))
    assert red[:, blue_cols.min()].any()  # the ball is over the goal's leftmost column
    geo, vis = features_both(robot, NORTH, ball)
    assert vis["goal_seen"] and vis["ball_seen"]
    assert vis["goal_x"] == pytest.approx(geo["goal_x"], abs=0.5 / 40)
    assert vis["goal_h"] == pytest.approx(geo["goal_h"], abs=0.2)
    assert vis["goal_o"] == pytest.approx(geo["goal_o"], abs=0.02)
    assert vis["ball_d"] == pytest.approx(geo["ball_d"], abs=0.4)
    g, v = states_both(robot, NORTH, ball)
    assert g == v


def test_near_goal_cut_by_the_frame_and_hidden_by_the_ball():
    # 0.5 m from the goal: the panel's top is above the frame; a near ball, cut by the
    # bottom of the frame, hides the bottom edge in the left half
    robot = (0.1, 1.0)
    ball = (0.1 - 0.05, 1.3)
    theta = NORTH + 0.1
    geo, vis = features_both(robot, theta, ball)
    assert vis["goal_tL"] == 30 and vis["goal_tR"] == 30
    assert vis["goal_h"] == pytest.approx(geo["goal_h"], abs=1.0)
    assert vis["goal_o"] == pytest.approx(geo["goal_o"], abs=0.03)
    g, v = states_both(robot, theta, ball)
    assert g == v


def test_ball_behind_the_goal_plane_is_hidden_by_the_panel():
    img = render_camera((0.0, 0.0), NORTH, (0.0, P.field.half + 0.05), P)
    assert not (img == BALL_RED).all(axis=2).any()


# ---------------------------------------------------------------- partial views
@pytest.mark.parametrize("u_px,depth", [(-36.0, 0.8), (-43.0, 0.8), (37.0, 1.3), (44.0, 0.6)])
def test_ball_cut_by_the_side_of_the_image(u_px, depth):
    ball = ball_at(u_px, depth)
    geo, vis = features_both((0.0, 0.0), NORTH, ball)
    assert geo["ball_seen"] and vis["ball_seen"]
    assert vis["ball_d"] == pytest.approx(geo["ball_d"], abs=0.5)
    assert np.sign(vis["ball_x"]) == np.sign(u_px) and abs(vis["ball_x"]) > 1 / 3
    assert vis["ball_x"] == pytest.approx(geo["ball_x"], abs=1.0 / 40)


def test_ball_cut_by_the_bottom_of_the_image():
    ball = ball_at(5.0, 0.33)  # diameter 34 px, bottom below the frame
    img = render_camera((0.0, 0.0), NORTH, ball, P)
    assert (img[-1] == BALL_RED).all(axis=1).any()
    geo, vis = features_both((0.0, 0.0), NORTH, ball)
    assert vis["ball_d"] == pytest.approx(geo["ball_d"], abs=1.0)
    assert vis["ball_x"] == pytest.approx(geo["ball_x"], abs=0.3 / 40)


@pytest.mark.parametrize("robot,theta", [((0.9, -0.5), NORTH), ((-0.8, 0.4), NORTH - 0.35), ((0.3, 0.3), NORTH + 0.3),
                                         ((0.6, 0.6), NORTH + 0.25)])
def test_goal_partly_out_of_frame(robot, theta):
    geo, vis = features_both(robot, theta, (0.0, -1.4))  # ball behind the robot
    assert geo["goal_seen"] and vis["goal_seen"]
    assert min(abs(vis["goal_uL"]), abs(vis["goal_uR"])) < 40 <= max(abs(vis["goal_uL"]), abs(vis["goal_uR"]))
    assert vis["goal_x"] == pytest.approx(geo["goal_x"], abs=0.5 / 40)
    assert vis["goal_h"] == pytest.approx(geo["goal_h"], abs=0.2)
    assert vis["goal_o"] == pytest.approx(geo["goal_o"], abs=0.02)


# ----------------------------------------------------------- lost-side memory
@pytest.mark.parametrize("side", [-1, 1])
def test_ball_and_goal_lost_into_the_side_they_were_last_seen_on(side):
    world = World(1, P.field)
    vis = VisionMapper(1, P)
    geo = GeometricMapper(1, P.field, P.camera, P.states)
    # seed the memory with the other side: the lost state must come from the sighting
    world.place(0, (0.0, 0.0), NORTH, ball_at(-side * 20.0, 1.0))
    vis.reset(world, [0]); geo.reset(world, [0])
    assert vis.map(world)[0] == geo.map(world)[0]
    # the ball seen on `side`, the goal too (turn towards it), then turn the other way
    world.place(0, (0.0, 0.0), NORTH + side * 0.25, (0.0, 1.0))  # turning left moves the view right
    seen = int(vis.map(world)[0]); geo.map(world)
    b, g = S.decode(seen)
    assert b < 9 and g < 27 and (b // 3 == (S.RIGHT if side > 0 else S.LEFT))
    world.place(0, (0.0, 0.0), NORTH + side * 1.2, (0.0, 1.0))
    lost = int(vis.map(world)[0])
    assert lost == int(geo.map(world)[0])
    b, g = S.decode(lost)
    assert b == (S.BALL_LOST_RIGHT if side > 0 else S.BALL_LOST_LEFT)
    assert g == (S.GOAL_LOST_RIGHT if side > 0 else S.GOAL_LOST_LEFT)


# ------------------------------------------------------------ mapper interface
def test_mapper_interface_images_and_subsets():
    world = World(3, P.field)
    world.place(0, (0.0, 0.0), NORTH, (0.1, 0.8))
    world.place(1, (0.5, 0.0), -NORTH, (0.0, 0.5))
    world.place(2, (-0.5, 0.5), NORTH - 0.3, (0.0, 1.0))
    m = make_mapper("vision", 3, P)
    assert isinstance(m, VisionMapper) and m.name == "vision"
    m.reset(world, np.arange(3))
    s = m.map(world)
    g = GeometricMapper(3, P.field, P.camera, P.states)
    g.reset(world, np.arange(3))
    assert np.array_equal(s, g.map(world))
    assert np.array_equal(m.image(0), render_camera(world.robot_xy[0], world.robot_theta[0], world.ball_xy[0], P))
    before = m.image(0).copy()
    world.place(1, (0.5, 0.0), NORTH, (0.5, 0.8))
    s1 = m.map(world, [1])
    assert s1.shape == (1,) and np.array_equal(m.image(0), before)
    assert set(FEATURE_KEYS) <= set(m.last_features)


@pytest.mark.parametrize("sampler", ["anywhere", "focused"])
def test_batch_measurement_equals_measuring_image_by_image(sampler):
    """features() measures BATCH_FIELDS images at once on the renderer's colours;
    measure() is the HSV pipeline on one image. They must agree value for value,
    including the cut ball (circle fit) and the near goal (bottom edge) that the
    batch hands to the per-image helpers."""
    from core.sim.starts import sample_anywhere, sample_focused

    draw = {"anywhere": sample_anywhere, "focused": sample_focused}[sampler]
    robot, theta, ball = draw(np.random.default_rng(3), 3000, P)
    m = VisionMapper(1, P)
    batch = m.features(robot, theta, ball)
    cam = m.camera
    rows = [m.measure(cam.render(robot[i], theta[i], ball[i])) for i in range(len(robot))]
    for j, k in enumerate(FEATURE_KEYS + OUTLINE_KEYS):
        one = np.array([r[j] for r in rows], dtype=bool if k.endswith("_seen") else float)
        assert batch[k].dtype == one.dtype and np.array_equal(batch[k], one), k
    assert (batch["ball_seen"] & (batch["ball_v"] + batch["ball_d"] / 2 > P.camera.height_px / 2)).sum() > 10
    assert (batch["goal_seen"] & (batch["goal_tL"] >= P.camera.height_px / 2 - 0.5)).sum() > 10 or sampler == "anywhere"


def test_batched_mapper_keeps_every_image_and_maps_subsets():
    from core.sim.starts import sample_focused

    n = 70  # one full batch and a short one
    robot, theta, ball = sample_focused(np.random.default_rng(4), n, P)
    world = SimpleNamespace(n=n, robot_xy=robot, robot_theta=theta, ball_xy=ball)
    m, g = VisionMapper(n, P), GeometricMapper(n, P.field, P.camera, P.states)
    m.reset(world, np.arange(n))
    g.reset(world, np.arange(n))
    one_by_one = VisionMapper(1, P)
    expect = np.array([one_by_one.map_poses(robot[i:i + 1], theta[i:i + 1], ball[i:i + 1])[0] for i in range(n)])
    assert np.array_equal(m.map(world), expect)
    for i in (0, 37, 64, 69):
        assert np.array_equal(m.image(i), render_camera(robot[i], theta[i], ball[i], P))
    table = m.measure_rendered(m.last_images)  # more than one batch in one call
    assert table.shape == (len(FEATURE_KEYS) + len(OUTLINE_KEYS), n)
    assert np.array_equal(table, np.array([m.measure(im) for im in m.last_images], dtype=float).T)
    before = m.last_images.copy()
    idx = np.array([68, 3, 40, 41, 42, 10])
    world.ball_xy = ball[::-1].copy()
    m.map(world, idx)
    others = np.setdiff1d(np.arange(n), idx)
    assert np.array_equal(m.last_images[others], before[others])
    for i in idx:
        assert np.array_equal(m.image(i), render_camera(robot[i], theta[i], world.ball_xy[i], P))


def test_annotate_draws_on_an_enlarged_copy():
    m = VisionMapper(1, P)
    world = World(1, P.field)
    world.place(0, (0.0, 0.0), NORTH, (0.1, 0.8))
    m.reset(world, [0])
    s = m.map(world)
    img = m.image(0)
    out = annotate(img, m.last_features, S.label(s[0]))
    assert out.shape[1] == 4 * img.shape[1] and out.shape[0] > 4 * img.shape[0]
    assert not np.array_equal(out[: 4 * img.shape[0]], np.repeat(np.repeat(img, 4, 0), 4, 1))
    plain = annotate(img, None, None)
    assert np.array_equal(plain[: 4 * img.shape[0]], np.repeat(np.repeat(img, 4, 0), 4, 1))


def test_env_with_the_vision_mapper():
    env = gym.make("LemSoccer-v0", mapper="vision")
    obs, info = env.reset(seed=3)
    same = [obs == info["true_state"]]
    for _ in range(15):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        same.append(obs == info["true_state"])
        if term or trunc:
            obs, info = env.reset()
    assert np.mean(same) > 0.8
