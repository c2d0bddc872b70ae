"""The report's score tables: the paper's Table 2 (metrics by condition), Table 4 (ablations)
and Table 5 (affine accuracy), from the metric rows and the affine-accuracy results.

Metric rows (``metrics/real_scores.json`` or a CSV with the same columns; the held-out
synthetic set's ``metrics/synthetic_scores.json`` adds ``path_error_px``): one row per
clip x method with ``clip, condition, method, valid, stability, distortion, cropping,
residual_shake_px``. Methods and conditions are always read from the data, so new
estimator variants appear in every table without code changes. A score read from strict
JSON as ``null`` is missing, like NaN.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

from pipeline.core import catalogue, tables
from pipeline.core.conditions import canonical_condition
from pipeline.reporting import paper_values
from pipeline.reporting.datasets import DATASET_LABELS, ordered_unique

# Table 2 / Table 4 metrics: key -> heading (arrows as in the paper; "-> 1": closer to 1 is better).
# The first four are the paper's; residual shake and the field's chained stability are ours
# (docs/metrics.md): the chained one is the definition the published numbers used.
METRICS = {"stability": "Stability ↑", "distortion": "Distortion → 1", "cropping": "Cropping ↑",
           "success_rate": "Success rate ↑", "residual_shake_px": "Residual shake px ↓",
           "stability_chained": "Stability, chained (the field's) ↑",
           "residual_shake_chained_px": "Residual shake, chained px ↓"}
#: The paper's Table 2 columns (its five weather conditions) and metrics.
PAPER_CONDITIONS = paper_values.TABLE2_CONDITIONS
PAPER_METRICS = paper_values.TABLE2_METRICS
# The held-out synthetic set also knows the true camera path.
SYNTHETIC_METRICS = {**METRICS, "path_error_px": "Camera-path error px ↓"}
#: Which value of each metric is best: the highest, the lowest, or the one closest to 1.
BEST_RULE = {"stability": "max", "distortion": "one", "cropping": "max", "success_rate": "max",
             "residual_shake_px": "min", "path_error_px": "min", "stability_chained": "max",
             "residual_shake_chained_px": "min"}


def condition_name(condition: str) -> str:
    """The vocabulary's name of a table column (:func:`pipeline.core.conditions.canonical_condition`:
    ``none`` and ``clean`` read as ``normal``, ``lowlight`` as ``night``); any other column
    name (the paper's own Table 5 columns) as it is."""
    try:
        return canonical_condition(condition)
    except ValueError:
        return condition


# --- loading ------------------------------------------------------------------------------


def _number(value: str):
    """CSV cell -> bool / int / float / str."""
    low = value.strip().lower()
    if low in ("true", "false"):
        return low == "true"
    for cast in (int, float):
        try:
            return cast(value)
        except ValueError:
            pass
    return value


def load_scores(path: str | os.PathLike) -> list[dict]:
    """Metric rows from a JSON list (``real_scores.json``) or a CSV with a header row."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no metric table at '{path}'")
    if path.suffix.lower() == ".csv":
        with path.open(newline="") as fh:
            return [{k: _number(v) for k, v in row.items()} for row in csv.DictReader(fh)]
    rows = json.loads(path.read_text())
    if not isinstance(rows, list):
        raise ValueError(f"'{path}' is not a list of metric rows")
    return rows


def methods_in(rows: Sequence[Mapping]) -> list[str]:
    """Methods of the metric rows, in order of first appearance (the run's order)."""
    return ordered_unique(str(r["method"]) for r in rows)


def conditions_in(rows: Sequence[Mapping]) -> list[str]:
    """Conditions of the metric rows, sorted (fog, night, normal, rain, snow as in the paper)."""
    return sorted({str(r["condition"]) for r in rows})


# --- Table 2 (metrics by condition) and Table 4 (ablations) -----------------------------


def _finite_mean(values: Iterable[float]) -> float:
    vals = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return sum(vals) / len(vals) if vals else float("nan")


def condition_means(rows: Sequence[Mapping]) -> dict[tuple[str, str], dict]:
    """``(method, condition) -> summary`` of :func:`pipeline.core.tables.condition_summary`, plus
    the mean ``path_error_px`` (over every row that has a finite one) when rows carry it."""
    out = {(s["method"], s["condition"]): s for s in tables.condition_summary(list(rows))
           if s["condition"] != "all"}
    if any("path_error_px" in r for r in rows):
        errors = defaultdict(list)
        for r in rows:
            errors[(r["method"], r["condition"])].append(r.get("path_error_px"))
        for key, summary in out.items():
            summary["path_error_px"] = _finite_mean(errors.get(key, []))
    return out


def condition_table(rows: Sequence[Mapping], metric: str, conditions: Sequence[str] | None = None) -> list[dict]:
    """One metric as a block of the paper's Table 2: a row per method, a column per condition.

    ``conditions`` are the columns (default: those of the data); a condition without clips
    is NaN. ``average`` is the mean of the condition columns that have a value (the paper's
    "Average": each condition weighs the same however many clips it has); metric means are
    over valid videos only, ``success_rate`` over all processed ones
    (:func:`tables.condition_summary`).

    Returns
    -------
    list of dict with keys ``method``, one per condition, ``average``.
    """
    if metric not in SYNTHETIC_METRICS:
        raise ValueError(f"unknown metric {metric!r}; choose one of {', '.join(SYNTHETIC_METRICS)}")
    means = condition_means(rows)
    conditions = conditions_in(rows) if conditions is None else list(conditions)
    out = []
    for method in methods_in(rows):
        entry = {"method": method}
        for c in conditions:
            s = means.get((method, c))
            entry[c] = float(s.get(metric, float("nan"))) if s is not None else float("nan")
        entry["average"] = _finite_mean(entry[c] for c in conditions)
        out.append(entry)
    return out


def table_conditions(rows: Sequence[Mapping]) -> list[str]:
    """Table 2's columns: the paper's five conditions, then any other condition of the data."""
    return [*PAPER_CONDITIONS, *(c for c in conditions_in(rows) if c not in PAPER_CONDITIONS)]


def table2(rows: Sequence[Mapping], metrics: Sequence[str] = tuple(METRICS),
           conditions: Sequence[str] | None = None) -> dict[str, list[dict]]:
    """Paper Table 2 on our clips: ``metric -> condition_table(rows, metric, conditions)``,
    by default over :func:`table_conditions` (the paper's five first, empty ones included)."""
    conditions = table_conditions(rows) if conditions is None else conditions
    return {m: condition_table(rows, m, conditions) for m in metrics}


def ablation_label(method: str) -> str:
    """The ablation table's label of a method or estimator name (the catalogue's; the name if unknown)."""
    return catalogue.label(method)


#: Our method -> the paper's Table 4 column it stands for.
PAPER_ABLATION_COLUMN = {method: column for column, (method, _) in paper_values.TABLE4_COLUMNS.items()}


def method_provenance(method: str) -> dict[str, str]:
    """What a method is made of, from the catalogue: ``motion`` (the estimator's label),
    ``smoothing``, ``trained_on`` (the Silver datasets of its networks, "–" when nothing is
    learned) and ``paper_column`` (the paper's Table 4 column it stands for, or "")."""
    spec = catalogue.METHODS.get(method)
    if spec is None:
        est = catalogue.ESTIMATORS.get(method)
        motion, smoothing = (method, "") if est is None else (method, catalogue.DEFAULT_SMOOTHER)
    elif spec.external:
        return {"motion": spec.label or method, "smoothing": "its own", "trained_on": "–",
                "paper_column": PAPER_ABLATION_COLUMN.get(method, "")}
    else:
        motion, smoothing = spec.motion, spec.smoothing
    est = catalogue.ESTIMATORS.get(motion)
    datasets = ordered_unique(d for c in (est.checkpoints if est else ()) for d in catalogue.CHECKPOINTS[c].datasets)
    return {"motion": catalogue.label(motion) if est else motion, "smoothing": smoothing,
            "trained_on": " + ".join(DATASET_LABELS.get(d, d) for d in datasets) or "–",
            "paper_column": PAPER_ABLATION_COLUMN.get(method, "")}


def ablation_table(rows: Sequence[Mapping], metrics: Sequence[str] = tuple(METRICS)) -> list[dict]:
    """Paper Table 4 on our clips: one row per method present, its condition-averaged metrics.

    Ablation rows come first in catalogue order (:func:`pipeline.core.catalogue.ablation_order`), then
    every other method in the order of the data. Values are the ``average`` column of
    :func:`condition_table`, so Table 4 and Table 2 agree. Each row says what the method is
    made of (:func:`method_provenance`: motion source, smoothing, training data, the
    paper's column).
    """
    present = methods_in(rows)
    ablations = catalogue.ablation_order()
    known = [m for m in ablations if m in present]
    order = known + [m for m in present if m not in ablations]
    averages = {metric: {r["method"]: r["average"] for r in condition_table(rows, metric)} for metric in metrics}
    videos = defaultdict(int)
    for r in rows:
        videos[r["method"]] += 1
    return [{"method": m, "variant": ablation_label(m), **method_provenance(m), "videos": videos[m],
             **{metric: averages[metric][m] for metric in metrics}} for m in order]


# --- Table 5 (affine accuracy) ------------------------------------------------------------


def load_affine(path: str | os.PathLike) -> dict:
    """Results of :func:`pipeline.evaluation.affine_benchmark.run` / ``accuracy`` written as JSON."""
    data = json.loads(Path(path).read_text())
    if not isinstance(data, dict):
        raise ValueError(f"'{path}' is not an affine-accuracy result")
    return data


def affine_tables(results: Mapping) -> list[dict]:
    """Paper Table 5 (affine accuracy) on our test beds: ``[{"bed", "title", "columns", "rows"}]``.

    Rows: one per method with the mean corner error (px) per condition and ``mean`` over
    all pairs; a condition without pairs is NaN. Columns are the vocabulary's names
    (:func:`condition_name`: results stored with ``none`` or ``lowlight`` read as ``normal``
    and ``night``).
    """
    out = []
    for bed, res in results.items():
        stored = list(res.get("conditions", []))
        conditions = [condition_name(c) for c in stored]  # results written before the vocabulary read too
        rows = []
        for method, m in res.get("methods", {}).items():
            per = m.get("per_condition", {})
            rows.append({"method": method,
                         **{c: float("nan") if per.get(s) is None else float(per[s]) for s, c in zip(stored, conditions)},
                         "mean": float("nan") if m.get("mean") is None else float(m["mean"])})
        out.append({"bed": bed, "title": res.get("title", bed), "columns": ["method", *conditions, "mean"],
                    "rows": rows})
    return out
