"""Least-squares fits of search time against depth k: linear (the paper's LEM, 5.1),
exponential (its Q-learning without LEM) and a power law (a diagnostic, not in the paper)."""
from __future__ import annotations

import numpy as np


def _fit_line(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    slope, intercept = np.polyfit(x, y, 1)
    pred = slope * x + intercept
    ss_res = float(np.sum((y - pred) ** 2))
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else 1.0
    return float(slope), float(intercept), r2


def fit_linear(k, y) -> dict | None:
    """Least-squares ``y = slope * k + intercept`` with R^2; None if < 2 points."""
    k, y = np.asarray(k, float), np.asarray(y, float)
    if len(k) < 2:
        return None
    slope, intercept, r2 = _fit_line(k, y)
    return {"slope": slope, "intercept": intercept, "r2": r2, "points": int(len(k))}


def fit_exponential(k, y) -> dict | None:
    """Least-squares ``log y = log_slope * k + log_intercept``; ``base = e^log_slope``.

    R^2 is that of the fit in log space.  None if fewer than 2 positive points.
    """
    k, y = np.asarray(k, float), np.asarray(y, float)
    keep = y > 0
    k, y = k[keep], y[keep]
    if len(k) < 2:
        return None
    slope, intercept, r2 = _fit_line(k, np.log(y))
    return {"log_slope": slope, "log_intercept": intercept, "base": float(np.exp(slope)),
            "r2": r2, "points": int(len(k))}


def fit_power(k, y) -> dict | None:
    """Diagnostic log-log fit ``y = coef * k^exponent`` (not in the paper); None if < 2 points."""
    k, y = np.asarray(k, float), np.asarray(y, float)
    keep = (y > 0) & (k > 0)
    if keep.sum() < 2:
        return None
    slope, intercept, r2 = _fit_line(np.log(k[keep]), np.log(y[keep]))
    return {"exponent": slope, "coef": float(np.exp(intercept)), "r2": r2, "points": int(keep.sum())}
