import numpy as np
import pytest

from core.spaces import states as S


def test_319_states_round_trip():
    assert S.N_STATES == 319 == 11 * 29
    seen_labels = set()
    for s in range(S.N_STATES):
        b, g = S.decode(s)
        assert S.encode(b, g) == s
        lab = S.label(s)
        assert S.parse_label(lab) == s
        seen_labels.add(lab)
    assert len(seen_labels) == 319


def test_labels_follow_table1():
    s = S.encode(S.ball_substate(S.CENTRE, S.FAR), S.goal_substate(S.CENTRE, S.FAR, S.FRONT_ORIENTED))
    assert S.label(s) == "(C,F) (C,F,Fo)"
    s = S.encode(S.BALL_LOST_LEFT, S.goal_substate(S.RIGHT, S.MIDDLE, S.LEFT_ORIENTED))
    assert S.label(s) == "(DL,D) (R,M,Lo)"
    assert S.label(S.encode(S.BALL_LOST_RIGHT, S.GOAL_LOST_LEFT)) == "(DR,D) (DL,D,D)"


def test_visible_part_is_243_states():
    both = S.ball_visible(np.arange(319)) & S.goal_visible(np.arange(319))
    assert both.sum() == 27 * 9


@pytest.mark.parametrize("bad", [-1, 319, 1000])
def test_decode_rejects_out_of_range(bad):
    with pytest.raises(ValueError):
        S.decode(bad)


def test_parse_label_rejects_garbage():
    with pytest.raises(ValueError):
        S.parse_label("(X,Y) (C,F,Fo)")
