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
from .fieldsim import FieldSim
from .lem import CURRICULA, Curriculum
from .mapper import MAPPERS
from .params import LearningParams, Params
from .qlearning import new_qtable, q_update
from .world import GOAL


@dataclass
class TrainConfig:
    curriculum: str = "lem-goal-size"
    "lem-goal-size (paper Fig 8), lem-ball-position (Fig 9) or none (starts anywhere)."
    steps: int = 12_000_000
    "Budget in primitive steps of 33 ms, summed over fields (the paper's time axis in Fig 8)."
    seed: int = 0
    "Seed of the one random generator (starts and random actions)."
    fields: int = 2048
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
    workers: int = 1
    "Processes that simulate fields (1: all in this process; 2 uses both cores of this machine)."
    chunk: int = 16
    "With workers > 1: primitives each worker simulates between two exchanges with the learner."
    metrics_cap: int = 20000
    "At most this many metric records are kept in memory (older ones are thinned)."
    checkpoint_every: int = 0
    "Checkpoint every this many primitive steps (0: never); part of the run, as each one rebuilds the world."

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
        if not 1 <= self.workers <= 64 or self.workers > self.fields:
            raise ValueError("workers must be in 1..64 and at most fields")
        if self.chunk < 1:
            raise ValueError("chunk must be at least 1")
        if self.checkpoint_every < 0:
            raise ValueError("checkpoint_every must be non-negative (0: no checkpoints)")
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
        self._pool_of_workers = None
        # with several workers the fields live in the worker processes (core/parallel.py)
        self.sim = None if c.workers > 1 else FieldSim(c.fields, self.rng, self.params, c.mapper, c.noise,
                                                       c.delay_frames, noise_rng=np.random.default_rng(c.seed + 7919))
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
        self._run_t0 = None  # perf_counter at the start of the run() in progress
        self._next_checkpoint = 0 if c.checkpoint_every else None
        self._pending_worker_states = None  # with workers > 1: loaded, sent when the workers start
        self.last_end = None
        if self.sim is not None:
            self.sim.start_attempts(np.arange(c.fields), self.curriculum.stage, self.curriculum.start_mask, self.q,
                                c.explore_epsilon)

    # the parts of the simulation the dashboard reads
    @property
    def world(self):
        return None if self.sim is None else self.sim.world

    @property
    def runner(self):
        return None if self.sim is None else self.sim.runner

    @property
    def mapper(self):
        return None if self.sim is None else self.sim.mapper

    # ------------------------------------------------------------ the loop
    def step(self):
        """One primitive on every field; learn from every action that ended."""
        c = self.config
        if self.sim is None:
            raise RuntimeError("step() needs workers=1; run() trains with several workers")
        end, codes = self.sim.step(self.curriculum.stage, self.curriculum.start_mask, self.q, c.explore_epsilon)
        self.primitives += c.fields
        self.learn(end.state, end.action, end.outcome, end.next_state, codes)
        self.last_end = end
        return end

    def learn(self, s, a, outcome, s_next, codes) -> None:
        """Eqn 3 on the actions that ended in one step, then the LEM check every dt."""
        c = self.config
        if len(codes):
            self._record_attempts(codes)
        if not len(s):
            return
        r = np.where(outcome == GOAL, self.params.learning.reward_goal, 0.0)
        q_update(self.q, s, a, r, s_next, outcome != 0, c.alpha, c.gamma)
        self.updates += len(s)
        if self.updates >= self._next_check:
            rec = self.curriculum.check(self.q, self.primitives, self.updates)
            rec["attempts"] = self.attempts
            rec["success_recent"] = self.success_recent()
            self._append_metric(rec)
            self._next_check += c.dt * max(1, (self.updates - self._next_check) // c.dt + 1)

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

    def run(self, steps: int | None = None, progress=None, progress_every: float = 0.5, on_checkpoint=None) -> dict:
        """Train until ``steps`` primitive steps (default: the config's budget) have been taken.
        With ``config.checkpoint_every``, ``on_checkpoint(step, members)`` receives every
        checkpoint (e.g. a ``core.checkpoint_files.CheckpointWriter``)."""
        target = self.config.steps if steps is None else self.primitives + int(steps)
        self._run_t0 = last = time.perf_counter()
        try:
            if self.config.workers > 1:
                from .parallel import run_parallel

                try:
                    run_parallel(self, target, self.config.chunk, progress, progress_every, on_checkpoint)
                    # keep the workers' simulations: state_dict() and the next run() continue from them
                    self._pending_worker_states = self._pool_of_workers.get_states()
                finally:
                    self.close()
            while self.primitives < target:
                self.maybe_checkpoint(on_checkpoint)
                self.step()
                if progress is not None:
                    now = time.perf_counter()
                    if now - last >= progress_every:
                        last = now
                        progress(self)
        finally:
            self.wall_s += time.perf_counter() - self._run_t0
            self._run_t0 = None
        if progress is not None:
            progress(self)
        return self.summary()

    # ------------------------------------------------------------ checkpoints
    def maybe_checkpoint(self, on_checkpoint=None) -> bool:
        """Checkpoint if one is due: at step 0 and then at the first step at or after every
        multiple of ``config.checkpoint_every``. run() calls this before every step (every
        chunk with workers > 1)."""
        if self._next_checkpoint is None or self.primitives < self._next_checkpoint:
            return False
        self.checkpoint(on_checkpoint)
        return True

    def checkpoint(self, on_checkpoint=None) -> None:
        """Take the plain state, hand it to ``on_checkpoint(step, members)``, and rebuild the
        simulation from it, exactly as a resumed run does (core/checkpoint.py: pymunk's cached
        contacts would otherwise make the two differ)."""
        from .checkpoint import pack, unpack

        k = self.config.checkpoint_every
        if k:
            self._next_checkpoint = (self.primitives // k + 1) * k
        members = pack(*self.state_dict())
        if on_checkpoint is not None:
            on_checkpoint(self.primitives, members)
        wall, t0 = self.wall_s, self._run_t0
        self.load_state_dict(*unpack(members))
        self.wall_s, self._run_t0 = wall, t0

    def state_dict(self) -> tuple[dict, dict]:
        """(numpy arrays, JSON-able dict): everything a run continues from (core/checkpoint.py)."""
        from .checkpoint import trainer_state

        return trainer_state(self)

    def load_state_dict(self, arrays: dict, meta: dict) -> None:
        """Continue from a state of ``state_dict()``; checked whole before anything changes."""
        from .checkpoint import load_trainer_state

        load_trainer_state(self, arrays, meta)

    def close(self) -> None:
        """Stop worker processes, if any (run() does this when it returns)."""
        if self._pool_of_workers is not None:
            self._pool_of_workers.close()
            self._pool_of_workers = None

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
