"""Statistics over seeds: mean, Student-t 95% confidence interval, std and median of every
result of each parameter point (the t distribution written out: no SciPy dependency).
"""
from __future__ import annotations

import csv
import functools
import io
import json
import math

import numpy as np

from core.experiments.sweep.registry import BASE_COLUMNS, CI_LEVEL, PARAM_PREFIX
from core.experiments.sweep.store import _cell
from core.files.atomic import atomic_write


# ------------------------------------------------------------------ statistics
def _betacf(a: float, b: float, x: float) -> float:
    """Continued fraction of the incomplete beta function (modified Lentz)."""
    tiny, qab, qap, qam = 1e-300, a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 500):
        m2 = 2 * m
        for num in (m * (b - m) * x / ((qam + m2) * (a + m2)), -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))):
            d = 1.0 + num * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + num / c
            c = c if abs(c) > tiny else tiny
            h *= d * c
        if abs(d * c - 1.0) < 1e-15:
            break
    return h


def _betainc(a: float, b: float, x: float) -> float:
    """Regularised incomplete beta I_x(a, b)."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    lbt = math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    if x < (a + 1.0) / (a + b + 2.0):
        return math.exp(lbt) * _betacf(a, b, x) / a
    return 1.0 - math.exp(lbt) * _betacf(b, a, 1.0 - x) / b


def t_cdf(t: float, df: float) -> float:
    """Student's t distribution function."""
    tail = 0.5 * _betainc(df / 2.0, 0.5, df / (df + t * t))
    return 1.0 - tail if t > 0 else tail


@functools.lru_cache(maxsize=256)
def t_quantile(p: float, df: int) -> float:
    """Quantile of Student's t (bisection on ``t_cdf``), e.g. t(0.975, 9) = 2.262."""
    if not 0.5 <= p < 1.0:
        raise ValueError("p must be in [0.5, 1)")
    lo, hi = 0.0, 1.0
    while t_cdf(hi, df) < p:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if t_cdf(mid, df) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-12 * max(1.0, hi):
            break
    return 0.5 * (lo + hi)


def mean_ci(values, level: float = CI_LEVEL) -> dict:
    """Mean with the t-based confidence interval, std and median over the finite values."""
    x = np.asarray([v for v in values if v is not None], dtype=float)
    x = x[np.isfinite(x)]
    n = len(x)
    if n == 0:
        return {"n": 0, "mean": math.nan, "ci95_low": math.nan, "ci95_high": math.nan, "std": math.nan,
                "median": math.nan}
    mean = float(x.mean())
    std = float(x.std(ddof=1)) if n > 1 else math.nan
    half = t_quantile(0.5 + level / 2.0, n - 1) * std / math.sqrt(n) if n > 1 else math.nan
    return {"n": n, "mean": mean, "ci95_low": mean - half, "ci95_high": mean + half, "std": std,
            "median": float(np.median(x))}


def result_columns(rows: list[dict]) -> list[str]:
    cols: dict[str, None] = {}
    for r in rows:
        for k in r:
            if k not in BASE_COLUMNS and not k.startswith(PARAM_PREFIX):
                cols[k] = None
    return list(cols)


def aggregate(rows: list[dict], swept: list[str]) -> list[dict]:
    """One record per (parameter point, result): the point's swept values, ``metric``,
    ``n`` (finite values), ``mean``, ``ci95_low``, ``ci95_high``, ``std``, ``median``."""
    ok = [r for r in rows if r.get("status") == "ok"]
    by_point: dict[str, list[dict]] = {}
    for r in ok:
        by_point.setdefault(r["config"], []).append(r)
    out = []
    for config, group in by_point.items():
        point = json.loads(config)
        head = {name: point.get(name[len(PARAM_PREFIX):]) for name in swept}
        for metric in result_columns(group):
            vals = [_float(r.get(metric)) for r in group]
            out.append({**head, "metric": metric, "seeds": len(group), **mean_ci(vals), "config": config})
    return out


def _float(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def write_aggregate(path: str, records: list[dict], swept: list[str]) -> None:
    cols = swept + ["metric", "seeds", "n", "mean", "ci95_low", "ci95_high", "std", "median", "config"]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for rec in records:
        w.writerow([_cell(rec.get(c, "")) for c in cols])
    atomic_write(path, (buf.getvalue()).encode())
