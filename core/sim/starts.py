"""Start situations: where robot and ball are placed at the beginning of an attempt.

* ``sample_anywhere``: the paper's "completely arbitrary" start (5, 6.1): robot pose
  uniform over the field (fully inside it), heading uniform, ball uniform over the
  field, not under the robot.
* ``sample_in_states``: a start whose mapped initial state lies in a given set (the LEM
  sets S_i, paper 5.2): candidates are drawn, mapped with the geometric mapper, and
  accepted or redrawn. Half the candidates put the ball inside the camera's view
  wedge (the LEM sets need the ball seen), half use ``sample_anywhere``; the robot
  heading is uniform within 60 degrees of the goal's bearing for those that look for
  the goal, else uniform. Every accepted start is a legal pose; only the acceptance
  depends on the set.
"""
from __future__ import annotations

import math

import numpy as np

from core.params import Params


def check_placement(robot, ball, params: Params | None = None):
    """A placement someone asked for (the env's ``reset(options=)``, the dashboard's drag on
    the top view): ``robot`` (x, y, theta) and ``ball`` (x, y) as floats, or ValueError
    naming what is impossible (not finite, outside the field, the ball inside the robot)."""
    robot, ball = tuple(float(v) for v in robot), tuple(float(v) for v in ball)
    if not all(math.isfinite(v) for v in robot + ball):
        raise ValueError(f"robot {robot} and ball {ball} must be finite numbers")
    fp = (params or Params()).field
    h = fp.half
    for what, (x, y) in (("robot", robot[:2]), ("ball", ball)):
        if max(abs(x), abs(y)) > h:
            raise ValueError(f"{what} ({x}, {y}) is outside the field: |x|, |y| <= {h}")
    # the ball's disc against the robot's box (length along the heading)
    dx, dy = ball[0] - robot[0], ball[1] - robot[1]
    c, s = math.cos(robot[2]), math.sin(robot[2])
    along, across = dx * c + dy * s, dy * c - dx * s
    hl, hw = fp.robot_length / 2.0, fp.robot_width / 2.0
    ox, oy = along - min(max(along, -hl), hl), across - min(max(across, -hw), hw)
    if ox * ox + oy * oy < fp.ball_radius ** 2:
        raise ValueError(f"ball ({ball[0]}, {ball[1]}) overlaps the robot's box at {robot}")
    return robot, ball


def sample_anywhere(rng: np.random.Generator, n: int, params: Params | None = None):
    p = (params or Params()).field
    h = p.half
    m = p.robot_length / 2.0
    robot = rng.uniform(-h + m, h - m, size=(n, 2))
    theta = rng.uniform(-np.pi, np.pi, size=n)
    ball = rng.uniform(-h + p.ball_radius, h - p.ball_radius, size=(n, 2))
    # keep the ball off the robot: redraw those too close (vectorised, a few rounds)
    for _ in range(20):
        bad = np.linalg.norm(ball - robot, axis=1) < m + p.ball_radius + 0.02
        if not bad.any():
            break
        ball[bad] = rng.uniform(-h + p.ball_radius, h - p.ball_radius, size=(int(bad.sum()), 2))
    return robot, theta, ball


def sample_focused(rng, n, params: Params):
    p, cam = params.field, params.camera
    h = p.half
    robot, theta, ball = sample_anywhere(rng, n, params)
    to_goal = np.arctan2(h - robot[:, 1], -robot[:, 0])
    look = rng.random(n) < 0.5
    theta = np.where(look, to_goal + rng.uniform(-np.pi / 3, np.pi / 3, n), theta)
    in_view = rng.random(n) < 0.5
    half_fov = np.radians(cam.fov_deg) / 2.0
    ang = theta + rng.uniform(-half_fov, half_fov, n)
    dist = rng.uniform(p.robot_length / 2 + p.ball_radius + 0.02, 2.5, n)
    placed = robot + dist[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    inside = np.all(np.abs(placed) < h - p.ball_radius, axis=1)
    use = in_view & inside
    ball = np.where(use[:, None], placed, ball)
    theta = (theta + np.pi) % (2 * np.pi) - np.pi
    return robot, theta, ball


def sample_in_states(rng: np.random.Generator, n: int, state_mask: np.ndarray, mapper,
                     params: Params | None = None, max_rounds: int = 200):
    """n starts whose initial state (geometric mapper, memory from the true sides) is in
    state_mask (bool array over the 319 states). Raises if the set is not reachable."""
    params = params or Params()
    state_mask = np.asarray(state_mask, dtype=bool)
    if not state_mask.any():
        raise ValueError("empty start set")
    got_r, got_t, got_b, got_s = [], [], [], []
    need = n
    batch = max(256, 8 * n)
    for _ in range(max_rounds):
        robot, theta, ball = sample_focused(rng, batch, params)
        s = mapper.map_poses(robot, theta, ball)
        ok = np.flatnonzero(state_mask[s])[:need]
        got_r.append(robot[ok]); got_t.append(theta[ok]); got_b.append(ball[ok]); got_s.append(s[ok])
        need -= len(ok)
        if need == 0:
            return (np.concatenate(got_r), np.concatenate(got_t), np.concatenate(got_b), np.concatenate(got_s))
    raise ValueError("could not draw starts in the requested state set")
