"""The state and action sets and the LEM start sets: what the page's heatmap and legend label."""
from __future__ import annotations

import numpy as np
from fastapi import APIRouter

from core.learning.lem import CURRICULA, SET_WORDS, state_sets
from core.spaces import states as S
from core.spaces.actions import ACTION_LABELS

from ..schemas import Spaces

router = APIRouter(prefix="/api", tags=["status"])

def spaces() -> dict:
    curricula = {}
    for name in CURRICULA:
        if name == "none":
            curricula[name] = []
            continue
        words = SET_WORDS.get(name, ())
        curricula[name] = [{"name": f"S{i + 1}",
                            "description": (words[i] if i < len(words) else "") + "; ball and goal both seen",
                            "states": np.flatnonzero(m).tolist()} for i, m in enumerate(state_sets(name))]
    return {"n_states": S.N_STATES, "ball": [S.ball_label(b) for b in range(S.N_BALL)],
            "goal": [S.goal_label(g) for g in range(S.N_GOAL)], "labels": list(S.LABELS),
            "actions": list(ACTION_LABELS), "curricula": curricula}


_SPACES = spaces()


@router.get("/spaces", response_model=Spaces)
async def get_spaces() -> dict:
    """The 11 ball and 29 goal sub-states (state = ball * 29 + goal), the 319 labels, the 9
    actions, and each curriculum's start sets S_1 .. S_m."""
    return _SPACES
