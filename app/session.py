"""What the background worker drives: the learner (a core ``Trainer``) and, in watch
mode, optionally a fixed policy on its own field (``PolicyPlayer``).

No threads here: ``Session`` is owned by one worker thread (app/worker.py), which is
the only caller of its methods. Settings fall into three kinds:

* ``EXPERIMENT`` (curriculum, seed, mapper, noise: every TrainConfig setting that is not
  a layout or live one): a new experiment, fresh Q-table;
* ``LAYOUT`` (fields, mode): the trainer is rebuilt but keeps what was learned
  (Q-table, LEM stage, counters, learning curve), so a student can train fast and
  then watch the result;
* ``LIVE`` (alpha, gamma, dt): applied to the running trainer at once.

``policy`` only picks who drives in watch mode.
"""
from __future__ import annotations

import dataclasses
import time
from collections import deque

import numpy as np

from core.learning.config import TrainConfig
from core.learning.runner import ActionEnd, action_cap, action_ends
from core.learning.training import Trainer
from core.params import Params
from core.perception.factory import make_mapper
from core.sim.robot import robot_model
from core.sim.starts import check_placement, sample_anywhere
from core.sim.world import GOAL, NONE, OUT, World
from core.spaces.actions import LEFT_COMMAND, RIGHT_COMMAND

from .comparisons import ComparisonRun, build_runs
from .settings import CONFIG_SETTINGS, TrainSettings, train_config

LAYOUT = ("fields", "mode")
LIVE = ("alpha", "gamma", "dt")
EXPERIMENT = tuple(k for k in CONFIG_SETTINGS if k not in LAYOUT + LIVE)
STEP_UNITS = ("primitive", "action", "attempt")
TRAIL_LENGTH = 90  # robot positions of field 0 kept for the fading trail (3 s of play)
START_BATCH = 64  # watch-mode starts drawn at a time (the sequence does not depend on it)
MAX_STARTS = 4096  # chosen: the watch-mode start sequence repeats after this many (all kept in memory)


class NeedsWatchMode(ValueError):
    """Placing robot and ball needs watch mode with a fixed policy (the run state does not fit)."""


def transplant(old: Trainer, new: Trainer) -> None:
    """Carry what ``old`` learned into ``new`` (same experiment, other field count)."""
    new.q[:] = old.q
    new.curriculum.load_state_dict(old.curriculum.state_dict())
    new.curriculum.last = old.curriculum.last
    new.set_counters({**old.counters(), "next_checkpoint": new.next_checkpoint})
    new.wall_s = old.wall_s
    new.recent = old.recent.copy()
    new.metrics = old.metrics
    # the first starts were drawn for stage 1 before the stage was carried over
    cur = new.curriculum
    new.sim.start_attempts(np.arange(new.config.fields), cur.stage, cur.start_mask, new.q,
                           new.config.explore_epsilon)


def load_controller(name: str, params: Params):
    """A baseline controller of core/experiments/controllers.py, or ValueError with the reason."""
    try:
        from core.experiments.controllers import make_controller
    except ImportError as exc:
        raise ValueError(f"policy {name!r} needs core.experiments.controllers, which is not available: {exc}") from None
    return make_controller(name, params)


def nearest_action(left: float, right: float) -> int:
    """The action (F/S/B per wheel) nearest to continuous wheel commands in [-1, 1]."""
    return int(3 * (1 - round(float(left))) + (1 - round(float(right))))


def draw_start_sequence(n: int, seed: int, params: Params):
    """The first n starts of the fixed evaluation protocol (core/experiments/evaluate.py, its default
    'paper' set: ball and goal in view, the robot within 30 degrees of behind the ball),
    the same for every policy; plain uniform starts if that module is missing."""
    try:
        from core.experiments.evaluate import draw_starts
    except ImportError:
        return sample_anywhere(np.random.default_rng([seed, 0]), n, params)
    return draw_starts(n, seed, "paper", params)


class PolicyPlayer:
    """A fixed policy on one field of its own, no learning: one field of the evaluation
    loop of core/experiments/evaluate.py. Action policies (greedy, uploaded, fuzzy) choose when a
    state step begins and hold it until the mapped state changes (paper 4.2); the servo
    controllers recompute wheel commands every primitive. Starts follow the evaluation
    protocol's seeded sequence, so after a reset (or a change of policy) every policy
    meets the same starts, in the same order."""

    def __init__(self, settings: TrainSettings, policy: str, q: np.ndarray, params: Params):
        self.params = params
        self.policy = policy
        self.q = q  # the table shown and, for greedy/uploaded, the one followed
        self.controller = None if policy in ("greedy", "uploaded") else load_controller(policy, params)
        if self.controller is not None:
            self.controller.reset(1, np.random.default_rng([settings.seed, 1]))
        robot = robot_model(settings.robot, params)  # the real robot's effects, as the learner has them
        self.world = World(1, params.field, robot, np.random.default_rng([settings.seed, 3]))
        self.mapper = make_mapper(settings.mapper, 1, params, settings.noise, 0, np.random.default_rng(settings.seed + 7919),
                                  robot)
        self.action_cap = action_cap(settings.actions, params)  # the trainer's action mode, per run
        self.runner = self  # the snapshot reads state/action/attempt_primitives/mapper from the driver's runner
        self.seed = settings.seed
        self.starts = draw_start_sequence(START_BATCH, self.seed, params)
        self.next_start = 0
        self.state = np.zeros(1, dtype=np.int64)
        self.action = np.full(1, -1, dtype=np.int64)
        self.attempt_primitives = np.zeros(1, dtype=np.int64)
        self.primitives = self.updates = self.attempts = self.goals = self.outs = self.timeouts = 0
        self.recent: deque[int] = deque(maxlen=1000)
        self.last_end = None
        self.start = None
        self._new_attempt()

    def _take_start(self):
        i = self.next_start % MAX_STARTS
        if i >= len(self.starts[2]):
            self.starts = draw_start_sequence(min(2 * len(self.starts[2]), MAX_STARTS), self.seed, self.params)
        self.next_start += 1
        return self.starts[0][i].copy(), float(self.starts[1][i]), self.starts[2][i].copy()

    def _new_attempt(self, start=None) -> None:
        self.start = start or self._take_start()
        robot, theta, ball = self.start
        self.world.place(0, robot, theta, ball)
        self.mapper.reset(self.world, np.array([0]))
        self.state[:] = self.mapper.map(self.world)
        self.attempt_primitives[0] = 0
        if self.controller is not None and self.controller.per_primitive:
            self.controller.reset(1, getattr(self.controller, "rng", None))
        self._begin_step()

    def replay(self) -> None:
        """Put robot and ball back where this attempt started."""
        self._new_attempt(self.start)

    def _begin_step(self) -> None:
        s = int(self.state[0])
        if self.controller is None:
            a = int(np.argmax(self.q[s]))
        elif self.controller.per_primitive:
            a = -1  # chosen below, every primitive
        else:
            a = int(self.controller.choose(np.array([0]), np.array([s]))[0])
        self.step_state, self.step_prims, self.chosen = s, 0, a

    def step(self) -> ActionEnd:
        s = int(self.state[0])
        if self.chosen >= 0:
            left, right = LEFT_COMMAND[[self.chosen]], RIGHT_COMMAND[[self.chosen]]
            self.action[0] = self.chosen
        else:
            left, right = self.controller.wheels(self.world, self.mapper, np.array([0]), np.array([s]))
            self.action[0] = nearest_action(left[0], right[0])
        outcome = int(self.world.step(np.asarray(left, float), np.asarray(right, float))[0])
        self.state[:] = self.mapper.map(self.world)
        self.primitives += 1
        self.step_prims += 1
        self.attempt_primitives[0] += 1
        cap = self.params.actions
        ended, timed_out = action_ends(int(self.state[0]), self.step_state, outcome, self.step_prims,
                                       int(self.attempt_primitives[0]), cap.max_primitives_per_attempt,
                                       self.action_cap)
        over = outcome != NONE or timed_out
        k = 1 if ended else 0  # ActionEnd lists the fields whose action ended: field 0 or none
        end = ActionEnd(idx=np.zeros(k, np.int64), state=np.full(k, self.step_state), action=self.action[:k].copy(),
                        next_state=self.state[:k].copy(), outcome=np.full(k, outcome, np.int8),
                        truncated=np.full(k, timed_out), primitives=np.full(k, self.step_prims))
        if not ended:
            pass
        elif over:
            self.attempts += 1
            self.goals += outcome == GOAL
            self.outs += outcome == OUT
            self.timeouts += bool(timed_out)
            self.recent.append(1 if outcome == GOAL else 0)
            self._new_attempt()
        else:
            self._begin_step()
        self.last_end = end
        return end

    def success_recent(self) -> float:
        return float(np.mean(self.recent)) if self.recent else float("nan")


class Session:
    """The learner, the optional watch-mode player, field 0's trail, and the settings."""

    def __init__(self, settings: TrainSettings | None = None, params: Params | None = None,
                 trainer: Trainer | None = None, uploaded_q: np.ndarray | None = None):
        """``trainer``: one to continue (a resumed checkpoint), built for ``train_config(settings)``."""
        self.params = params or Params()
        self.settings = settings or TrainSettings()
        self.uploaded_q = uploaded_q
        self.trainer = trainer if trainer is not None else Trainer(train_config(self.settings), self.params)
        self.player: PolicyPlayer | None = None
        self.tick = 0  # time steps (33 ms frames) of the driver shown; one per step()
        self.trail: deque[tuple[float, float]] = deque(maxlen=TRAIL_LENGTH)
        self._attempt_prims = 0
        self.lesson = None  # the lesson in progress (app/lessons.py Lesson), if any
        self.comparisons: list[ComparisonRun] = []  # its comparison runs, trained alongside in fast mode
        self._build_player()

    # ------------------------------------------------------------ who drives
    @property
    def driver(self):
        return self.player if self.player is not None else self.trainer

    @property
    def driver_name(self) -> str:
        return self.player.policy if self.player is not None else "learner"

    def _build_player(self) -> None:
        s = self.settings
        if s.mode != "watch" or s.policy == "learn":
            self.player = None
        else:
            q = self.uploaded_q if s.policy == "uploaded" else self.trainer.q
            if q is None:
                raise ValueError("policy 'uploaded' needs a Q-table: upload one first (PUT /api/qtable)")
            self.player = PolicyPlayer(s, s.policy, q, self.params)
        self.tick = 0
        self.trail.clear()

    # -------------------------------------------------------------- stepping
    def step(self):
        d = self.driver
        end = d.step()
        if d is self.trainer and self.settings.mode == "fast":
            for c in self.comparisons:  # the same primitive budget as the learner's, step by step
                c.trainer.step()
        self.tick += 1
        prims = int(d.runner.attempt_primitives[0])
        if prims < self._attempt_prims:  # field 0 began a new attempt: a new trail
            self.trail.clear()
        self._attempt_prims = prims
        xy = d.world.robot_xy[0]
        self.trail.append((float(xy[0]), float(xy[1])))
        return end

    def step_unit(self, unit: str, limit: int = 100_000, budget_s: float | None = None) -> tuple[int, bool]:
        """One primitive, or until field 0's action (or attempt) has ended, or until
        ``limit`` time steps or ``budget_s`` seconds have gone by (an attempt on 4096
        fields with the vision mapper takes minutes). Returns (time steps taken, whether
        the unit ended)."""
        if unit not in STEP_UNITS:
            raise ValueError(f"unit must be one of {', '.join(STEP_UNITS)}")
        deadline = None if budget_s is None else time.perf_counter() + budget_s
        for n in range(1, limit + 1):
            end = self.step()
            if unit == "primitive":
                return n, True
            hit = np.flatnonzero(end.idx == 0)
            if len(hit) and (unit == "action" or end.attempt_over[hit[0]]):
                return n, True
            if deadline is not None and time.perf_counter() >= deadline:
                return n, False
        return limit, False

    def replay(self) -> None:
        if self.player is None:
            raise ValueError("replay works in watch mode with a fixed policy (not while learning)")
        self.player.replay()
        self.trail.clear()

    # -------------------------------------------------------------- settings
    def reset(self) -> None:
        """A new experiment from the current settings: fresh Q-table, stage 1 (and fresh
        comparison runs, if a lesson has them)."""
        comparisons = build_runs(self.lesson, self.settings, self.params)
        self.trainer = Trainer(train_config(self.settings), self.params)
        self.comparisons = comparisons
        self._build_player()

    def start_lesson(self, lesson) -> None:
        """Load ``lesson``: its settings over the defaults, a fresh run and its comparison runs.
        Everything is built before anything is replaced (a failure changes nothing)."""
        settings = lesson.train_settings()
        trainer = Trainer(train_config(settings), self.params)
        comparisons = build_runs(lesson, settings, self.params)
        old = (self.settings, self.trainer, self.player, self.lesson, self.comparisons)
        self.settings, self.trainer, self.lesson, self.comparisons = settings, trainer, lesson, comparisons
        try:
            self._build_player()
        except Exception:
            self.settings, self.trainer, self.player, self.lesson, self.comparisons = old
            raise

    def end_lesson(self) -> None:
        """No lesson any more (its comparison runs are dropped); the settings and the run stay."""
        self.comparisons, self.lesson = [], None

    def place(self, robot, ball) -> None:
        """Put field 0's robot at ``robot`` (x, y, theta) and the ball at ``ball`` (x, y) and
        begin an attempt there (watch mode with a fixed policy: else NeedsWatchMode); ValueError
        names an impossible placement."""
        if self.player is None:
            raise NeedsWatchMode("placing works in watch mode with a fixed policy (greedy, uploaded, servo1, servo2, "
                             "fuzzy), not while the learner drives: set mode 'watch' and a policy")
        robot, ball = check_placement(robot, ball, self.params)
        self.player._new_attempt((np.array(robot[:2]), robot[2], np.array(ball)))
        self.trail.clear()

    def apply(self, new: TrainSettings) -> list[str]:
        """Apply validated settings; everything is built before anything is replaced, so a
        failure (ValueError) leaves the session unchanged. Returns the changed names."""
        old = self.settings
        changed = [k for k in TrainSettings.model_fields if getattr(old, k) != getattr(new, k)]
        if not changed:
            return []
        config = train_config(new)
        trainer = self.trainer
        comparisons = self.comparisons
        if any(k in changed for k in EXPERIMENT):
            trainer = Trainer(config, self.params)
            comparisons = build_runs(self.lesson, new, self.params)
        elif any(k in changed for k in LAYOUT) and config.fields != trainer.config.fields:
            trainer = Trainer(config, self.params)
            transplant(self.trainer, trainer)
        if "fields" in changed and comparisons is self.comparisons and comparisons:
            comparisons = build_runs(self.lesson, new, self.params)  # the learner's field count, what they learned
            for old_run, new_run in zip(self.comparisons, comparisons):
                transplant(old_run.trainer, new_run.trainer)
        keep_trainer = trainer is self.trainer
        if keep_trainer and any(k in changed for k in LIVE):
            trainer_config = dataclasses.replace(trainer.config, alpha=new.alpha, gamma=new.gamma, dt=new.dt)
        else:
            trainer_config = None
        player_was, comparisons_were = self.player, self.comparisons
        self.settings, previous_trainer, self.trainer = new, self.trainer, trainer
        self.comparisons = comparisons
        try:
            if not keep_trainer or any(k in changed for k in ("policy", "mode")):
                self._build_player()
        except Exception:
            self.settings, self.trainer, self.player, self.comparisons = old, previous_trainer, player_was, comparisons_were
            raise
        if trainer_config is not None:
            self._apply_live(trainer_config)
        return changed

    def _apply_live(self, config: TrainConfig) -> None:
        t = self.trainer
        dt_changed = config.dt != t.config.dt
        t.config = config
        cur = t.curriculum
        cur.alpha, cur.gamma, cur.dt = config.alpha, config.gamma, config.dt
        if dt_changed:
            t.next_check = t.updates + config.dt

    def load_qtable(self, q: np.ndarray) -> None:
        """An uploaded table becomes the learner's Q-table and the 'uploaded' policy."""
        self.uploaded_q = q.copy()
        self.trainer.q[:] = q
        if self.player is not None and self.player.policy == "uploaded":
            self.player.q = self.uploaded_q

