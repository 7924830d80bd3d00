"""How well the camera-image mapper agrees with the exact projection (issue: vision).

``agreement``: over random poses, the share whose vision state equals the geometric
state with noise off, overall and per sub-state. ``boundary_check``: whether each pose
where they disagree sits at a class boundary (a small turn or move of the pose flips
the geometric state too). ``benchmarks/vision_agreement.py`` prints both.
"""
from __future__ import annotations

import math

import numpy as np

from core.params import Params
from core.perception.mapper import GeometricMapper
from core.perception.vision import VisionMapper
from core.sim.starts import sample_anywhere, sample_focused
from core.spaces import states as S


def agreement(n_poses: int = 20000, seed: int = 0, sampler: str = "anywhere", params: Params | None = None,
              return_poses: bool = False):
    """Share of poses whose vision state equals the geometric state (noise off).

    ``sampler``: "anywhere" (``core.sim.starts.sample_anywhere``) or "focused"
    (``core.sim.starts.sample_focused``, half the poses facing the goal and half with
    the ball in view). Returns a dict of rates (overall, per sub-state, and the
    shares of poses that see the ball / the goal); with ``return_poses`` also the
    poses and both state arrays."""

    params = params or Params()
    rng = np.random.default_rng(seed)
    draw = {"anywhere": sample_anywhere, "focused": sample_focused}[sampler]
    robot, theta, ball = draw(rng, n_poses, params)
    geo = GeometricMapper(1, params.field, params.camera, params.states).map_poses(robot, theta, ball)
    vis = VisionMapper(1, params).map_poses(robot, theta, ball)
    cg, cv = S.substate_components(geo), S.substate_components(vis)
    rates = {"n": int(n_poses), "sampler": sampler, "agreement": float(np.mean(geo == vis)),
             "ball_seen": float(np.mean(S.ball_visible(geo))), "goal_seen": float(np.mean(S.goal_visible(geo)))}
    for k in cg:
        rates[k] = float(np.mean(cg[k] == cv[k]))
    if return_poses:
        return rates, (robot, theta, ball), geo, vis
    return rates


BOUNDARY_ROTATIONS_DEG = (0.05, 0.1, 0.2, 0.5)
BOUNDARY_MOVES_M = (0.002, 0.005, 0.01, 0.02, 0.03)


def boundary_check(n_poses: int = 20000, seed: int = 0, sampler: str = "anywhere", params: Params | None = None):
    """Whether every pose where vision and geometry disagree lies at a class boundary:
    a small move of the pose (the robot turned by up to ``BOUNDARY_ROTATIONS_DEG``, or
    the robot or the ball moved by up to ``BOUNDARY_MOVES_M`` along x or y) changes the
    geometric state too. Returns ``{"disagreements", "at_boundary", "turns", "moves",
    "to_vision_state"}``: how many disagree, how many of those some move flips, how many
    a turn alone flips, a move alone, and how many some move makes equal to the vision state."""
    params = params or Params()
    _, (robot, theta, ball), geo_states, vis_states = agreement(n_poses, seed, sampler, params, return_poses=True)
    geo = GeometricMapper(1, params.field, params.camera, params.states)
    out = {"disagreements": 0, "at_boundary": 0, "turns": 0, "moves": 0, "to_vision_state": 0}
    for i in np.flatnonzero(geo_states != vis_states):
        rr, tt, bb, kind = [], [], [], []
        for d in BOUNDARY_ROTATIONS_DEG:
            for s in (-1.0, 1.0):
                rr.append(robot[i]); tt.append(theta[i] + s * math.radians(d)); bb.append(ball[i]); kind.append(0)
        for d in BOUNDARY_MOVES_M:
            for step in ((d, 0.0), (-d, 0.0), (0.0, d), (0.0, -d)):
                rr.append(robot[i] + step); tt.append(theta[i]); bb.append(ball[i]); kind.append(1)
                rr.append(robot[i]); tt.append(theta[i]); bb.append(ball[i] + step); kind.append(1)
        moved = geo.map_poses(np.array(rr), np.array(tt), np.array(bb))
        flips = moved != geo_states[i]
        kind = np.array(kind)
        out["disagreements"] += 1
        out["at_boundary"] += int(flips.any())
        out["turns"] += int(flips[kind == 0].any())
        out["moves"] += int(flips[kind == 1].any())
        out["to_vision_state"] += int((moved == vis_states[i]).any())
    return out
