"""The policies the evaluation experiments judge (paper 7a, 7b, 6.2, Fig 7): Q-tables
trained with ``core.learning.training.Trainer`` (LEM on goal size) unless one is passed in."""
from __future__ import annotations

import os
from dataclasses import replace

from core.files.qtable import save_qtable
from core.learning.config import TrainConfig
from core.learning.training import Trainer


def train_policy(steps: int | None = None, seed: int = 0, progress=None, workers: int = 1, **overrides):
    """Train a Q-table with the default TrainConfig (LEM on goal size) changed by overrides;
    returns (q, summary)."""
    cfg = TrainConfig(seed=seed, workers=workers, **overrides)
    if steps is not None:
        cfg = replace(cfg, steps=int(steps))
    trainer = Trainer(cfg.validate())
    try:
        summary = trainer.run(progress=progress)
    finally:
        trainer.close()
    return trainer.q.copy(), summary


def save_policy(out, name, q, meta):
    """Save q (with its training summary) as ``out/name``; nothing without ``out``."""
    if out:
        save_qtable(os.path.join(out, name), q, meta=meta)
