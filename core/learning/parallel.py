"""Training on several cores: simulation in worker processes, one learner.

Each worker process owns a ``FieldSim`` with its share of the fields and its own
generator (``SeedSequence(seed).spawn(workers)``). The learner sends every worker a
chunk command (the current LEM stage, and Q when the behaviour policy reads it), the
workers simulate ``chunk`` primitives, and the learner then applies their transitions
step by step, in worker order, exactly as a single process applies one batch per step
(Eqn 3 with averaged cell errors, the LEM check every dt). A stage shift reaches every
worker at once at the end of its chunk, where every field restarts from the new set. Same seed and same number of workers give the same Q-table.

Checkpoints (core/learning/trainer_state.py) fall on chunk boundaries: ``get_state`` returns a
worker's plain simulation state, ``set_state`` rebuilds its simulation from one.
"""
from __future__ import annotations

import multiprocessing as mp
import time

import numpy as np

from core.learning.fieldsim import FieldSim
from core.learning.lem import state_sets
from core.learning.sim_state import set_sim_state, sim_state


def _worker(conn, n_fields, seed_seq, params, mapper, noise, delay_frames, curriculum, robot, actions):
    rng = np.random.default_rng(seed_seq)
    noise_rng = np.random.default_rng(seed_seq.spawn(1)[0])
    sim = FieldSim(n_fields, rng, params, mapper, noise, delay_frames, noise_rng, robot, actions)
    sets = [] if curriculum == "none" else state_sets(curriculum)

    def mask(stage):
        return None if not sets else sets[stage - 1]

    stage, q, eps = 1, None, 1.0
    sim.start_attempts(np.arange(n_fields), stage, mask(stage), q, eps)
    while True:
        msg = conn.recv()
        if msg[0] == "stop":
            conn.close()
            return
        if msg[0] == "restart":
            _, stage, q, eps = msg
            sim.start_attempts(np.arange(n_fields), stage, mask(stage), q, eps)
            conn.send(("ok", ""))
            continue
        if msg[0] == "get_state":
            conn.send(sim_state(sim))
            continue
        if msg[0] == "set_state":
            try:
                set_sim_state(sim, msg[1], msg[2])
                conn.send(("ok", ""))
            except Exception as exc:  # checked in the learner already: report, do not die
                conn.send(("error", f"{type(exc).__name__}: {exc}"))
            continue
        _, k, stage, q, eps = msg
        counts = np.zeros(k, dtype=np.int64)
        code_counts = np.zeros(k, dtype=np.int64)
        parts_s, parts_a, parts_o, parts_s2, parts_c = [], [], [], [], []
        for t in range(k):
            end, codes = sim.step(stage, mask(stage), q, eps)
            counts[t] = len(end.idx)
            code_counts[t] = len(codes)
            parts_s.append(end.state)
            parts_a.append(end.action)
            parts_o.append(end.outcome)
            parts_s2.append(end.next_state)
            parts_c.append(codes)
        conn.send((counts, code_counts, np.concatenate(parts_s), np.concatenate(parts_a), np.concatenate(parts_o),
                   np.concatenate(parts_s2), np.concatenate(parts_c)))


class WorkerPool:
    def __init__(self, config, params):
        w = config.workers
        sizes = config.worker_sizes()
        seeds = np.random.SeedSequence(config.seed).spawn(w)
        ctx = mp.get_context("spawn")
        self.conns, self.procs = [], []
        for n, ss in zip(sizes, seeds):
            parent, child = ctx.Pipe()
            p = ctx.Process(target=_worker, args=(child, n, ss, params, config.mapper, config.noise,
                                                  config.delay_frames, config.curriculum, config.robot, config.actions),
                            daemon=True)
            p.start()
            child.close()
            self.conns.append(parent)
            self.procs.append(p)

    def run_chunk(self, k, stage, q, eps):
        for c in self.conns:
            c.send(("run", k, stage, q, eps))
        return [c.recv() for c in self.conns]

    def restart(self, stage, q, eps):
        """Every worker starts a new attempt on every field from stage's set, at once."""
        for c in self.conns:
            c.send(("restart", stage, q, eps))
        for c in self.conns:
            c.recv()

    def get_states(self):
        for c in self.conns:
            c.send(("get_state",))
        return [c.recv() for c in self.conns]

    def set_states(self, states):
        for c, (arrays, meta) in zip(self.conns, states):
            c.send(("set_state", arrays, meta))
        replies = [c.recv() for c in self.conns]
        bad = [f"worker {j}: {why}" for j, (status, why) in enumerate(replies) if status != "ok"]
        if bad:
            raise ValueError("; ".join(bad))

    def close(self):
        for c in self.conns:
            try:
                c.send(("stop",))
                c.close()
            except (BrokenPipeError, OSError):
                pass
        for p in self.procs:
            p.join(timeout=5)
            if p.is_alive():
                p.terminate()


def run_parallel(trainer, pool: WorkerPool, target: int, chunk: int, progress=None, progress_every: float = 0.5,
                 on_checkpoint=None) -> None:
    """Train ``trainer`` (config.workers > 1) on ``pool`` until ``target`` primitive steps."""
    c = trainer.config
    last = time.perf_counter()
    while trainer.primitives < target:
        trainer.maybe_checkpoint(on_checkpoint)
        eps = c.explore_epsilon
        q = trainer.q if eps < 1.0 else None
        results = pool.run_chunk(chunk, trainer.curriculum.stage, q, eps)
        offs = [(0, 0)] * len(results)
        for t in range(chunk):
            trainer.primitives += c.fields
            ss, aa, oo, s2s, cc = [], [], [], [], []
            for j, (counts, code_counts, s, a, o, s2, codes) in enumerate(results):
                i0, c0 = offs[j]
                n, m = counts[t], code_counts[t]
                ss.append(s[i0:i0 + n]); aa.append(a[i0:i0 + n]); oo.append(o[i0:i0 + n])
                s2s.append(s2[i0:i0 + n]); cc.append(codes[c0:c0 + m])
                offs[j] = (i0 + n, c0 + m)
            trainer.learn(np.concatenate(ss), np.concatenate(aa), np.concatenate(oo), np.concatenate(s2s),
                          np.concatenate(cc))
        if trainer.restart_pending:  # a shift in this chunk: every worker restarts every field from S_k, at once
            pool.restart(trainer.curriculum.stage, trainer.q if eps < 1.0 else None, eps)
            trainer.open_window()
        if progress is not None and time.perf_counter() - last >= progress_every:
            last = time.perf_counter()
            progress(trainer)
