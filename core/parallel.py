"""Training on several cores: simulation in worker processes, one learner.

Each worker process owns a ``FieldSim`` with its share of the fields and its own
generator (``SeedSequence(seed).spawn(workers)``). The learner sends every worker a
chunk command (the current LEM stage, and Q when the behaviour policy reads it), the
workers simulate ``chunk`` primitives, and the learner then applies their transitions
step by step, in worker order, exactly as a single process applies one batch per step
(Eqn 3 with averaged cell errors, the LEM check every dt). A stage shift takes effect
at the next chunk. Same seed and same number of workers give the same Q-table.
"""
from __future__ import annotations

import multiprocessing as mp

import numpy as np

from .fieldsim import FieldSim
from .lem import state_sets


def _worker(conn, n_fields, seed_seq, params, mapper, noise, delay_frames, curriculum):
    rng = np.random.default_rng(seed_seq)
    noise_rng = np.random.default_rng(seed_seq.spawn(1)[0])
    sim = FieldSim(n_fields, rng, params, mapper, noise, delay_frames, noise_rng)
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
        sizes = [config.fields // w + (1 if i < config.fields % w else 0) for i in range(w)]
        seeds = np.random.SeedSequence(config.seed).spawn(w)
        ctx = mp.get_context("spawn")
        self.conns, self.procs = [], []
        for n, ss in zip(sizes, seeds):
            parent, child = ctx.Pipe()
            p = ctx.Process(target=_worker, args=(child, n, ss, params, config.mapper, config.noise,
                                                  config.delay_frames, config.curriculum), daemon=True)
            p.start()
            child.close()
            self.conns.append(parent)
            self.procs.append(p)

    def run_chunk(self, k, stage, q, eps):
        for c in self.conns:
            c.send(("run", k, stage, q, eps))
        return [c.recv() for c in self.conns]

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


def run_parallel(trainer, target: int, chunk: int, progress=None, progress_every: float = 0.5) -> None:
    """Train ``trainer`` (config.workers > 1) until ``target`` primitive steps."""
    import time

    c = trainer.config
    pool = trainer._pool_of_workers or WorkerPool(c, trainer.params)
    trainer._pool_of_workers = pool
    last = time.perf_counter()
    while trainer.primitives < target:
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
        if progress is not None and time.perf_counter() - last >= progress_every:
            last = time.perf_counter()
            progress(trainer)
