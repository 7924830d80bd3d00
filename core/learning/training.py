"""The training loop: batched fields -> mapper -> state-change actions -> Eqn 3 -> LEM.

Reads top to bottom: ``TrainConfig`` (every knob, documented), ``Trainer`` (builds
world, mapper, runner, Q-table and curriculum from it), ``Trainer.step`` (one
primitive on every field), ``Trainer.run`` (until the step budget). All randomness
comes from one ``numpy.random.Generator`` seeded by ``config.seed``: same seed, same
Q-table.
"""
from __future__ import annotations

import time

import numpy as np

from core.files.checkpoints import pack, unpack
from core.learning import trainer_state
from core.learning.config import TrainConfig
from core.learning.fieldsim import FieldSim
from core.learning.lem import Curriculum
from core.learning.parallel import WorkerPool, run_parallel
from core.learning.qlearning import new_qtable, q_update
from core.learning.sim_state import set_sim_state, sim_state
from core.params import Params
from core.sim.world import GOAL


class Trainer:
    """Q-learning with LEM on ``config.fields`` fields at once."""

    def __init__(self, config: TrainConfig | None = None, params: Params | None = None):
        self.config = (config or TrainConfig()).validate()
        self.params = params or Params()
        c = self.config
        self.rng = np.random.default_rng(c.seed)
        self._pool: WorkerPool | None = None
        # with several workers the fields live in the worker processes (core/learning/parallel.py)
        self.sim = None if c.workers > 1 else FieldSim(c.fields, self.rng, self.params, c.mapper, c.noise,
                                                       c.delay_frames, np.random.default_rng(c.seed + 7919), c.robot,
                                                       c.actions)
        self.q = new_qtable()
        self.curriculum = Curriculum(c.curriculum, c.alpha, c.gamma, c.dt, c.stop_after)
        # the counters (trainer_state.COUNTERS): primitives, updates, attempts, goals, outs, timeouts,
        # recent_n, next_check (updates at which the next LEM check falls), next_checkpoint
        # (primitives at which the next one falls; None: no checkpoints) and self_loops (updates with s' == s)
        self.set_counters({k: 0 for k in trainer_state.COUNTERS} | {
            "next_check": c.dt, "next_checkpoint": 0 if c.checkpoint_every else None})
        self.recent = np.zeros(1000, dtype=np.int8)  # outcomes of the last attempts (1 goal, 2 out, 3 timeout)
        self.metrics: list[dict] = []
        self.restart_pending = False  # a shift happened; the fields restart from the new set next
        self.wall_s = 0.0
        self._run_t0 = None  # perf_counter at the start of the run() in progress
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
        if self.restart_pending:
            cur = self.curriculum
            self.sim.start_attempts(np.arange(c.fields), cur.stage, cur.start_mask, self.q, c.explore_epsilon)
            self.open_window()
        return end

    def open_window(self) -> None:
        """Every field has just started an attempt from the new set S_k: S_k's first Delta t
        window opens now (its reference max Q is taken now), so S_k is judged only on
        experience from S_k (Eqns 4-8 read for N fields)."""
        self.curriculum.open_window(self.q)
        self.next_check = self.updates + self.config.dt
        self.restart_pending = False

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
        self.self_loops += int(np.count_nonzero(s_next == s))
        if self.updates >= self.next_check and not self.restart_pending:
            rec = self.curriculum.check(self.q, self.primitives, self.updates)
            rec["attempts"] = self.attempts
            rec["success_recent"] = self.success_recent()
            self._append_metric(rec)
            self.next_check += c.dt * max(1, (self.updates - self.next_check) // c.dt + 1)
            # a shift restarts every field from the new set, at once (step() or the end of the chunk)
            self.restart_pending = bool(rec["shifted"])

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
        checkpoint (e.g. a ``core.files.checkpoints.CheckpointWriter``)."""
        target = self.config.steps if steps is None else self.primitives + int(steps)
        self._run_t0 = last = time.perf_counter()
        try:
            if self.config.workers > 1:
                try:
                    run_parallel(self, self._workers(), target, self.config.chunk, progress, progress_every,
                                 on_checkpoint)
                    # keep the workers' simulations: state_dict() and the next run() continue from them
                    self._pending_worker_states = self._pool.get_states()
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
        if self.next_checkpoint is None or self.primitives < self.next_checkpoint:
            return False
        self.checkpoint(on_checkpoint)
        return True

    def checkpoint(self, on_checkpoint=None) -> None:
        """Take the plain state, hand it to ``on_checkpoint(step, members)``, and rebuild the
        simulation from it, exactly as a resumed run does (core/learning/trainer_state.py: pymunk's cached
        contacts would otherwise make the two differ)."""
        k = self.config.checkpoint_every
        if k:
            self.next_checkpoint = (self.primitives // k + 1) * k
        members = pack(*self.state_dict())
        if on_checkpoint is not None:
            on_checkpoint(self.primitives, members)
        wall, t0 = self.wall_s, self._run_t0
        self.load_state_dict(*unpack(members))
        self.wall_s, self._run_t0 = wall, t0

    def state_dict(self) -> tuple[dict, dict]:
        """(numpy arrays, JSON-able dict): everything a run continues from (core/learning/trainer_state.py)."""
        return trainer_state.trainer_state(self)

    def load_state_dict(self, arrays: dict, meta: dict) -> None:
        """Continue from a state of ``state_dict()``; checked whole before anything changes."""
        trainer_state.load_trainer_state(self, arrays, meta)

    @classmethod
    def resume(cls, folder: str, params: Params | None = None, steps: int | None = None):
        """A Trainer continuing from the newest usable checkpoint in ``folder``; ``steps`` sets a
        new budget. Returns (trainer, path, refused)."""
        return trainer_state.resume_trainer(cls, folder, params, steps)

    def counters(self) -> dict:
        """The counters of the run (``trainer_state.COUNTERS``), as plain ints."""
        return {k: getattr(self, k) for k in trainer_state.COUNTERS}

    def set_counters(self, counters: dict) -> None:
        for k in trainer_state.COUNTERS:
            setattr(self, k, counters[k])

    def wall_seconds(self) -> float:
        """Seconds spent in run(), the run in progress included."""
        return self.wall_s + (0.0 if self._run_t0 is None else time.perf_counter() - self._run_t0)

    def simulation_states(self) -> list:
        """[(arrays, meta)] of every simulation: this process's, or each worker's."""
        if self.sim is not None:
            return [sim_state(self.sim)]
        if self._pool is None and self._pending_worker_states is not None:
            return [({k: v.copy() for k, v in a.items()}, dict(m)) for a, m in self._pending_worker_states]
        return self._workers().get_states()

    def set_simulation_states(self, states: list) -> None:
        """Rebuild every simulation from ``states`` (workers: now, or when they start)."""
        if self.sim is not None:
            set_sim_state(self.sim, *states[0])
        elif self._pool is None:
            self._pending_worker_states = states
        else:
            self._pool.set_states(states)

    def _workers(self) -> WorkerPool:
        """The running worker processes (started if need be, given a loaded state if one waits)."""
        if self._pool is None:
            self._pool = WorkerPool(self.config, self.params)
        if self._pending_worker_states is not None:
            states, self._pending_worker_states = self._pending_worker_states, None
            self._pool.set_states(states)
        return self._pool

    def close(self) -> None:
        """Stop worker processes, if any (run() does this when it returns)."""
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def summary(self) -> dict:
        return {
            "steps": int(self.primitives), "updates": int(self.updates), "attempts": int(self.attempts),
            "goals": int(self.goals), "wall_s": round(self.wall_s, 3),
            "steps_per_s": round(self.primitives / self.wall_s, 1) if self.wall_s > 0 else None,
            "stage": int(self.curriculum.stage), "stages": self.curriculum.m,
            "shifts": [dict(s) for s in self.curriculum.shifts], "converged": bool(self.curriculum.converged),
            "sum_max_q": float(self.q.max(axis=1).sum()),
            "success_recent": self.success_recent(),
            "self_loop_share": self.self_loops / self.updates if self.updates else float("nan"),
        }
