"""The Q-table and Eqn 3, batched.

Eqn 3: Q(s,a) <- (1 - alpha) Q(s,a) + alpha (r + gamma max_a' Q(s',a')).
Many fields update in one step. When k of them land on the same (s, a), the cell moves
as k sequential Eqn 3 updates would, in field order, in closed form:
Q <- (1 - alpha)^k Q + sum_i alpha (1 - alpha)^(k - i) t_i (each target t_i read from the
table as it was before the step, as a batch does). Averaging them instead would move the
cell by about alpha where k sequential updates move it by 1 - (1 - alpha)^k.
The Q-table file format is ``core.files.qtable``.
"""
from __future__ import annotations

import numpy as np

from core.spaces import states as S
from core.spaces.actions import N_ACTIONS


def new_qtable() -> np.ndarray:
    """Zero-initialised 319 x 9 table (paper 3: 'usually 0')."""
    return np.zeros((S.N_STATES, N_ACTIONS))


def eqn3(q_sa, td_error, alpha: float):
    """Eqn 3 as a step: Q(s,a) + alpha (r + gamma max_a' Q(s',a') - Q(s,a)), the one place it
    is written; ``q_update`` applies it k times on a cell in closed form, the grid world
    calls it per step."""
    return q_sa + alpha * td_error


def q_update(q: np.ndarray, s, a, r, s_next, terminal, alpha: float, gamma: float) -> np.ndarray:
    """Eqn 3 for a batch of transitions, in place; returns the TD errors (against the table
    before the step). ``terminal``: no bootstrap from s_next (goal or out). k updates of one
    cell are applied as k sequential ``eqn3`` steps in field order, in closed form."""
    s = np.asarray(s, dtype=np.int64)
    a = np.asarray(a, dtype=np.int64)
    if s.size == 0:
        return np.zeros(0)
    target = np.asarray(r, dtype=float) + np.where(terminal, 0.0, gamma * q[s_next].max(axis=1))
    err = target - q[s, a]
    if s.size == 1:
        q[s[0], a[0]] = eqn3(q[s[0], a[0]], err[0], alpha)
        return err
    cell = s * q.shape[1] + a
    order = np.argsort(cell, kind="stable")  # cells together, field order kept within a cell
    cells, t = cell[order], target[order]
    first = np.ones(len(cells), dtype=bool)
    first[1:] = cells[1:] != cells[:-1]
    group = np.cumsum(first) - 1
    begin = np.flatnonzero(first)
    k = np.diff(np.append(begin, len(cells)))  # updates per cell
    later = (k - 1)[group] - (np.arange(len(cells)) - begin[group])  # updates after this one on its cell
    keep = 1.0 - alpha
    flat = q.reshape(-1)
    hit = cells[begin]
    flat[hit] = keep ** k * flat[hit] + np.bincount(group, weights=alpha * keep ** later * t)
    return err


def greedy(q: np.ndarray, s):
    return np.argmax(q[np.asarray(s)], axis=-1)
