"""The training loop: batched fields -> mapper -> state-change actions -> Eqn 3 -> LEM.

Reads top to bottom: ``TrainConfig`` (every knob, documented), ``Trainer`` (builds
world, mapper, runner, Q-table and curriculum from it), ``Trainer.step`` (one
primitive on every field), ``Trainer.run`` (until the step budget). All randomness
comes from one ``numpy.random.Generator`` seeded by ``config.seed``: same seed, same
Q-table.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, fields

import numpy as np

from . import states as S
from .actions import N_ACTIONS, ActionRunner
from .lem import CURRICULA, Curriculum
from .mapper import MAPPERS, make_mapper
from .params import LearningParams, Params
from .qlearning import new_qtable, q_update
from .starts import sample_anywhere, sample_in_states
from .world import GOAL, OUT, World


@dataclass
class TrainConfig:
    curriculum: str = "lem-goal-size"
    "lem-goal-size (paper Fig 8), lem-ball-position (Fig 9) or none (starts anywhere)."
    steps: int = 12_000_000
    "Budget in primitive steps of 33 ms, summed over fields (the paper's time axis in Fig 8)."
    seed: int = 0
    "Seed of the one random generator (starts and random actions)."
    fields: int = 512
    "Fields simulated side by side in one pymunk Space."
    mapper: str = "geometric"
    "geometric (exact projection) or vision (OpenCV image)."
    noise: str = "none"
    "Sensor noise preset: none or paper (Section 7b)."
    delay_frames: int = 0
    "Sensor delay in frames (paper 7b: 2)."
    alpha: float = LearningParams.alpha
    "Learning rate of Eqn 3."
    gamma: float = LearningParams.gamma
    "Discount factor (paper 4.1c: 0.8)."
    dt: int = LearningParams.dt
    "LEM check interval, in state-change steps (paper 6.1: 3000)."
    stop_after: int | None = None
    "Partial knowledge: stay in S_j after stage j (paper Fig 8 dotted lines); None: all stages."
    explore_epsilon: float = 1.0
    "Behaviour policy: probability of a random action (1.0 = random, as LEM step 4 says)."
    metrics_cap: int = 20000
    "At most this many metric records are kept in memory (older ones are thinned)."

    def validate(self) -> "TrainConfig":
        if self.curriculum not in CURRICULA:
            raise ValueError(f"curriculum must be one of {', '.join(CURRICULA)}")
        if self.mapper not in MAPPERS:
            raise ValueError(f"mapper must be one of {', '.join(MAPPERS)}")
        if self.noise not in ("none", "paper"):
            raise ValueError("noise must be none or paper")
        if not 0.0 < self.alpha <= 1.0:
            raise ValueError("alpha must be in (0, 1]")
        if not 0.0 < self.gamma < 1.0:
            raise ValueError("gamma must be in (0, 1)")
        if self.dt < 1:
            raise ValueError("dt must be at least 1")
        if self.steps < 0:
            raise ValueError("steps must be non-negative")
        if not 1 <= self.fields <= 65536:
            raise ValueError("fields must be in 1..65536")
        if self.delay_frames < 0 or self.delay_frames > 30:
            raise ValueError("delay_frames must be in 0..30")
        if not 0.0 <= self.explore_epsilon <= 1.0:
            raise ValueError("explore_epsilon must be in [0, 1]")
        if self.stop_after is not None and self.curriculum == "none":
            raise ValueError("stop_after needs a LEM curriculum")
        Curriculum(self.curriculum, self.alpha, self.gamma, self.dt, self.stop_after)
        return self

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown settings: {', '.join(sorted(unknown))}")
        return cls(**d).validate()


class Trainer:
    """Q-learning with LEM on ``config.fields`` fields at once."""

    def __init__(self, config: TrainConfig | None = None, params: Params | None = None):
        self.config = (config or TrainConfig()).validate()
        self.params = params or Params()
        c = self.config
        self.rng = np.random.default_rng(c.seed)
        self.world = World(c.fields, self.params.field)
        opts = {}
        if c.noise != "none" or c.delay_frames:
            opts = {"noise": c.noise, "delay_frames": c.delay_frames, "rng": np.random.default_rng(c.seed + 7919)}
        self.mapper = make_mapper(c.mapper, c.fields, self.params, **opts)
        self.start_mapper = make_mapper("geometric", 1, self.params)
        self.runner = ActionRunner(self.world, self.mapper, self.params)
        self.q = new_qtable()
        self.curriculum = Curriculum(c.curriculum, c.alpha, c.gamma, c.dt, c.stop_after)
        self.primitives = 0
        self.updates = 0
        self.attempts = 0
        self.goals = 0
        self.outs = 0
        self.timeouts = 0
        self.recent = np.zeros(1000, dtype=np.int8)  # outcomes of the last attempts (1 goal, 2 out, 3 timeout)
        self.recent_n = 0
        self.metrics: list[dict] = []
        self._next_check = c.dt
        self.wall_s = 0.0
        self.last_end = None
        self._pool, self._pool_stage, self._pool_pos = None, 0, 0
        self._start_attempts(np.arange(c.fields))

    # ------------------------------------------------------------ the loop
    def _draw_starts(self, n: int):
        """n start situations for the current stage, taken from a pool drawn in bulk
        (the pool is thrown away when the stage changes)."""
        stage = self.curriculum.stage
        if self._pool is None or self._pool_stage != stage:
            self._pool, self._pool_stage, self._pool_pos = None, stage, 0
        if self._pool is None or self._pool_pos + n > len(self._pool[0]):
            size = max(n, 2048)
            mask = self.curriculum.start_mask
            if mask is None:
                self._pool = sample_anywhere(self.rng, size, self.params)
            else:
                self._pool = sample_in_states(self.rng, size, mask, self.start_mapper, self.params)[:3]
            self._pool_pos = 0
        i = self._pool_pos
        self._pool_pos += n
        return tuple(a[i:i + n] for a in self._pool)

    def _start_attempts(self, idx: np.ndarray) -> None:
        robot, theta, ball = self._draw_starts(len(idx))
        self.runner.place(idx, robot, theta, ball)
        self._choose(idx)

    def _choose(self, idx: np.ndarray) -> None:
        a = self.rng.integers(N_ACTIONS, size=len(idx))
        eps = self.config.explore_epsilon
        if eps < 1.0:
            greedy = self.rng.random(len(idx)) >= eps
            if greedy.any():
                qs = self.q[self.runner.state[idx[greedy]]]
                a[greedy] = np.argmax(qs, axis=1)
        self.runner.begin(idx, a)

    def step(self):
        """One primitive on every field; learn from every action that ended."""
        c = self.config
        end = self.runner.step()
        self.primitives += c.fields
        if len(end.idx):
            r = np.where(end.outcome == GOAL, self.params.learning.reward_goal, 0.0)
            q_update(self.q, end.state, end.action, r, end.next_state, end.terminated, c.alpha, c.gamma)
            self.updates += len(end.idx)
            over = end.attempt_over
            if over.any():
                code = np.where(end.outcome[over] == GOAL, 1, np.where(end.outcome[over] == OUT, 2, 3))
                self._record_attempts(code)
                self._start_attempts(end.idx[over])
            cont = end.idx[~over]
            if len(cont):
                self._choose(cont)
            if self.updates >= self._next_check:
                rec = self.curriculum.check(self.q, self.primitives, self.updates)
                rec["attempts"] = self.attempts
                rec["success_recent"] = self.success_recent()
                self._append_metric(rec)
                self._next_check += c.dt * max(1, (self.updates - self._next_check) // c.dt + 1)
        self.last_end = end
        return end

    def _record_attempts(self, code: np.ndarray) -> None:
        n = len(code)
        self.attempts += n
        self.goals += int((code == 1).sum())
        self.outs += int((code == 2).sum())
        self.timeouts += int((code == 3).sum())
        pos = (self.recent_n + np.arange(n)) % len(self.recent)
        self.recent[pos] = code
        self.recent_n += n

    def success_recent(self) -> float:
        k = min(self.recent_n, len(self.recent))
        if k == 0:
            return float("nan")
        return float((self.recent[:k] == 1).mean()) if self.recent_n <= len(self.recent) else float(
            (self.recent == 1).mean())

    def _append_metric(self, rec: dict) -> None:
        self.metrics.append(rec)
        if len(self.metrics) > self.config.metrics_cap:
            # keep the shifts, thin the rest to every other record
            self.metrics = [m for i, m in enumerate(self.metrics) if m.get("shifted") or i % 2 == 0]

    def run(self, steps: int | None = None, progress=None, progress_every: float = 0.5) -> dict:
        """Train until ``steps`` primitive steps (default: the config's budget) have been taken."""
        target = self.config.steps if steps is None else self.primitives + int(steps)
        t0 = time.perf_counter()
        last = t0
        while self.primitives < target:
            self.step()
            if progress is not None:
                now = time.perf_counter()
                if now - last >= progress_every:
                    last = now
                    progress(self)
        self.wall_s += time.perf_counter() - t0
        if progress is not None:
            progress(self)
        return self.summary()

    def summary(self) -> dict:
        return {
            "steps": int(self.primitives), "updates": int(self.updates), "attempts": int(self.attempts),
            "goals": int(self.goals), "wall_s": round(self.wall_s, 3),
            "steps_per_s": round(self.primitives / self.wall_s, 1) if self.wall_s > 0 else None,
            "stage": int(self.curriculum.stage), "stages": self.curriculum.m,
            "shifts": [dict(s) for s in self.curriculum.shifts], "converged": bool(self.curriculum.converged),
            "sum_max_q": float(self.q.max(axis=1).sum()),
            "success_recent": self.success_recent(),
        }
