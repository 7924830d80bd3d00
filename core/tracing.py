"""Table 1 of paper 6.2: per 33 ms time step, the state step, the mapped ball and goal
sub-states (errors against the true state marked ``*``), and the motor commands."""
from __future__ import annotations

import os

import numpy as np

from . import states as S
from .actions import ACTION_LABELS, N_ACTIONS, ActionRunner
from .mapper import GeometricMapper, make_mapper
from .params import Params
from .starts import sample_anywhere
from .world import OUTCOME_NAMES, World

_COMP_LABELS = {
    "ball_pos": S.POSITIONS, "ball_size": S.SIZES,
    "goal_pos": S.POSITIONS, "goal_size": S.SIZES, "goal_orient": S.ORIENTATIONS,
}


def marked_labels(state: int, true_state: int) -> tuple[str, str, int]:
    """Ball and goal labels in Table 1 style with '*' on each sub-state that differs
    from the true state, and the number of such sub-states. A lost object shows the
    side it was lost into (``DL``/``DR``, paper 4.1a); the wrong side is a wrong position."""
    got = S.substate_components(state)
    want = S.substate_components(true_state)
    got_sub = dict(zip(("ball", "goal"), (int(x) for x in S.decode(state))))
    want_sub = dict(zip(("ball", "goal"), (int(x) for x in S.decode(true_state))))
    lost_left = {"ball": S.BALL_LOST_LEFT, "goal": S.GOAL_LOST_LEFT}
    parts, errors = {}, 0
    for k, names in _COMP_LABELS.items():
        obj = k.split("_")[0]
        g, w = int(got[k]), int(want[k])
        wrong = g != w
        if g < 0:
            text = "D"
            if k.endswith("_pos"):
                text = "DL" if got_sub[obj] == lost_left[obj] else "DR"
                wrong = wrong or got_sub[obj] != want_sub[obj]
        else:
            text = names[g]
        if wrong:
            text += "*"
            errors += 1
        parts[k] = text
    ball = f"({parts['ball_pos']},{parts['ball_size']})"
    goal = f"({parts['goal_pos']},{parts['goal_size']},{parts['goal_orient']})"
    return ball, goal, errors


def resolve_policy(policy: str, params: Params):
    """A function state -> action, or a controller object with act(runner, state)."""
    if policy == "random":
        return None
    if policy.endswith(".npz"):
        from .qlearning import load_qtable

        q = load_qtable(policy)
        return lambda s, rng: int(np.argmax(q[s]))
    from . import controllers

    return controllers.make_controller(policy, params)


def trace_attempt(seed: int = 0, policy: str = "random", mapper: str = "geometric", noise: str = "none",
                  delay_frames: int = 0, max_actions: int = 60, save_frames: str | None = None,
                  params: Params | None = None) -> list[dict]:
    params = params or Params()
    rng = np.random.default_rng(seed)
    world = World(1, params.field)
    opts = {}
    if noise not in (None, "none") or delay_frames:
        opts = {"noise": noise, "delay_frames": delay_frames, "rng": np.random.default_rng(seed + 1)}
    m = make_mapper(mapper, 1, params, **opts)
    runner = ActionRunner(world, m, params)
    truth = GeometricMapper(1, params.field, params.camera, params.states)
    rxy, th, bxy = sample_anywhere(rng, 1, params)
    runner.place([0], rxy, th, bxy)
    truth.reset(world, [0])
    true_state = int(truth.map(world)[0])
    pol = resolve_policy(policy, params)
    if save_frames:
        os.makedirs(save_frames, exist_ok=True)
    rows: list[dict] = []
    time_step = 0
    outcome = None
    for state_step in range(1, max_actions + 1):
        s = int(runner.state[0])
        if pol is None:
            a = int(rng.integers(N_ACTIONS))
        elif callable(pol):
            a = int(pol(s, rng))
        else:
            a = int(pol.act(runner, 0, s))
        runner.begin([0], [a])
        first = True
        while True:
            time_step += 1
            # the row shows what the robot perceived when it sent this primitive
            ball, goal, errors = marked_labels(int(runner.state[0]), true_state)
            if save_frames:
                _save_frame(save_frames, time_step, world, params)
            rows.append({
                "time_step": time_step, "state_step": state_step if first else None,
                "state": int(runner.state[0]), "true_state": true_state,
                "ball": ball, "goal": goal, "left": ACTION_LABELS[a][0], "right": ACTION_LABELS[a][1],
                "errors": errors, "outcome": None,
            })
            first = False
            end = runner.step()
            true_state = int(truth.map(world)[0])
            if len(end.idx):
                break
        if end.truncated[0]:
            outcome = "timeout"
        elif end.outcome[0]:
            outcome = OUTCOME_NAMES[int(end.outcome[0])]
        if outcome:
            break
        if pol is not None and not callable(pol) and hasattr(pol, "reset_memory"):
            pass
    if rows:
        rows[-1]["outcome"] = outcome
    return rows


def _save_frame(folder, time_step, world, params):
    import cv2

    from .camera import render_camera

    img = render_camera(world.robot_xy[0], world.robot_theta[0], world.ball_xy[0], params)
    cv2.imwrite(os.path.join(folder, f"frame_{time_step:04d}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
