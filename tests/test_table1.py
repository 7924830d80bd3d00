"""Table 1 (paper 6.2) over successful shots: core/experiments/table1.py (the counting),
core/experiments/shots.py (the run) and `lemsoccer experiment table1`."""
import json

import pytest

from core.experiments.shots import table1
from core.experiments.table1 import (
    MAPPING_CLASSES,
    count_mappings,
    mapping_class,
    marked_labels,
)
from core.files.qtable import save_qtable
from core.learning.config import TrainConfig
from core.learning.training import Trainer
from core.spaces import states as S


@pytest.fixture(scope="module")
def q():
    trainer = Trainer(TrainConfig(steps=300_000, fields=256, seed=0))
    try:
        trainer.run()
    finally:
        trainer.close()
    return trainer.q.copy()


def _state(ball, goal):
    """A state from (pos, size) or 'DL'/'DR' and (pos, size, orient) or 'DL'/'DR'."""
    b = {"DL": S.BALL_LOST_LEFT, "DR": S.BALL_LOST_RIGHT}[ball] if isinstance(ball, str) else S.ball_substate(*ball)
    g = {"DL": S.GOAL_LOST_LEFT, "DR": S.GOAL_LOST_RIGHT}[goal] if isinstance(goal, str) else S.goal_substate(*goal)
    return int(S.encode(b, g))


C, N, M, F, L, R = S.CENTRE, S.NEAR, S.MIDDLE, S.FAR, S.LEFT, S.RIGHT
FO, LO, RO = S.FRONT_ORIENTED, S.LEFT_ORIENTED, S.RIGHT_ORIENTED


def test_counting_a_hand_made_trace():
    true = _state((C, N), (C, M, FO))
    trace = [  # (mapped, true, a state step begins here, expected class)
        (true, true, True, "correct"),
        (true, true, False, "correct"),
        (_state((C, M), (C, M, FO)), true, True, "partial"),       # ball size misjudged (6.2)
        (_state((C, N), (C, M, LO)), true, False, "partial"),      # goal orientation only
        (_state((R, F), (L, N, RO)), true, True, "wrong"),         # ball and goal both wrong
        (_state("DL", (C, M, FO)), true, False, "partial"),        # ball lost, goal right
        (_state("DL", "DR"), true, True, "wrong"),                 # both lost
        (_state("DL", (C, M, FO)), _state("DR", (C, M, FO)), True, "partial"),  # lost on the wrong side
        (_state("DL", (C, M, FO)), _state("DL", (C, M, FO)), False, "correct"),
        (_state((C, N), (C, F, FO)), true, True, "partial"),
    ]
    mapped, truth, begin, want = (list(x) for x in zip(*trace))
    assert [MAPPING_CLASSES[c] for c in mapping_class(mapped, truth)] == want
    got = count_mappings(mapped, truth, begin)
    assert got["per_frame"].tolist() == [3, 5, 2]
    assert got["per_state_step"].tolist() == [1, 3, 2]  # frames 1, 3, 5, 7, 8, 10
    # the error count is Table 1's '*' marks, row by row
    marks = [marked_labels(m, t)[2] for m, t in zip(mapped, truth)]
    assert marks == [0, 0, 1, 1, 5, 2, 5, 1, 0, 1]
    assert got["errors"] == sum(marks)
    assert marked_labels(mapped[7], truth[7])[0] == "(DL*,D)"


def test_real_run_exact_mapper_is_all_correct_and_seeded(q, tmp_path):
    a = table1(q, episodes=60, seed=3, out=str(tmp_path))
    assert a["attempts"] > 0 and a["frames"] > a["state_steps"] >= a["attempts"]
    for unit in ("per_frame", "per_state_step"):
        assert a["shares"][unit] == {"correct": 1.0, "partial": 0.0, "wrong": 0.0}
    b = table1(q, episodes=60, seed=3)
    assert (b["counts"], b["attempts"], b["shot"]["text"]) == (a["counts"], a["attempts"], a["shot"]["text"])
    assert table1(q, episodes=60, seed=3, fields=16)["attempts"] > 0  # refilled fields: more attempts than fields
    rows = a["shot"]["rows"]
    assert 0 < len(rows) <= 40 and rows[0]["state_step"] == 1 and all(r["errors"] == 0 for r in rows)
    assert "outcome: goal" in a["shot"]["text"]
    assert (tmp_path / "table1.csv").stat().st_size > 0 and (tmp_path / "table1_shot.txt").stat().st_size > 0


def test_paper_noise_gives_shares_strictly_inside(q):
    a = table1(q, episodes=80, seed=0, noise="paper")
    assert a["attempts"] > 0
    for unit in ("per_frame", "per_state_step"):
        shares = a["shares"][unit]
        assert all(0.0 < v < 1.0 for v in shares.values()), shares
        assert sum(shares.values()) == pytest.approx(1.0)
    assert sum(a["counts"]["per_frame"]) == a["frames"]
    b = table1(q, episodes=80, seed=0, noise="paper")
    assert b["counts"] == a["counts"] and b["shot"]["text"] == a["shot"]["text"]
    c = table1(q, episodes=80, seed=1, noise="paper")
    assert c["counts"] != a["counts"]


def test_cli_json_last_line_and_errors(q, tmp_path, capsys):
    from app.cli import main

    path = str(tmp_path / "q.npz")
    save_qtable(path, q)
    out = tmp_path / "out"
    argv = ["experiment", "table1", "--qtable", path, "--noise", "paper", "--episodes", "40", "--out", str(out),
            "--json"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    got = json.loads(text.strip().splitlines()[-1])
    assert set(got) == {"per_frame", "per_state_step", "frames", "attempts"}
    for unit in ("per_frame", "per_state_step"):
        assert set(got[unit]) == {"correct", "partial", "wrong"}
        assert sum(got[unit].values()) == pytest.approx(1.0)
    assert got["attempts"] >= 1 and got["frames"] >= got["attempts"]
    assert "66.7%" in text and "12.5%" in text  # the paper's figures beside ours
    assert (out / "table1.csv").exists() and (out / "table1_shot.txt").exists()

    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    for args in (["--qtable", str(bad)], ["--qtable", str(tmp_path / "missing.npz")], ["--qtable", str(tmp_path)],
                 [], ["--qtable", path, "--episodes", "0"]):
        assert main(["experiment", "table1", *args]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("lemsoccer experiment: error:") and len(err.splitlines()) == 1, err
