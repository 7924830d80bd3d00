"""The Q-table and Eqn 3, batched.

Eqn 3: Q(s,a) <- (1 - alpha) Q(s,a) + alpha (r + gamma max_a' Q(s',a')).
Many fields update in one step; when several updates land on the same (s, a) their
errors are averaged, so the cell moves by alpha times the mean error: a sound Q-learning
update (summing them would multiply the step size and can diverge).
The Q-table file format is ``core.files.qtable``.
"""
from __future__ import annotations

import numpy as np

from core.spaces import states as S
from core.spaces.actions import N_ACTIONS


def new_qtable() -> np.ndarray:
    """Zero-initialised 319 x 9 table (paper 3: 'usually 0')."""
    return np.zeros((S.N_STATES, N_ACTIONS))


def eqn3(q_sa, td_error, alpha: float, n=1):
    """Eqn 3 as a step: Q(s,a) + alpha (r + gamma max_a' Q(s',a') - Q(s,a)), the one place it
    is written (the grid world calls it too). ``td_error`` is the summed error of ``n``
    updates of the cell in one batch step, so the cell moves by alpha times their mean."""
    return q_sa + alpha * td_error / n


def q_update(q: np.ndarray, s, a, r, s_next, terminal, alpha: float, gamma: float) -> np.ndarray:
    """Eqn 3 for a batch of transitions, in place; returns the TD errors.
    ``terminal``: no bootstrap from s_next (goal or out). Errors on one cell are averaged."""
    s = np.asarray(s, dtype=np.int64)
    a = np.asarray(a, dtype=np.int64)
    if s.size == 0:
        return np.zeros(0)
    target = np.asarray(r, dtype=float) + np.where(terminal, 0.0, gamma * q[s_next].max(axis=1))
    err = target - q[s, a]
    cell = s * q.shape[1] + a
    if s.size == 1:
        q[s[0], a[0]] = eqn3(q[s[0], a[0]], err[0], alpha)
        return err
    total = np.bincount(cell, weights=err, minlength=q.size)
    count = np.bincount(cell, minlength=q.size)
    hit = count > 0
    flat = q.reshape(-1)
    flat[hit] = eqn3(flat[hit], total[hit], alpha, count[hit])
    return err


def greedy(q: np.ndarray, s):
    return np.argmax(q[np.asarray(s)], axis=-1)
