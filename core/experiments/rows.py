"""The evaluation experiments' results: one flat row a condition, as CSV and as text.

A row (``summary_row``) is one CSV line: the condition's keys, our figures from the
evaluation summary (success, 95% CI, steps, outcomes), and the paper's figure beside
ours. ``write_csv`` writes rows, ``table_text`` formats them as a fixed-width table.
"""
from __future__ import annotations

import csv
import math
import os


def summary_row(summary: dict, **extra) -> dict:
    """The row of one condition: ``extra`` (its keys and the paper's figures), then ours."""
    lo, hi = summary["ci95"]
    row = dict(extra)
    row.update(success=summary["success_rate"], ci95_lo=lo, ci95_hi=hi, mean_steps=summary["mean_steps"],
               mean_time_steps=summary["mean_time_steps"], goals=summary["goals"], outs=summary["outs"],
               timeouts=summary["timeouts"], episodes=summary["episodes"])
    return row


def write_csv(path: str, rows: list[dict]) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    cols = list(dict.fromkeys(k for r in rows for k in r))
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({k: _fmt_csv(v) for k, v in r.items()})


def _fmt_csv(v):
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.6g}"
    return v


def fmt_pct(x):
    """A share as a percentage with one decimal; '-' for none or NaN."""
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f}%"


def fmt_num(x):
    """A number with one decimal; '-' for none or NaN."""
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.1f}"


def table_text(rows: list[dict], key_cols: list[str], paper_cols: list[tuple[str, str]] = ()) -> str:
    """A fixed-width table: key columns, ours (success, CI, steps), then the paper's columns."""
    head = key_cols + ["success", "95% CI", "steps", "time steps", "goal/out/timeout"] + [h for _, h in paper_cols]
    lines = []
    for r in rows:
        cells = [str(r[k]) for k in key_cols]
        cells += [fmt_pct(r["success"]), f"{fmt_pct(r['ci95_lo'])}-{fmt_pct(r['ci95_hi'])}", fmt_num(r["mean_steps"]),
                  fmt_num(r["mean_time_steps"]), f"{r['goals']}/{r['outs']}/{r['timeouts']}"]
        for k, _ in paper_cols:
            v = r.get(k)
            cells.append(fmt_pct(v) if "success" in k else fmt_num(v) if isinstance(v, float) else str(v or "-"))
        lines.append(cells)
    return fixed_width(head, lines)


def fixed_width(head: list[str], lines: list[list[str]]) -> str:
    """Rows of cells under a header, each column as wide as its widest cell, a dashed rule below the header."""
    widths = [max(len(h), *(len(c[i]) for c in lines)) for i, h in enumerate(head)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return "\n".join([fmt.format(*head), fmt.format(*("-" * w for w in widths))] + [fmt.format(*c) for c in lines])
