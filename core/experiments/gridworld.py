"""Grid-world experiment of Asada et al. 1996, Section 5.3 / Figure 6.

Learning from Easy Missions (LEM, Sections 5.1-5.2) against plain one-step
Q-learning on an ``n x n`` grid:

* four moves (left, right, up, down); a move succeeds with probability 3/4 and
  otherwise the robot stays where it is (Section 5.3);
* the goal is the top-right corner; reward 1 on reaching it, 0 otherwise;
* "the robot is reset after it reaches the goal or crosses over the grid world
  boundary": both end the attempt (moving off the grid gives reward 0);
* the depth of the state space is ``k = 2(n - 1)``.

Q-learning is Eqn (3) with ``alpha = 0.25``, ``gamma = 0.9``, zero-initialised,
and random (uniform) action selection, as in step 4 of the LEM algorithm.
The *search time* is the number of primitive moves until the greedy policy of
the learned Q is optimal (w.r.t. ``Q*`` from value iteration, Eqn (2)) in every
non-goal state.

Pure numpy; every random number comes from a caller-supplied
``numpy.random.Generator``.
"""
from __future__ import annotations

import numpy as np

from core.learning.lem import shift_check
from core.experiments.fits import fit_exponential, fit_linear, fit_power
from core.learning.qlearning import eqn3

ALPHA = 0.25  # learning rate of Section 5.3
GAMMA = 0.9  # discounting factor of Section 5.3
P_MOVE = 0.75  # "move to a desired grid with probability 3/4"
ACTIONS = ("left", "right", "up", "down")
_DELTAS = ((-1, 0), (1, 0), (0, 1), (0, -1))  # (dx, dy); y grows upwards
METHODS = ("lem", "fixed", "random")
OPT_TOL = 1e-9  # ties among optimal actions of Q* (up/right tie exactly)
TIE_TOL = 1e-12  # ties among the learned Q-values when taking the greedy set
DEFAULT_MAX_STEPS = 1_000_000

OFF = -1  # "next state" code for leaving the grid


def depth(n: int) -> int:
    """Depth of the n x n grid, ``k = 2(n - 1)`` (Section 5.3)."""
    return 2 * (n - 1)


def size_for_depth(k: int) -> int:
    """Grid size n with depth k; k must be even and >= 2."""
    if k < 2 or k % 2:
        raise ValueError(f"depth k must be an even integer >= 2 (k = 2(n-1)), got {k}")
    return k // 2 + 1


def state_index(x: int, y: int, n: int) -> int:
    """Flat index of cell (x, y); x = column (0 = left), y = row (0 = bottom)."""
    return y * n + x


def goal_index(n: int) -> int:
    """The goal is the top-right corner (Section 5.3)."""
    return state_index(n - 1, n - 1, n)


def next_states(n: int) -> np.ndarray:
    """Table ``(n*n, 4)`` of the cell reached by a *successful* move, ``OFF`` if off-grid."""
    if n < 2:
        raise ValueError(f"grid size n must be >= 2, got {n}")
    nxt = np.full((n * n, 4), OFF, dtype=np.int64)
    for y in range(n):
        for x in range(n):
            for a, (dx, dy) in enumerate(_DELTAS):
                xx, yy = x + dx, y + dy
                if 0 <= xx < n and 0 <= yy < n:
                    nxt[state_index(x, y, n), a] = state_index(xx, yy, n)
    return nxt


def distance_sets(n: int) -> list[list[int]]:
    """LEM sets ``S_1 .. S_k``: ``S_i`` = cells at Manhattan distance i from the goal.

    Section 5.3: "S_1 consists of two states (each of which is a grid neighbor to the
    goal), S_2 consists of three states ..., and so on"; ``S_k`` is the bottom-left corner.
    """
    sets: list[list[int]] = [[] for _ in range(depth(n))]
    for y in range(n):
        for x in range(n):
            d = (n - 1 - x) + (n - 1 - y)
            if d > 0:
                sets[d - 1].append(state_index(x, y, n))
    return sets


def value_iteration(n: int, gamma: float = GAMMA, p_move: float = P_MOVE,
                    tol: float = 1e-13, max_iter: int = 100_000) -> np.ndarray:
    """Optimal action values ``Q*`` (Eqn 2) on the known model.

    ``Q*(s,a) = p [r + gamma V(s')] + (1-p) gamma V(s)`` where a successful move into
    the goal gives ``r = 1`` and ends the attempt, a successful move off the grid ends
    the attempt with ``r = 0`` (value 0), and a failed move leaves the robot in ``s``.
    The goal row of the result is 0 (terminal).
    """
    nxt = next_states(n)
    g = goal_index(n)
    reward = (nxt == g).astype(float)
    terminal = (nxt == OFF) | (nxt == g)
    safe = np.where(nxt == OFF, 0, nxt)
    v = np.zeros(n * n)
    q = np.zeros((n * n, 4))
    for _ in range(max_iter):
        cont = np.where(terminal, 0.0, v[safe])
        q = p_move * (reward + gamma * cont) + (1.0 - p_move) * gamma * v[:, None]
        q[g] = 0.0
        v_new = q.max(axis=1)
        if np.max(np.abs(v_new - v)) < tol:
            v = v_new
            break
        v = v_new
    return q


def optimal_action_mask(q_star: np.ndarray, tol: float = OPT_TOL) -> np.ndarray:
    """Boolean ``(S, 4)``: actions within ``tol`` of ``max_a Q*(s, a)``."""
    return q_star >= q_star.max(axis=1, keepdims=True) - tol


def greedy_is_optimal(q: np.ndarray, opt_mask: np.ndarray, goal: int,
                      tie_tol: float = TIE_TOL) -> np.ndarray:
    """Per state: is every greedy action of ``q`` (ties within ``tie_tol``) optimal?

    Vectorised over states.  A state whose Q-values are all equal (e.g. still 0) is
    *not* optimal, because the greedy set then contains non-optimal moves.  The goal
    state is reported as True (no decision is taken there).
    """
    greedy = q >= q.max(axis=1, keepdims=True) - tie_tol
    ok = ~np.any(greedy & ~opt_mask, axis=1)
    ok[goal] = True
    return ok


def search_time(n: int, method: str, rng: np.random.Generator,
                max_steps: int = DEFAULT_MAX_STEPS, alpha: float = ALPHA,
                gamma: float = GAMMA, p_move: float = P_MOVE,
                after_last: str = "all", run_schedule: bool = False) -> dict:
    """Run one Q-learning search on the n x n grid and return its search time.

    ``method``: ``"lem"`` (start states uniform in the current LEM set, Section 5.3),
    ``"fixed"`` (every attempt starts at the bottom-left corner) or ``"random"``
    (uniform over non-goal cells).  Actions are uniformly random (LEM step 4).

    LEM: the set is checked every ``dt = |S_i|`` attempts (Section 5.3) with
    :func:`core.learning.lem.shift_check`, the soccer trainer's rule.  After the shift condition holds for the last set
    ``S_k``, ``after_last="all"`` draws starts uniformly from all sets (= every non-goal
    cell); ``after_last="last"`` keeps starting from ``S_k``.

    The policy check is incremental and exact at step resolution: a state's greedy
    set only changes when its own Q-row changes, so after every Q change we re-test
    that state and keep a count of non-optimal states; the search ends the first time
    the count reaches 0. ``run_schedule`` (LEM only): go on past that moment until LEM's
    last shift, so that its schedule's length is known (the search time is the same; ``Q``
    is then the table at the end of the schedule).

    Returns a dict with ``steps`` (search time; ``max_steps`` if censored),
    ``censored``, ``attempts``, ``goals`` (attempts that reached the goal),
    ``shifts`` (LEM: step at which each set was left), ``n``, ``k``, ``method``, ``Q``.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if after_last not in ("all", "last"):
        raise ValueError(f"after_last must be 'all' or 'last', got {after_last!r}")
    if max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    n_states = n * n
    nxt = next_states(n).tolist()
    goal = goal_index(n)
    opt = optimal_action_mask(value_iteration(n, gamma, p_move)).tolist()
    sets = distance_sets(n)
    non_goal = [s for s in range(n_states) if s != goal]
    corner = state_index(0, 0, n)

    q = [[0.0, 0.0, 0.0, 0.0] for _ in range(n_states)]
    ok = [False] * n_states
    ok[goal] = True
    n_bad = n_states - 1  # all-zero rows are not optimal (see greedy_is_optimal)
    # A successful move has probability p_move; code c in [0, 16) with a = c & 3 and
    # "moved" = c < 16 * p_move (exact for p = 3/4) uses one random integer per step.
    move_cut = int(round(16 * p_move))
    block = 8192

    stage = 0  # LEM: index of the current set S_{stage+1}; len(sets) = past the last
    starts = sets[0] if method == "lem" else non_goal
    snap = [0.0] * len(starts)
    since_check = 0
    shifts: list[int] = []
    shift_attempts: list[int] = []  # attempts made when each shift fell (5.1 counts trials)

    t = 0
    attempts = 0
    goals = 0
    codes: list[int] = []
    ci = 0
    us: list[float] = []
    ui = 0
    done = False
    found = found_attempts = None  # the step (and attempt count) at which every cell's greedy action first became optimal
    while not done and t < max_steps:
        # ---- choose the start state of this attempt
        if method == "fixed":
            s = corner
        else:
            if ui >= len(us):
                us = rng.random(block).tolist()
                ui = 0
            s = starts[int(us[ui] * len(starts))]
            ui += 1
        attempts += 1
        # ---- one attempt: random moves until goal / off-grid (or the cap)
        while t < max_steps:
            if ci >= len(codes):
                codes = rng.integers(0, 16, size=block).tolist()
                ci = 0
            c = codes[ci]
            ci += 1
            a = c & 3
            t += 1
            qs = q[s]
            if c < move_cut:
                s2 = nxt[s][a]
                if s2 == OFF:
                    target, end = 0.0, True
                elif s2 == goal:
                    target, end = 1.0, True
                    goals += 1
                else:
                    q2 = q[s2]
                    target, end = gamma * max(q2), False
            else:  # the move failed: stay in s
                s2 = s
                target, end = gamma * max(qs), False
            old = qs[a]
            new = eqn3(old, target - old, alpha)
            if new != old:
                qs[a] = new
                m = max(qs)
                o = opt[s]
                good = all(o[b] or qs[b] < m - TIE_TOL for b in range(4))
                if good != ok[s]:
                    ok[s] = good
                    n_bad += -1 if good else 1
                    if n_bad == 0 and found is None:
                        found, found_attempts = t, attempts
                        if not (run_schedule and method == "lem" and stage < len(sets)):
                            done = True
                            break
            if end:
                break
            s = s2
        # ---- LEM bookkeeping: test Eqn (4) every dt = |S_i| attempts
        if method == "lem" and not done and stage < len(sets):
            since_check += 1
            if since_check >= len(starts):
                since_check = 0
                now = [max(q[x]) for x in starts]
                if shift_check(now, snap, alpha, gamma).shift:
                    shifts.append(t)
                    shift_attempts.append(attempts)
                    stage += 1
                    done = found is not None and stage >= len(sets)  # run_schedule: both are known
                    if stage < len(sets):
                        starts = sets[stage]
                    else:
                        starts = non_goal if after_last == "all" else sets[-1]
                    snap = [max(q[x]) for x in starts]
                else:
                    snap = now
    return {
        "n": n,
        "k": depth(n),
        "method": method,
        "steps": max_steps if found is None else found,
        "censored": found is None,
        "attempts": attempts if found is None else found_attempts,  # until the search ended
        "goals": goals,
        "shifts": shifts,
        "shift_attempts": shift_attempts,
        "Q": np.array(q),
    }


def run_fig6(ns=(2, 3, 4, 5, 6), seeds: int = 5, seed: int = 0,
             max_steps: int = DEFAULT_MAX_STEPS, methods=METHODS,
             after_last: str = "all", progress=None) -> dict:
    """Figure 6: median search time over ``seeds`` runs for each grid size and method.

    Run ``(n, method, i)`` uses ``Generator(PCG64(SeedSequence(seed, spawn_key=(n, m, i))))``
    so a number does not depend on which other sizes/methods are run.  Medians include
    censored runs at ``max_steps`` (so a censored median is a lower bound).

    Returns ``{"k": [...], <method>: [median steps...], "fits": {...}, "censored":
    {method: [count per k]}, "max_steps": ..., "seeds": ...}``.  Fits use only k whose
    median is not censored: for every method a linear and an exponential fit (the
    paper: LEM ~ linear, no-LEM ~ exponential in k) plus a diagnostic power law.
    ``lem_schedule_end``: per k, median step of the last LEM shift over the runs that
    passed all k sets before the search ended (None if none did); ``lem_attempts``: the
    median number of attempts made by then (the paper's 5.1 counts trials, not steps);
    ``fits_attempts``: linear and exponential fits of the attempt counts (LEM: until its
    last shift; fixed and random: until every cell is optimal).
    ``attempts``: {method: [median attempts per k]}, beside the steps (steps per attempt
    is their ratio).
    ``progress``: optional callable receiving one message per (method, n).
    """
    ns = [int(n) for n in ns]
    if not ns or min(ns) < 2:
        raise ValueError(f"grid sizes must be >= 2, got {ns}")
    if seeds < 1:
        raise ValueError(f"seeds must be >= 1, got {seeds}")
    out: dict = {"k": [depth(n) for n in ns]}
    censored: dict = {}
    median_censored: dict = {}
    attempts: dict = {}
    for mi, method in enumerate(METHODS):
        if method not in methods:
            continue
        meds, cens, mcens, sched, atts, sched_atts = [], [], [], [], [], []
        for n in ns:
            steps, flags, ends, tries, end_tries = [], [], [], [], []
            for i in range(seeds):
                ss = np.random.SeedSequence(seed, spawn_key=(n, mi, i))
                r = search_time(n, method, np.random.Generator(np.random.PCG64(ss)),
                                max_steps=max_steps, after_last=after_last, run_schedule=True)
                steps.append(r["steps"])
                tries.append(r["attempts"])
                flags.append(r["censored"])
                if len(r["shifts"]) == depth(n):  # LEM passed all k sets (step 5: terminate)
                    ends.append(r["shifts"][-1])
                    end_tries.append(r["shift_attempts"][-1])
            med = float(np.median(steps))
            if progress is not None:
                progress(f"{method:6s} n={n:2d} k={depth(n):2d}: median {med:.0f} "
                         f"({sum(flags)}/{seeds} censored) runs={steps}")
            meds.append(med)
            atts.append(float(np.median(tries)))
            cens.append(int(sum(flags)))
            mcens.append(med >= max_steps)
            sched.append(float(np.median(ends)) if ends else None)
            sched_atts.append(float(np.median(end_tries)) if end_tries else None)
        out[method] = meds
        attempts[method] = atts
        censored[method] = cens
        median_censored[method] = mcens
        if method == "lem":
            out["lem_schedule_end"] = sched
            out["lem_attempts"] = sched_atts
    fits = {}
    for method in median_censored:
        pts = [(k, y) for k, y, c in zip(out["k"], out[method], median_censored[method]) if not c]
        kk = [p[0] for p in pts]
        yy = [p[1] for p in pts]
        fits[method] = {"linear": fit_linear(kk, yy), "exponential": fit_exponential(kk, yy),
                        "power": fit_power(kk, yy)}
    out["fits"] = fits
    # the paper's own count (5.1 counts trials): LEM in attempts until its last shift, the
    # others in attempts until every cell is optimal; fitted on the k where every value exists
    att = {"lem": out.get("lem_attempts"), **{m: attempts[m] for m in attempts if m != "lem"}}
    out["fits_attempts"] = {}
    for method, ys in att.items():
        if ys is None:
            continue
        pts = [(k, y) for k, y in zip(out["k"], ys) if y is not None]
        out["fits_attempts"][method] = {"linear": fit_linear(*zip(*pts)) if len(pts) > 1 else None,
                                        "exponential": fit_exponential(*zip(*pts)) if len(pts) > 1 else None}
    out["censored"] = censored
    out["attempts"] = attempts
    out["max_steps"] = int(max_steps)
    out["seeds"] = int(seeds)
    return out
