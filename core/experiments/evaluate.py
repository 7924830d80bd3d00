"""The fixed evaluation protocol: every controller on the same seeded start situations.

Start situations (``draw_starts``). ``paper`` (the default): the ``seen`` starts below
whose *approach angle* (``approach_angle``: at the ball, between the robot-to-ball line
and the ball-to-goal line; 0 = robot right behind the ball) is at most
``EvalParams.approach_max_deg`` = 30 degrees, the first n of them in the order drawn.
Why: the paper's Table 2 gives no start set, and on uniform seen starts every
controller, the hand-made ones included, scores about half the paper's figures
(servo 35%, two servos 44%, where the paper has 72.3% and 98.6%): a quarter of those
starts have the ball beside the goal, to be pushed along the goal line. 30 degrees is
where our one-controller servo scores the paper's 72.3% (docs/evaluation.md has the
table for other angles): the start set is calibrated on the paper's own baseline,
never on the learned policy. ``seen``: robot position uniform
over the field (fully inside it), heading uniform, ball uniform over the field and
not under the robot (``core.sim.starts.sample_anywhere``), kept only when the ball and
the goal are both in view (the 243 states of ``core.learning.lem.ALL_SEEN``, geometric
mapper). That is the uniform distribution conditioned on both being seen, drawn by
rejection. Why: the servo needs x_b and x_g to act at all (paper 7a, Fig 15); those
are the situations the paper says the learned robot masters ("as long as the robot
captures the ball and the goal ... it succeeds", 4.1a) and the LEM sets
S_1 + S_2 + S_3 it is trained from (6.1); and the paper's Table 2 gives no start
distribution of its own. ``lem``: the same states, drawn by the training sampler
``core.sim.starts.sample_in_states`` (ball put in the view wedge within 2.5 m, heading
near the goal's bearing, half the time each), i.e. the situations the policy was
trained from; it is easier (fewer far balls, more balls in front). ``anywhere``
drops the condition (the paper's "completely arbitrary" starts, Fig 7a). Candidates are drawn in fixed batches from
``default_rng([seed, 0])``, so the first n starts of a seed do not depend on how many
are asked for: 500 episodes are the first half of 1000.

An attempt (paper note 4) ends on a goal, when the robot or the ball leaves the
field (out), or after ``max_primitives`` primitives of 33 ms (timeout; 1000 = 33 s,
``ActionParams``). All attempts of a batch run side by side as N fields of one
``World``, one primitive per loop turn for all of them.

Counting, the same for every controller. A *state step* (an action) begins with the
attempt and again whenever the previous one ended; it ends when the mapped state
differs from the state it began in, on a goal/out/timeout, or after
``max_primitives_per_action`` primitives: the rule of ``ActionRunner`` (paper 4.2);
``actions="primitive"`` makes every state step one primitive (the cap of 1 primitive,
``core.learning.runner.action_cap``), as a policy learned per primitive acts.
Action controllers choose their action when a state step begins and hold it;
servo controllers recompute wheel commands every primitive, and their state steps
are counted by the same rule. Mean steps are over successful attempts, as actions
(``mean_steps``) and as primitives (``mean_time_steps``). The 95% interval of the
success rate is Wilson's score interval.
"""
from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from core.experiments.controllers import action_of_wheels
from core.learning.lem import ALL_SEEN
from core.learning.runner import action_cap, action_ends
from core.params import Params
from core.perception.factory import make_mapper
from core.perception.mapper import GeometricMapper
from core.sim.robot import robot_model
from core.sim.starts import sample_anywhere, sample_in_states
from core.sim.world import GOAL, NONE, OUT, World
from core.spaces import states as S
from core.spaces.actions import LEFT_COMMAND, RIGHT_COMMAND

START_KINDS = ("paper", "seen", "lem", "anywhere")
TAIL = 6  # state steps kept per attempt for final_loops
TIMEOUT = 3  # outcome code of a truncated attempt, beside world.GOAL (1) and world.OUT (2)
Z95 = 1.959963984540054
_CANDIDATES = 8192  # fixed batch of start candidates: a seed's starts are a fixed sequence


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion."""
    if n <= 0:
        return (0.0, 1.0)
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return (lo, hi)


def approach_angle(robot_xy, ball_xy, params: Params | None = None) -> np.ndarray:
    """Angle at the ball, degrees, between the robot-to-ball line and the ball-to-goal-centre
    line: 0 when the robot stands behind the ball on its line to the goal."""
    fp = (params or Params()).field
    ball_xy = np.asarray(ball_xy, dtype=float)
    to_goal = np.array([0.0, fp.half]) - ball_xy
    from_robot = ball_xy - np.asarray(robot_xy, dtype=float)
    norm = np.linalg.norm(to_goal, axis=1) * np.linalg.norm(from_robot, axis=1)
    c = np.einsum("ij,ij->i", to_goal, from_robot) / np.maximum(norm, 1e-12)
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def draw_starts(n: int, seed: int = 0, kind: str = "paper", params: Params | None = None):
    """n start situations (robot_xy (n,2), theta (n,), ball_xy (n,2)), the same for a given seed."""
    params = params or Params()
    if kind not in START_KINDS:
        raise ValueError(f"starts must be one of {', '.join(START_KINDS)}")
    if kind == "paper":
        if not 0.0 < params.evaluation.approach_max_deg <= 180.0:
            raise ValueError("evaluation.approach_max_deg must be in (0, 180] degrees")
        return _draw_seen(n, seed, params, params.evaluation.approach_max_deg)
    rng = np.random.default_rng([seed, 0])
    if kind == "anywhere":
        return sample_anywhere(rng, n, params)
    if kind == "lem":
        mapper = GeometricMapper(1, params.field, params.camera, params.states)
        return sample_in_states(rng, n, ALL_SEEN, mapper, params)[:3]
    return _draw_seen(n, seed, params, None)


def _draw_seen(n: int, seed: int, params: Params, max_angle: float | None):
    """The first n uniform starts with ball and goal in view (and, with ``max_angle``, an
    approach angle of at most that many degrees), drawn by rejection in fixed batches."""
    rng = np.random.default_rng([seed, 0])
    mapper = GeometricMapper(1, params.field, params.camera, params.states)
    got: list[tuple] = []
    have = 0
    for _ in range(10_000):
        robot, theta, ball = sample_anywhere(rng, _CANDIDATES, params)
        keep = ALL_SEEN[mapper.map_poses(robot, theta, ball)]
        if max_angle is not None:
            keep &= approach_angle(robot, ball, params) <= max_angle
        ok = np.flatnonzero(keep)[: n - have]
        got.append((robot[ok], theta[ok], ball[ok]))
        have += len(ok)
        if have >= n:
            break
    return tuple(np.concatenate([g[i] for g in got]) for i in range(3))


@dataclass
class EvalResult:
    controller: str
    outcome: np.ndarray          # per attempt: GOAL (1), OUT (2), TIMEOUT (3)
    actions: np.ndarray          # state steps per attempt
    primitives: np.ndarray       # 33 ms steps per attempt
    start_state: np.ndarray
    seconds: float = 0.0
    settings: dict = field(default_factory=dict)
    trails: dict = field(default_factory=dict)  # episode -> {"robot": (T,2), "ball": (T,2), "theta": (T,)}
    tail_state: np.ndarray | None = None   # (episodes, TAIL): states the last state steps began in, oldest first
    tail_action: np.ndarray | None = None  # their actions (a servo's: its first primitive, rounded); -1 unused
    self_loops: np.ndarray | None = None   # per attempt: state steps that ended in the state they began in

    def self_loop_share(self) -> float:
        """Share of all state steps (every attempt) that ended in the state they began in (s' == s)."""
        n = int(self.actions.sum())
        return float(self.self_loops.sum()) / n if n and self.self_loops is not None else float("nan")

    @property
    def episodes(self) -> int:
        return len(self.outcome)

    def summary(self) -> dict:
        n = self.episodes
        goal = self.outcome == GOAL
        k = int(goal.sum())
        lo, hi = wilson_interval(k, n)
        return {
            "controller": self.controller, "episodes": n, "goals": k,
            "outs": int((self.outcome == OUT).sum()), "timeouts": int((self.outcome == TIMEOUT).sum()),
            "success_rate": k / n if n else float("nan"), "ci95": [lo, hi],
            "mean_steps": float(self.actions[goal].mean()) if k else float("nan"),
            "mean_time_steps": float(self.primitives[goal].mean()) if k else float("nan"),
            "seconds": round(self.seconds, 3), **self.settings,
        }


def final_loops(result: EvalResult, top: int = 10) -> dict:
    """What the timed-out attempts were doing at the end: the set of (state, action) pairs
    of their last TAIL state steps (a limit cycle shows as few pairs), most common first,
    and how many of them had the ball lost in that stretch. ``loops``: [(pairs, count)]."""


    t = np.flatnonzero(result.outcome == TIMEOUT)
    loops = Counter()
    lost = 0
    for i in t:
        pairs = tuple(sorted({(int(s), int(a)) for s, a in zip(result.tail_state[i], result.tail_action[i]) if s >= 0}))
        loops[pairs] += 1
        lost += any(S.decode(s)[0] >= 9 for s, _ in pairs)
    return {"timeouts": len(t), "ball_lost": lost, "loops": loops.most_common(top)}




def run_batch(controller, robot_xy, theta, ball_xy, params: Params | None = None, mapper: str = "geometric",
              noise: str = "none", delay_frames: int = 0, seed: int = 0, max_primitives: int | None = None,
              record=(), robot: str = "ideal", actions: str = "state-change") -> dict:
    """Run one attempt from each start, all side by side. Returns per-attempt arrays and
    the trails of the attempts listed in ``record`` (indices into this batch)."""

    params = params or Params()
    n = len(theta)
    cap = int(max_primitives or params.actions.max_primitives_per_attempt)
    per_action_cap = action_cap(actions, params)
    model = robot_model(robot, params)
    world = World(n, params.field, model, np.random.default_rng([seed, 3]))
    m = make_mapper(mapper, n, params, noise or "none", delay_frames, np.random.default_rng([seed, 2]), model)
    for i in range(n):
        world.place(i, robot_xy[i], float(theta[i]), ball_xy[i])
    m.reset(world, np.arange(n))
    state = np.asarray(m.map(world), dtype=np.int64)
    start_state = state.copy()
    controller.reset(n, np.random.default_rng([seed, 1]))

    active = np.ones(n, dtype=bool)
    new_step = np.ones(n, dtype=bool)   # a state step begins at this primitive
    step_state = state.copy()           # the state the current state step began in
    step_prims = np.zeros(n, dtype=np.int64)
    actions = np.zeros(n, dtype=np.int64)
    prims = np.zeros(n, dtype=np.int64)
    loops = np.zeros(n, dtype=np.int64)
    outcome = np.zeros(n, dtype=np.int8)
    left = np.zeros(n)
    right = np.zeros(n)
    tail_state = np.full((n, TAIL), -1, dtype=np.int64)  # the last TAIL state steps: state, action
    tail_action = np.full((n, TAIL), -1, dtype=np.int64)
    record = [int(r) for r in record]
    trails = {r: {"robot": [world.robot_xy[r].copy()], "ball": [world.ball_xy[r].copy()],
                  "theta": [float(world.robot_theta[r])]} for r in record}

    for _ in range(cap):
        begin = np.flatnonzero(active & new_step)
        if controller.per_primitive:
            idx = np.flatnonzero(active)
            left[idx], right[idx] = controller.wheels(world, m, idx, state[idx])
        elif len(begin):
            a = np.asarray(controller.choose(begin, state[begin]), dtype=np.int64)
            left[begin], right[begin] = LEFT_COMMAND[a], RIGHT_COMMAND[a]
        step_state[begin] = state[begin]
        step_prims[begin] = 0
        slot = actions[begin] % TAIL
        tail_state[begin, slot] = state[begin]
        tail_action[begin, slot] = action_of_wheels(left[begin], right[begin])
        actions[begin] += 1
        new_step[begin] = False

        all_active = bool(active.all())
        if not all_active:
            left[~active] = 0.0
            right[~active] = 0.0
        out = world.step(left, right, None if all_active else active)
        if all_active:
            state = np.asarray(m.map(world), dtype=np.int64)
        else:  # finished fields are not looked at again (the vision mapper renders only these)
            state = state.copy()
            state[active] = m.map(world, np.flatnonzero(active))
        out = np.where(active, out, NONE)
        step_prims += active
        prims += active
        ended, timed_out = action_ends(state, step_state, out, step_prims, prims, cap, per_action_cap)
        timed_out &= active
        over = active & ((out != NONE) | timed_out)
        new_step |= active & ended
        loops += active & ended & (state == step_state)
        outcome[over] = np.where(timed_out[over], TIMEOUT, out[over])
        active &= ~over
        for r in record:
            if prims[r] > len(trails[r]["theta"]) - 1:
                trails[r]["robot"].append(world.robot_xy[r].copy())
                trails[r]["ball"].append(world.ball_xy[r].copy())
                trails[r]["theta"].append(float(world.robot_theta[r]))
        if not active.any():
            break
    outcome[active] = TIMEOUT  # only if cap == 0
    order = (actions[:, None] + np.arange(TAIL)[None, :]) % TAIL  # oldest first
    return {"outcome": outcome, "actions": actions, "primitives": prims, "start_state": start_state,
            "tail_state": np.take_along_axis(tail_state, order, 1),
            "tail_action": np.take_along_axis(tail_action, order, 1), "self_loops": loops,
            "trails": {r: {k: np.asarray(v) for k, v in t.items()} for r, t in trails.items()}}


def evaluate(controller, episodes: int = 1000, seed: int = 0, starts: str = "paper", mapper: str = "geometric",
             noise: str = "none", delay_frames: int = 0, params: Params | None = None,
             max_primitives: int | None = None, batch: int = 2048, record=(), robot: str = "ideal",
             actions: str = "state-change") -> EvalResult:
    """Evaluate a controller (an object from ``core.experiments.controllers``) on ``episodes`` seeded starts;
    ``actions``: what one state step is (``core.learning.runner.ACTION_MODES``)."""
    params = params or Params()
    if episodes < 1:
        raise ValueError("episodes must be at least 1")
    if delay_frames < 0:
        raise ValueError("delay_frames must be non-negative")
    action_cap(actions, params)  # refuses an unknown mode
    t0 = time.perf_counter()
    robot_xy, theta, ball = draw_starts(episodes, seed, starts, params)
    parts = []
    trails = {}
    for b0 in range(0, episodes, batch):
        sl = slice(b0, min(episodes, b0 + batch))
        rec = [r - b0 for r in record if sl.start <= r < sl.stop]
        part = run_batch(controller, robot_xy[sl], theta[sl], ball[sl], params, mapper, noise, delay_frames,
                         seed + b0, max_primitives, rec, robot, actions)
        parts.append(part)
        trails.update({r + b0: t for r, t in part["trails"].items()})
    cat = {k: np.concatenate([p[k] for p in parts])
           for k in ("outcome", "actions", "primitives", "start_state", "tail_state", "tail_action", "self_loops")}
    settings = {"seed": seed, "starts": starts, "mapper": mapper, "noise": noise, "delay_frames": delay_frames,
                "robot": robot, "actions": actions}
    return EvalResult(controller=getattr(controller, "name", str(controller)), seconds=time.perf_counter() - t0,
                      settings=settings, trails=trails, **cat)
