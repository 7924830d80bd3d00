"""The one rule of paper 4.2 (core.learning.runner.action_ends), on arrays and on one field."""
import itertools

import numpy as np

from core.learning.runner import action_ends
from core.sim.world import GOAL, NONE, OUT


def test_action_ends_by_each_cause_and_agrees_on_scalars():
    cases = list(itertools.product([5, 6], [NONE, GOAL, OUT], [1, 49, 50], [10, 999, 1000]))
    s2, out, ap, tp = (np.array(c) for c in zip(*cases))
    ended, truncated = action_ends(s2, np.full(len(cases), 5), out, ap, tp, 1000, 50)
    for i, (new, o, a, t) in enumerate(cases):
        assert ended[i] == (new != 5 or o != NONE or t >= 1000 or a >= 50)
        assert truncated[i] == (o == NONE and t >= 1000)  # a goal or an out on the last primitive is not a timeout
        e, tr = action_ends(new, 5, o, a, t, 1000, 50)
        assert (bool(e), bool(tr)) == (bool(ended[i]), bool(truncated[i]))
    # the state changing is what usually ends an action; the same state with no cap keeps it going
    assert not action_ends(5, 5, NONE, 3, 3, 1000, 50)[0]
