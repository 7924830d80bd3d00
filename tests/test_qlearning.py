import numpy as np
import pytest

from core.files.qtable import (
    load_qtable,
    load_qtable_bytes,
    qtable_csv,
    qtable_json,
    save_qtable,
)
from core.learning.qlearning import eqn3, new_qtable, q_update
from core.spaces import states as S


def test_eqn3_hand_worked():
    q = new_qtable()
    q[5] = [0.0, 0.5, 0.2, 0, 0, 0, 0, 0, 0]
    q[3, 2] = 0.4
    # Q(3,2) <- (1-a) 0.4 + a (0 + g * max Q(5,.)) = 0.75*0.4 + 0.25*0.8*0.5 = 0.4
    q_update(q, [3], [2], [0.0], [5], [False], alpha=0.25, gamma=0.8)
    assert q[3, 2] == pytest.approx(0.75 * 0.4 + 0.25 * 0.8 * 0.5)
    # a goal: terminal, reward 1: Q <- 0.75 Q + 0.25
    q_update(q, [7], [0], [1.0], [5], [True], alpha=0.25, gamma=0.8)
    assert q[7, 0] == pytest.approx(0.25)


def test_updates_on_one_cell_move_it_as_sequential_updates_would():
    q = new_qtable()
    s = np.array([1, 1, 1, 1])
    a = np.array([0, 0, 0, 0])
    r = np.array([1.0, 0.0, 1.0, 0.0])
    q_update(q, s, a, r, np.zeros(4, int), np.ones(4, bool), alpha=0.5, gamma=0.8)
    # in field order: 0 -> 0.5 -> 0.25 -> 0.625 -> 0.3125 (averaging errors would give 0.25)
    assert q[1, 0] == pytest.approx(0.3125)


def test_the_closed_form_equals_a_loop_of_scalar_updates():
    """Issue of batching: k updates of one cell in a step are k sequential Eqn 3 steps in
    field order, with the targets of the table before the step."""
    rng = np.random.default_rng(5)
    for _ in range(50):
        q = rng.random((319, 9))
        n = int(rng.integers(2, 300))
        s, a = rng.integers(0, 6, n), rng.integers(0, 3, n)  # few cells: many collide
        r, s2, term = rng.random(n), rng.integers(0, 319, n), rng.random(n) < 0.3
        alpha, gamma = float(rng.uniform(0.01, 1.0)), 0.8
        target = r + np.where(term, 0.0, gamma * q[s2].max(axis=1))
        loop = q.copy()
        for i in range(n):
            loop[s[i], a[i]] = eqn3(loop[s[i], a[i]], target[i] - loop[s[i], a[i]], alpha)
        q_update(q, s, a, r, s2, term, alpha, gamma)
        np.testing.assert_allclose(q, loop, rtol=0, atol=1e-12)


def _chain_model(n=6):
    """Deterministic chain: state i, action 0 moves to i+1 (i = n-1: goal, reward 1), action 1 to 0."""
    def step(s, a):
        if a == 0:
            return (s + 1, 1.0, True) if s == n - 1 else (s + 1, 0.0, False)
        return 0, 0.0, False
    return step


def _q_star(n, gamma):
    q = np.zeros((n, 2))
    for _ in range(200):
        v = q.max(axis=1)
        for s in range(n):
            q[s, 0] = 1.0 if s == n - 1 else gamma * v[s + 1]
            q[s, 1] = gamma * v[0]
    return q


def test_batched_learning_matches_sequential_learning():
    n, gamma, alpha = 6, 0.8, 0.25
    step = _chain_model(n)
    rng = np.random.default_rng(0)
    batches = []
    for _ in range(400):
        s = rng.integers(n, size=64)
        a = rng.integers(2, size=64)
        out = [step(int(x), int(y)) for x, y in zip(s, a)]
        batches.append((s, a, np.array([o[1] for o in out]), np.array([o[0] % n for o in out]),
                        np.array([o[2] for o in out])))
    q_seq, q_bat = new_qtable(), new_qtable()
    for s, a, r, s2, term in batches:
        for i in range(len(s)):
            q_update(q_seq, s[i:i + 1], a[i:i + 1], r[i:i + 1], s2[i:i + 1], term[i:i + 1], alpha, gamma)
        q_update(q_bat, s, a, r, s2, term, alpha, gamma)
    q_star = _q_star(n, gamma)
    np.testing.assert_allclose(q_seq[:n, :2], q_star, atol=1e-3)
    np.testing.assert_allclose(q_bat[:n, :2], q_star, atol=1e-3)
    np.testing.assert_allclose(q_bat[:n, :2], q_seq[:n, :2], atol=1e-3)


def test_summing_instead_of_averaging_would_diverge():
    """Why updates of one cell are not summed: 64 summed updates overshoot by 64 alpha."""
    q = new_qtable()
    for _ in range(5):
        err = 1.0 - q[0, 0]
        q[0, 0] += 0.25 * 64 * err  # what a naive np.add.at would do
    assert abs(q[0, 0]) > 1e3
    q2 = new_qtable()
    for _ in range(5):
        q_update(q2, np.zeros(64, int), np.zeros(64, int), np.ones(64), np.zeros(64, int), np.ones(64, bool), 0.25,
                 0.8)
    assert 0 < q2[0, 0] <= 1  # sequential updates towards the target 1 never pass it


def test_qtable_files_round_trip(tmp_path):
    q = np.random.default_rng(1).random((319, 9))
    path = tmp_path / "q.npz"
    save_qtable(str(path), q, meta={"seed": 1})
    np.testing.assert_array_equal(load_qtable(str(path)), q)
    with np.load(path, allow_pickle=False) as z:
        assert z["q"].shape == (319, 9)
        assert list(z["labels"]) == list(S.LABELS)
    csv_text = qtable_csv(q)
    assert csv_text.splitlines()[1].startswith("0,")
    assert qtable_json(q)["labels"][0] == S.LABELS[0]


@pytest.mark.parametrize("bad", [np.zeros((10, 9)), np.full((319, 9), np.nan), np.full((319, 9), np.inf)])
def test_bad_tables_are_refused(bad):
    import io
    buf = io.BytesIO()
    np.savez(buf, q=bad)
    with pytest.raises(ValueError):
        load_qtable_bytes(buf.getvalue())


def test_not_a_zip_is_refused():
    with pytest.raises(ValueError, match="npz"):
        load_qtable_bytes(b"definitely not a zip file")
