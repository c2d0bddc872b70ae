"""Table code shared by assets, notebooks and the benchmark (pure; unit-tested)."""

from __future__ import annotations

import math
import numbers
from collections import defaultdict

import numpy as np

METRIC_KEYS = ("stability", "residual_shake_px", "distortion", "cropping", "stability_chained",
               "residual_shake_chained_px")
#: The text of a missing value in every table (an en dash), never "None", "nan" or "NonexNone".
MISSING = "–"


def format_cell(value, digits: int = 3) -> str:
    """A table cell's text: None (strict JSON's null) and non-finite numbers are :data:`MISSING`,
    booleans yes / no, integers as they are, other reals with ``digits`` decimals (NumPy
    scalars included: a ``float32`` NaN is missing too, not "nan")."""
    if value is None:
        return MISSING
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        number = float(value)
        return f"{number:.{digits}f}" if math.isfinite(number) else MISSING
    return str(value)


def _cell(value) -> str:
    return format_cell(value)


def markdown_table(rows: list[dict], columns: list[str]) -> str:
    """A GitHub-flavoured Markdown table of ``rows`` restricted to ``columns``."""
    head = "| " + " | ".join(columns) + " |"
    rule = "|" + "|".join("---" for _ in columns) + "|"
    body = ["| " + " | ".join(_cell(r.get(c, "")) for c in columns) + " |" for r in rows]
    return "\n".join([head, rule, *body])


def text_table(head: list[str], rows: list[list[str]], *, markdown: bool = True) -> str:
    """Rows of cell texts under ``head``: Markdown, or plain columns padded to their width."""
    if markdown:
        return "\n".join(["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|",
                          *("| " + " | ".join(r) + " |" for r in rows)])
    widths = [max(len(x) for x in col) for col in zip(head, *rows)]
    return "\n".join("  ".join(x.ljust(w) for x, w in zip(r, widths)).rstrip() for r in [head, *rows])


def condition_summary(rows: list[dict]) -> list[dict]:
    """Per (method, condition) and per method over all clips: means of valid scores + success rate.

    Success rate = valid videos / processed videos, where valid means at least 80 % of
    each kind of metric fit succeeded and every reported score is finite
    (``metrics.scores_from_homographies``; the paper's wording is "processed, with a
    distortion <= 1", docs/metrics.md). Metric means are over valid videos only, so a
    failure cannot flatter them; a score that is None (strict JSON's null) or NaN is left out.
    """
    groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in rows:
        groups[(r["method"], r["condition"])].append(r)
        groups[(r["method"], "all")].append(r)
    out = []
    for (method, condition), members in sorted(groups.items(), key=lambda kv: (kv[0][0], kv[0][1] == "all", kv[0][1])):
        valid = [m for m in members if m.get("valid")]
        entry = {"method": method, "condition": condition, "videos": len(members),
                 "success_rate": len(valid) / len(members)}
        for key in METRIC_KEYS:
            vals = [float(m[key]) for m in valid if m.get(key) is not None and math.isfinite(float(m[key]))]
            entry[key] = sum(vals) / len(vals) if vals else float("nan")
        out.append(entry)
    return out
