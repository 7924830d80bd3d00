"""Table 1 of paper 6.2: per 33 ms time step, the state step, the mapped ball and goal
sub-states (errors against the true state marked ``*``), and the motor commands."""
from __future__ import annotations

import os

import numpy as np

from core.experiments import controllers
from core.files.qtable import load_qtable
from core.learning.runner import ActionRunner
from core.params import Params
from core.perception.camera import render_camera
from core.perception.factory import make_mapper
from core.perception.mapper import GeometricMapper
from core.sim.starts import sample_anywhere, sample_focused
from core.sim.world import OUTCOME_NAMES, World
from core.spaces import states as S
from core.spaces.actions import ACTION_LABELS, N_ACTIONS

_COMP_LABELS = {
    "ball_pos": S.POSITIONS, "ball_size": S.SIZES,
    "goal_pos": S.POSITIONS, "goal_size": S.SIZES, "goal_orient": S.ORIENTATIONS,
}


# Table 1 / paper 6.2: a mapped state is fully correct (all five sub-states right), completely
# wrong (ball and goal sub-states both wrong: the transmitter's garbage), or partly correct.
MAPPING_CLASSES = ("correct", "partial", "wrong")


def wrong_substates(state, true_state) -> dict[str, np.ndarray]:
    """For each of the five sub-states of Table 1, whether the mapped state gets it wrong
    (arrays of states alike). A lost object's position is its lost side (``DL``/``DR``,
    paper 4.1a): the wrong side is a wrong position; its size (and orientation) is ``D``."""
    got, want = S.substate_components(state), S.substate_components(true_state)
    got_sub, want_sub = S.decode(state), S.decode(true_state)
    wrong = {k: np.asarray(got[k] != want[k]) for k in _COMP_LABELS}
    for obj, g, w in zip(("ball", "goal"), got_sub, want_sub):
        wrong[f"{obj}_pos"] = wrong[f"{obj}_pos"] | ((got[f"{obj}_pos"] < 0) & (g != w))
    return wrong


def mapping_class(state, true_state) -> np.ndarray:
    """Index into ``MAPPING_CLASSES`` of each mapped state against its true state: 0 fully
    correct, 1 partly correct, 2 completely wrong (ball and goal sub-states both wrong)."""
    w = wrong_substates(state, true_state)
    ball = w["ball_pos"] | w["ball_size"]
    goal = w["goal_pos"] | w["goal_size"] | w["goal_orient"]
    return np.where(ball & goal, 2, np.where(ball | goal, 1, 0))


def count_mappings(states, true_states, step_start=None) -> dict[str, np.ndarray]:
    """How many mapped states are fully correct, partly correct, completely wrong
    (``MAPPING_CLASSES`` order): ``per_frame`` over every element (one a 33 ms time step)
    and, given ``step_start`` (True where a state step, an action, begins), ``per_state_step``
    over the frames a state step begins in (the state its action was chosen on), and
    ``errors``, the number of wrong sub-states summed over the frames (Table 1's last column)."""
    states = np.asarray(states, dtype=np.int64).ravel()
    true_states = np.asarray(true_states, dtype=np.int64).ravel()
    cls = mapping_class(states, true_states)
    out = {"per_frame": np.bincount(cls, minlength=3),
           "errors": int(sum(v.astype(int) for v in wrong_substates(states, true_states).values()).sum())}
    if step_start is not None:
        out["per_state_step"] = np.bincount(cls[np.asarray(step_start, dtype=bool).ravel()], minlength=3)
    return out


def marked_labels(state: int, true_state: int) -> tuple[str, str, int]:
    """Ball and goal labels in Table 1 style with '*' on each sub-state that differs
    from the true state (``wrong_substates``), and the number of such sub-states. A lost
    object shows the side it was lost into (``DL``/``DR``, paper 4.1a)."""
    got = S.substate_components(state)
    wrong = wrong_substates(state, true_state)
    got_sub = dict(zip(("ball", "goal"), (int(x) for x in S.decode(state))))
    lost_left = {"ball": S.BALL_LOST_LEFT, "goal": S.GOAL_LOST_LEFT}
    parts, errors = {}, 0
    for k, names in _COMP_LABELS.items():
        obj = k.split("_")[0]
        g = int(got[k])
        if g >= 0:
            text = names[g]
        elif k.endswith("_pos"):
            text = "DL" if got_sub[obj] == lost_left[obj] else "DR"
        else:
            text = "D"
        if bool(wrong[k]):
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

        q = load_qtable(policy)
        return lambda s, rng: int(np.argmax(q[s]))

    return controllers.make_controller(policy, params)


def trace_attempt(seed: int = 0, policy: str = "random", mapper: str = "geometric", noise: str = "none",
                  delay_frames: int = 0, max_actions: int = 60, save_frames: str | None = None,
                  params: Params | None = None) -> list[dict]:
    params = params or Params()
    rng = np.random.default_rng(seed)
    world = World(1, params.field)
    m = make_mapper(mapper, 1, params, noise, delay_frames, np.random.default_rng(seed + 1))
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


    img = render_camera(world.robot_xy[0], world.robot_theta[0], world.ball_xy[0], params)
    cv2.imwrite(os.path.join(folder, f"frame_{time_step:04d}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))


def mapping_rates(noise="paper", mapper: str = "geometric", n_fields: int = 64, n_primitives: int = 300,
                  seed: int = 0, delay_frames: int | None = None, params=None) -> dict[str, float]:
    """How often a noisy mapper gets the state right along random-policy rollouts.

    ``n_fields`` fields start from ``core.sim.starts.sample_focused`` poses and take uniformly
    random actions through ``core.learning.runner.ActionRunner`` for ``n_primitives`` frames;
    an attempt that ends restarts. Every frame the mapped state is compared with a
    ``GeometricMapper`` on the same world (``count_mappings``). Returns the shares of frames
    mapped ``correct`` (all five sub-states right) and ``completely_wrong`` (ball and goal
    sub-states both wrong), the mean number of wrong sub-states (Table 1's error
    count), the same two shares over the frames whose true state sees both ball and
    goal (``*_both_seen``), and the share of those frames: only a few percent, where in
    the paper's shot both are in view in 29 of 30 frames. Table 1's own distribution,
    successful shots of a learned policy, is ``core.experiments.shots.table1``."""
    params = params or Params()
    rng = np.random.default_rng(seed)
    world = World(n_fields, params.field)
    m = make_mapper(mapper, n_fields, params, noise=noise, delay_frames=delay_frames,
                    rng=np.random.default_rng(seed + 1))
    truth = GeometricMapper(n_fields, params.field, params.camera, params.states)
    runner = ActionRunner(world, m, params)

    def start(idx):
        r, t, b = sample_focused(rng, len(idx), params)
        runner.place(idx, r, t, b)
        truth.reset(world, idx)
        truth.map(world, idx)

    start(np.arange(n_fields))
    total = np.zeros(3, dtype=np.int64)
    total_both = np.zeros(3, dtype=np.int64)
    errors = 0
    for _ in range(n_primitives):
        idle = np.flatnonzero(runner.action < 0)
        if len(idle):
            runner.begin(idle, rng.integers(0, N_ACTIONS, len(idle)))
        end = runner.step()
        true_state = truth.map(world)
        got = runner.state
        seen = S.ball_visible(true_state) & S.goal_visible(true_state)
        c = count_mappings(got, true_state)
        total += c["per_frame"]
        errors += c["errors"]
        total_both += count_mappings(got[seen], true_state[seen])["per_frame"]
        over = end.idx[end.attempt_over]
        if len(over):
            start(over)
    frames, both = int(total.sum()), int(total_both.sum())
    return {
        "frames": frames, "correct": float(total[0] / frames), "completely_wrong": float(total[2] / frames),
        "errors_per_frame": errors / frames, "both_seen": both / frames,
        "correct_both_seen": float(total_both[0] / max(both, 1)),
        "completely_wrong_both_seen": float(total_both[2] / max(both, 1)),
    }
