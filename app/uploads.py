"""Q-table uploads: the dashboard's ``PUT /api/qtable`` and the viser panel's upload read
the file through the one loader, core/files/qtable.py (``parse_qtable_bytes``): .npz, .csv
or .json, told apart by their first bytes, size-limited, an .npz read with
``allow_pickle=False`` after a look at its zip directory (a zip bomb is refused before
anything is unpacked), and validated (numeric, shape, finite, labels, version). Anything
else is refused with a ``ValueError`` that says what is wrong; the router turns it into a
400 and leaves the running table alone. The CLI's ``--qtable`` uses the same loader
(``load_qtable_any``), so a file the dashboard takes, the CLI takes, and the other way round.
"""
from __future__ import annotations

import numpy as np

from core.files.qtable import FORMATS, parse_qtable_bytes, sniff

__all__ = ["FORMATS", "parse_qtable", "sniff"]


def parse_qtable(data: bytes) -> np.ndarray:
    """A validated (319, 9) float table from the bytes of an .npz, .csv or .json upload."""
    return parse_qtable_bytes(data)
