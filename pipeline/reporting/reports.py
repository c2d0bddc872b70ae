"""The report: paper tables, dataset statistics, trajectory plots and frame strips.

Everything the report notebooks show is computed here (pure, unit-tested); the notebooks
under ``notebooks/`` only call these functions, and :func:`run_notebook` executes one with
papermill and exports it to HTML with nbconvert.

Inputs (all files other assets write):

- metric rows (``metrics/real_scores.json`` of the ``metric_tables`` asset, or a CSV with
  the same columns): one row per clip x method with ``clip, condition, method, valid,
  stability, distortion, cropping, residual_shake_px``;
- the same rows for the held-out synthetic set (``metrics/synthetic_scores.json`` of the
  ``synthetic_metric_tables`` asset, next to the real ones), with ``path_error_px`` (the
  camera-path error against the true motion, :mod:`pipeline.evaluation.runner`);
- affine accuracy (``metrics/affine_accuracy.json``, :func:`pipeline.evaluation.affine_benchmark.run`);
- one clip's shake-vs-crop curve with vid.stab's point (``metrics/crop_curve.json``, written by
  ``synthstab crop-curve CLIP --json``: :func:`pipeline.evaluation.crop_curve.write_json`);
- a synthetic data root (``synthetic/<profile>/<key>/recipe.json``, ``frames.mp4``, ...);
- the stabilized folder (``stabilized/<clip>/<method>.transforms.csv`` and ``.mp4``) and
  the real clip index (``real_videos/index.json``).

Methods and conditions are always read from the data: new estimator variants appear in
every table without code changes.

Tables are numbered as in the paper: Table 1 dataset statistics, Table 2 metrics by
condition, Table 3 the Selfie Video dataset (no data here), Table 4 the ablations, Table 5
affine accuracy. Beside each table of ours, the paper's published values are a separate
block (:mod:`pipeline.reporting.paper_values`, each row citing its table and row); they are
never mixed into our rows. Score rows read from strict JSON have ``null`` for a score that
could not be computed; every table treats it as missing, like NaN.
"""

from __future__ import annotations

import csv
import html
import io
import json
import math
import os
import re
import sys
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np

from pipeline.core import catalogue, tables
from pipeline.core.layout import SAMPLE_VIDEOS, Layout, StabilizedFolder, SyntheticVideo
from pipeline.reporting import claims, paper_values
from pipeline.reporting.recording import PARAMS, trajectory_layers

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
#: What the report notebook writes beside its HTML: every table it shows, as JSON.
REPORT_TABLES = "report_tables.json"
DATASET_LABELS = {"vsnc35": "VSNC35Synth", "vsac65": "VSAC65Synth", "adverse_test": "adverse test (held out)"}
# Methods whose path is not the paper's envelope smoothing (nothing to show in a trajectory plot).
NOT_ENVELOPE = tuple(m.name for m in catalogue.METHODS.values() if m.smoothing != catalogue.DEFAULT_SMOOTHER)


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


def ordered_unique(values: Iterable[str]) -> list[str]:
    """Values in order of first appearance, without repeats."""
    return list(dict.fromkeys(values))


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


_DATASET_NAMES = {"vsnc35": "VSNC35Synth", "vsac65": "VSAC65Synth"}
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
            "trained_on": " + ".join(_DATASET_NAMES.get(d, d) for d in datasets) or "–",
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
    all pairs; a condition without pairs is NaN.
    """
    out = []
    for bed, res in results.items():
        conditions = list(res.get("conditions", []))
        rows = []
        for method, m in res.get("methods", {}).items():
            per = m.get("per_condition", {})
            rows.append({"method": method,
                         **{c: float("nan") if per.get(c) is None else float(per[c]) for c in conditions},
                         "mean": float("nan") if m.get("mean") is None else float(m["mean"])})
        out.append({"bed": bed, "title": res.get("title", bed), "columns": ["method", *conditions, "mean"],
                    "rows": rows})
    return out


# --- dataset statistics -------------------------------------------------------------------


def _condition_of(recipe: Mapping) -> str:
    """The evaluation label of a recipe dict (``SceneRecipe.condition`` owns the rule)."""
    from pipeline.silver.recipe import SceneRecipe

    try:
        return SceneRecipe.from_json(json.dumps(recipe)).condition
    except (TypeError, ValueError, KeyError):  # a recipe of another schema: the same rule on its fields
        if recipe.get("night"):
            return "night"
        weather = recipe.get("weather", "")
        return weather if weather in ("fog", "rain", "snow") else "normal"


def _count_text(counts: Mapping[str, int]) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))


def _size_text(rows: Iterable[Mapping]) -> str:
    """The distinct ``WxH`` of ``rows``; a row without a size (a clip that could not be read:
    its index row has ``width: null``) is "–", never "NonexNone"."""
    def one(r: Mapping) -> str:
        w, h = r.get("width"), r.get("height")
        return f"{w}x{h}" if isinstance(w, int) and isinstance(h, int) and w > 0 and h > 0 else tables.MISSING

    return ", ".join(ordered_unique(one(r) for r in rows)) or tables.MISSING


SAMPLE_LABEL = "synthetic sample clips"
REAL_LABEL = "real clips"


def _manifest_sources(folder: Path) -> dict[str, str]:
    """``file -> source`` of a clip folder's ``manifest.csv`` (empty when it has none)."""
    manifest = folder / "manifest.csv"
    if not manifest.is_file():
        return {}
    with manifest.open(newline="") as fh:
        return {row["file"]: (row.get("source") or "") for row in csv.DictReader(fh) if row.get("file")}


def is_sample_clip(path: str | os.PathLike) -> bool:
    """Whether a clip is one of our synthetic sample clips rather than real footage: it lies in
    the embedded sample folder (``assets/sample``), or its folder's manifest says it was made
    by ``synthstab sample``."""
    path = Path(path)
    try:
        if path.resolve().is_relative_to(SAMPLE_VIDEOS.resolve()):
            return True
    except OSError:
        pass
    return _manifest_sources(path.parent).get(path.name, "").strip().startswith("synthstab sample")


def clip_collection(real_index: str | os.PathLike | None) -> dict:
    """What the evaluated clips are (``real_videos/index.json``): ``label`` ("real clips",
    "synthetic sample clips", or a mix), ``clips``, ``synthetic`` (sample clips) and ``folder``."""
    clips = json.loads(Path(real_index).read_text()) if real_index and Path(real_index).is_file() else []
    sample = sum(bool(c.get("path")) and is_sample_clip(c["path"]) for c in clips)
    real = len(clips) - sample
    if not clips:
        label = "clips"
    elif sample == 0:
        label = REAL_LABEL
    elif real == 0:
        label = SAMPLE_LABEL
    else:
        label = f"clips ({real} real, {sample} synthetic sample)"
    folders = ordered_unique(str(Path(c["path"]).parent) for c in clips if c.get("path"))
    return {"label": label, "clips": len(clips), "synthetic": sample, "folder": ", ".join(folders)}


def dataset_statistics(synthetic_root: str | os.PathLike | None,
                       real_index: str | os.PathLike | None = None) -> list[dict]:
    """The paper's dataset table for the data on disk: one row per dataset.

    Synthetic datasets are the key prefixes of the folders under ``synthetic_root`` that
    hold a ``recipe.json`` (frames from the recipe; ``rendered`` counts ``frames.mp4``,
    ``with_gt`` counts ``gt_motion.npz``). The real clips (``real_videos/index.json``)
    add a row of their own, named by :func:`clip_collection` (synthetic sample clips are not
    called real).

    Returns
    -------
    list of dict with keys ``dataset, kind`` (``"silver"`` or ``"clips"``), ``videos, rendered,
    with_gt, avg_frames, total_frames, conditions, size``.
    """
    groups: dict[str, list[tuple[Path, dict]]] = defaultdict(list)
    root = Path(synthetic_root) if synthetic_root else None
    if root is not None and root.is_dir():
        for recipe_path in sorted(root.glob(f"*/{SyntheticVideo(root).recipe.name}")):
            prefix = recipe_path.parent.name.rpartition("-")[0] or recipe_path.parent.name
            groups[prefix].append((recipe_path.parent, json.loads(recipe_path.read_text())))
    rows = []
    order = [k for k in DATASET_LABELS if k in groups] + sorted(k for k in groups if k not in DATASET_LABELS)
    for name in order:
        members = groups[name]
        frames = [int(r.get("n_frames", 0)) for _, r in members]
        conditions: dict[str, int] = defaultdict(int)
        for _, r in members:
            conditions[_condition_of(r)] += 1
        rows.append({"dataset": DATASET_LABELS.get(name, name), "kind": "silver", "videos": len(members),
                     "rendered": sum(SyntheticVideo(d).frames.is_file() for d, _ in members),
                     "with_gt": sum(SyntheticVideo(d).gt_motion.is_file() for d, _ in members),
                     "avg_frames": sum(frames) / len(frames), "total_frames": sum(frames),
                     "conditions": _count_text(conditions), "size": _size_text(r for _, r in members)})
    if real_index is not None and Path(real_index).is_file():
        clips = json.loads(Path(real_index).read_text())
        if clips:
            # a clip that could not be read has no frame count: left out of the means, not a 0
            frames = [int(c["frames"]) for c in clips if isinstance(c.get("frames"), int) and c["frames"] > 0]
            conditions = defaultdict(int)
            for c in clips:
                conditions[str(c.get("condition", "normal"))] += 1
            rows.append({"dataset": clip_collection(real_index)["label"], "kind": "clips", "videos": len(clips),
                         "rendered": len(clips),
                         "with_gt": 0,
                         "avg_frames": sum(frames) / len(frames) if frames else None, "total_frames": sum(frames),
                         "conditions": _count_text(conditions), "size": _size_text(clips)})
    return rows


# --- trajectories and frames --------------------------------------------------------------


def read_transforms_csv(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """``raw``, ``smooth`` (N, 4) paths, ``cuts`` (N-1,) and, when the smoother made them,
    its ``upper`` / ``lower`` / ``average`` layers from a ``*.transforms.csv``."""
    with Path(path).open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise ValueError(f"'{path}' has no frames")
    names = ("tx", "ty", "theta", "log_s")
    raw = np.array([[float(r[f"raw_{n}"]) for n in names] for r in rows])
    smooth = np.array([[float(r[f"smooth_{n}"]) for n in names] for r in rows])
    cuts = np.array([r["pair_cut"] not in ("", "0") for r in rows[:-1]], dtype=bool)
    out = {"raw": raw, "smooth": smooth, "cuts": cuts}
    for layer in ("upper", "lower", "average"):
        if f"{layer}_tx" in rows[0]:
            out[layer] = np.array([[float(r[f"{layer}_{n}"]) for n in names] for r in rows])
    return out


def transforms_layers(transforms: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The layers to plot from :func:`read_transforms_csv`: the plan's own (nothing recomputed)."""
    return {k: v for k, v in transforms.items() if k in ("raw", "upper", "lower", "average", "smooth")}


def plot_layers(raw, smooth, cuts=None) -> dict[str, np.ndarray]:
    """Layers to plot: envelopes and their average only when they reproduce ``smooth``.

    A path smoothed by another smoother than the paper's (L1, Gaussian) would be shown
    with envelopes that played no part in it; those are dropped.
    """
    layers = trajectory_layers(raw, smooth, cuts)
    scale = max(float(np.abs(layers["smooth"]).max(initial=0.0)), 1e-9)
    if not np.allclose(layers.pop("recomputed"), layers["smooth"], rtol=1e-4, atol=1e-6 * scale):
        layers = {"raw": layers["raw"], "smooth": layers["smooth"]}
    return layers


def trajectory_figure(layers: Mapping[str, np.ndarray], title: str = ""):
    """A matplotlib Figure: one panel per parameter, every layer of :func:`plot_layers`."""
    from matplotlib.figure import Figure  # no pyplot: no global figure state in assets

    styles = {"raw": dict(color="0.35", lw=1.2), "upper": dict(color="tab:blue", lw=0.8, ls="--"),
              "lower": dict(color="tab:orange", lw=0.8, ls="--"), "average": dict(color="tab:purple", lw=1.0),
              "smooth": dict(color="tab:green", lw=2.0)}
    units = {"tx": "short sides", "ty": "short sides", "theta": "rad", "log_s": ""}
    fig = Figure(figsize=(10, 5.5), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True).ravel()
    for i, (ax, p) in enumerate(zip(axes, PARAMS)):
        for name, style in styles.items():
            if name in layers:
                ax.plot(np.asarray(layers[name])[:, i], label=name, **style)
        ax.set_title(p, fontsize=10)
        ax.set_ylabel(units[p], fontsize=8)
        ax.tick_params(labelsize=8)
        ax.grid(alpha=0.3)
    for ax in axes[2:]:
        ax.set_xlabel("frame", fontsize=8)
    axes[0].legend(fontsize=7, ncol=len(layers))
    if title:
        fig.suptitle(title, fontsize=11)
    return fig


def figure_png(fig, *, dpi: int = 90) -> bytes:
    """PNG bytes of a matplotlib figure."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def frame_strip(input_video: str | os.PathLike, output_video: str | os.PathLike, *, n: int = 4,
                width: int = 200) -> np.ndarray:
    """Before (top row) / after (bottom row) frames at ``n`` evenly spaced times, BGR uint8.

    Frames are scaled to ``width`` pixels wide; both videos are decoded once, streaming.
    """
    import cv2

    from pipeline.core import video_io

    total = min(video_io.probe_video(input_video).frame_count, video_io.probe_video(output_video).frame_count)
    if total <= 0:
        total = video_io.count_frames(input_video)
    picks = set(np.linspace(0, max(total - 1, 0), max(1, n)).round().astype(int).tolist())

    def grab(path) -> list[np.ndarray]:
        out = []
        for i, frame in enumerate(video_io.iter_frames(path, max_frames=max(picks) + 1)):
            if i in picks:
                h, w = frame.shape[:2]
                out.append(cv2.resize(frame, (width, max(2, round(h * width / w))), interpolation=cv2.INTER_AREA))
        return out

    rows = [grab(input_video), grab(output_video)]
    k = min(len(rows[0]), len(rows[1]))
    if k == 0:
        raise ValueError(f"no frames decoded from '{input_video}' or '{output_video}'")
    gap = 4
    lines = []
    for label, frames in zip(("input", "output"), rows):
        h = max(f.shape[0] for f in frames[:k])
        tiles = [cv2.copyMakeBorder(f, 0, h - f.shape[0], 0, gap, cv2.BORDER_CONSTANT, value=(255, 255, 255))
                 for f in frames[:k]]
        line = np.hstack(tiles)[:, :-gap].copy()
        cv2.putText(line, label, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(line, label, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
        lines.append(line)
    width_px = max(line.shape[1] for line in lines)
    lines = [cv2.copyMakeBorder(line, 0, 0, 0, width_px - line.shape[1], cv2.BORDER_CONSTANT, value=(255, 255, 255))
             for line in lines]
    spacer = np.full((gap, width_px, 3), 255, np.uint8)
    return np.vstack([lines[0], spacer, lines[1]])


def image_png(image_bgr: np.ndarray) -> bytes:
    """PNG bytes of a BGR image."""
    import cv2

    ok, buf = cv2.imencode(".png", image_bgr)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def pick_clips(rows: Sequence[Mapping], n: int = 3) -> list[str]:
    """Up to ``n`` clips for the plots: one per condition in turn (covering conditions first)."""
    by_condition: dict[str, list[str]] = defaultdict(list)
    for r in rows:
        if r["clip"] not in by_condition[r["condition"]]:
            by_condition[r["condition"]].append(r["clip"])
    picked: list[str] = []
    queues = [list(by_condition[c]) for c in sorted(by_condition)]
    while len(picked) < n and any(queues):
        for q in queues:
            if q and len(picked) < n:
                picked.append(q.pop(0))
    return picked


def pick_method(methods: Sequence[str]) -> str | None:
    """The method to plot: a learned one (``learned``, ``learned-paper``), else the default
    ``klt``, else the first one smoothed with the paper's envelopes."""
    for preferred in ("learned", "learned-paper", "klt"):
        if preferred in methods:
            return preferred
    return next((m for m in methods if m not in NOT_ENVELOPE), None)


def clip_views(rows: Sequence[Mapping], stabilized_root: str | os.PathLike,
               real_index: str | os.PathLike | None = None, *, n_clips: int = 3) -> list[dict]:
    """What to plot per picked clip: ``clip, condition, method, transforms, input, output``.

    ``input`` is the trimmed ``input.mp4`` the asset stabilized when present, else the clip
    from the real index; paths that do not exist are ``None``. Clips without a
    transforms file for the chosen method are left out.
    """
    root = Path(stabilized_root)
    sources = {}
    if real_index is not None and Path(real_index).is_file():
        sources = {c["key"]: c.get("path") for c in json.loads(Path(real_index).read_text())}
    conditions = {r["clip"]: r["condition"] for r in rows}
    out = []
    for clip in pick_clips(rows, n_clips):
        methods = [str(r["method"]) for r in rows if r["clip"] == clip]
        files = StabilizedFolder(root / clip)
        available = [m for m in methods if files.transforms(m).is_file()]
        method = pick_method(available)
        if method is None:
            continue
        trimmed = files.trimmed_input
        source = trimmed if trimmed.is_file() else (Path(sources[clip]) if sources.get(clip) else None)
        output = files.video(method)
        out.append({"clip": clip, "condition": conditions[clip], "method": method,
                    "transforms": files.transforms(method),
                    "input": source if source is not None and source.is_file() else None,
                    "output": output if output.is_file() else None})
    return out


# --- rendering ----------------------------------------------------------------------------


def _fmt(value, digits: int = 3) -> str:
    """A table cell's text (:func:`pipeline.core.tables.format_cell`: None and NaN are "–")."""
    return tables.format_cell(value, digits)


def html_table(rows: Sequence[Mapping], columns: Sequence[str], *, headers: Mapping[str, str] | None = None,
               digits: int = 3, best: Mapping[str, str] | None = None) -> str:
    """An HTML table of ``rows``; ``best`` maps a column to ``"max"``, ``"min"`` or ``"one"``
    (closest to 1) and puts its best finite value in bold."""
    headers = headers or {}
    winners: dict[str, float] = {}
    for col, rule in (best or {}).items():
        vals = [float(r[col]) for r in rows if isinstance(r.get(col), (int, float)) and math.isfinite(float(r[col]))]
        if vals:
            key = {"max": lambda v: -v, "min": lambda v: v, "one": lambda v: abs(v - 1.0)}[rule]
            winners[col] = min(vals, key=key)
    head = "".join(f"<th>{html.escape(headers.get(c, c))}</th>" for c in columns)
    body = []
    for r in rows:
        cells = []
        for c in columns:
            text = html.escape(_fmt(r.get(c, ""), digits))
            v = r.get(c)
            if c in winners and isinstance(v, (int, float)) and not isinstance(v, bool) and float(v) == winners[c]:
                text = f"<b>{text}</b>"
            cells.append(f"<td>{text}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


BEST_RULE = {"stability": "max", "distortion": "one", "cropping": "max", "success_rate": "max",
             "residual_shake_px": "min", "path_error_px": "min", "stability_chained": "max",
             "residual_shake_chained_px": "min"}


def synthetic_scores_beside(scores_path: str | os.PathLike | None) -> Path | None:
    """``synthetic_scores.json`` next to the real metric rows (where the assets write both)."""
    return Path(scores_path).with_name(Layout(Path()).metrics("synthetic_scores").name) if scores_path else None


def crop_curve_beside(scores_path: str | os.PathLike | None) -> Path | None:
    """``crop_curve.json`` next to the real metric rows (the storage layout's ``metrics/``)."""
    return Path(scores_path).with_name(Layout(Path()).metrics("crop_curve").name) if scores_path else None


def load_crop_curve(path: str | os.PathLike | None) -> dict | None:
    """The shake-vs-crop curve of :func:`pipeline.evaluation.crop_curve.write_json` (None when
    there is no such file; ValueError for a file that is not one)."""
    if not path or not Path(path).is_file():
        return None
    from pipeline.evaluation import crop_curve  # lazy: the estimators behind it are not needed for a table

    return crop_curve.read_json(path)


#: Columns of the crop curve's table in the report.
CROP_CURVE_COLUMNS = ["method", "crop", "crop_used", "shake_px", "cropping", "stability", "valid"]
CROP_CURVE_HEADERS = {"crop": "crop asked", "crop_used": "crop used", "shake_px": "Residual shake px ↓",
                      "cropping": "Cropping ↑", "stability": "Stability ↑"}


def crop_curve_png(curve: Mapping, *, dpi: int = 90) -> bytes:
    """The curve of :func:`load_crop_curve` as a PNG (:func:`pipeline.evaluation.crop_curve.plot_crop_curve`:
    our fixed crops as a line, ``auto`` and vid.stab as marked points)."""
    from pipeline.evaluation import crop_curve

    title = f"{curve.get('clip', '')} — residual shake vs crop ({curve.get('motion', '')})"
    return figure_png(crop_curve.plot_crop_curve(curve["rows"], title=title), dpi=dpi)


def notebook_parameters(layout: Layout, profile: str) -> dict[str, str]:
    """The report notebook's parameters (absolute paths) for a storage layout and Silver profile."""
    return {"scores_path": str(layout.metrics("real_scores")), "affine_path": str(layout.metrics("affine_accuracy")),
            "synthetic_root": str(layout.synthetic_root(profile)), "stabilized_root": str(layout.stabilized_root),
            "real_index_path": str(layout.real_index), "output_dir": str(layout.reports),
            "synthetic_scores_path": str(layout.metrics("synthetic_scores")),
            "crop_curve_path": str(layout.metrics("crop_curve")), "models_path": str(layout.models(profile))}


#: The command that fills each table of the report when its input is missing.
FILL_COMMANDS = {
    "table2": "make demo (the sample clips) or ./scripts/materialize_real.sh (every clip of "
              "SYNTHSTAB_REAL_VIDEOS), then make report",
    "table4": "make train, then ./scripts/materialize_real.sh and make report (the ablations need "
              "their trained networks; missing ones are skipped)",
    "table5": "make report AFFINE=1 (materializes affine_accuracy)",
    "table1": "make synthetic (the Silver datasets; the real clips come from the real_videos asset)",
    "synthetic": "make synthetic, then make evaluate",
    "table3": "none: the Selfie Video dataset is not part of this project's data",
    "crop_curve": "synthstab crop-curve CLIP.mp4 --json data/metrics/crop_curve.json (one clip at fixed crops, "
                  "--crop auto and vid.stab; minutes on a CPU), then make report",
}
SELFIE_NOTE = ("The paper's Table 3 scores the Selfie Video dataset (Yu et al. 2018). This project has no "
               "selfie footage, so there are no numbers of ours; the paper's values are shown for reference.")


def empty_tables(tables_dict: Mapping) -> list[dict]:
    """Which of the report's tables have no numbers of ours, why, and the command that fills them."""
    out = []

    def add(key: str, title: str, why: str) -> None:
        out.append({"table": title, "why": why, "command": FILL_COMMANDS[key]})

    if not tables_dict.get("table2"):
        add("table2", "Table 2 (metrics by condition)", "no metric rows (metrics/real_scores.json)")
    else:
        missing = [c for c in PAPER_CONDITIONS if c not in tables_dict.get("conditions", [])]
        if missing:
            out.append({"table": "Table 2 columns " + ", ".join(missing), "why": "no clip of that condition",
                        "command": "add clips of that condition to the clip folder (manifest.csv), then "
                                   + FILL_COMMANDS["table2"]})
    ablations = [r for r in tables_dict.get("table4") or [] if r.get("paper_column")]
    if not ablations:
        add("table4", "Table 4 (ablations)", "no ablation method in the metric rows")
    if not tables_dict.get("table5"):
        add("table5", "Table 5 (affine accuracy)", "no metrics/affine_accuracy.json")
    if not any(r.get("kind") == "silver" for r in tables_dict.get("table1") or []):
        add("table1", "Table 1 (datasets), synthetic rows", "no Silver dataset on disk")
    if not tables_dict.get("synthetic_table2"):
        add("synthetic", "Held-out synthetic set", "no metrics/synthetic_scores.json")
    if not tables_dict.get("crop_curve"):
        add("crop_curve", "Shake-vs-crop curve", tables_dict.get("crop_curve_error") or "no metrics/crop_curve.json")
    add("table3", "Table 3 (Selfie Video)", "no selfie data")
    return out


def profile_of(synthetic_root: str | os.PathLike | None) -> str | None:
    """The Silver profile of a synthetic data root (``synthetic/<profile>``), or ``None``."""
    from pipeline.silver.datasets import PROFILES

    name = Path(synthetic_root).name if synthetic_root else ""
    return name if name in PROFILES else None


def report_tables(scores_path: str | os.PathLike | None, affine_path: str | os.PathLike | None = None,
                  synthetic_root: str | os.PathLike | None = None,
                  real_index: str | os.PathLike | None = None,
                  synthetic_scores_path: str | os.PathLike | None = None,
                  crop_curve_path: str | os.PathLike | None = None,
                  models_path: str | os.PathLike | None = None) -> dict:
    """Every table of the report, machine-readable, numbered as in the paper (inputs that are
    missing give ``None``). Write it with ``atomic_write_json`` (strict JSON: NaN is null).

    ``synthetic_scores_path`` defaults to :func:`synthetic_scores_beside` ``(scores_path)``,
    ``crop_curve_path`` to :func:`crop_curve_beside` ``(scores_path)``. ``models_path``: the
    profile's trained checkpoints (``Layout.models``), whose schedule the claims' scale names
    when the affine results do not record one (:func:`claims_schedule`).

    Returns
    -------
    dict with keys

    - ``collection``: :func:`clip_collection` (what the evaluated clips are);
    - ``methods``, ``conditions`` (of the data), ``table2_conditions`` (the columns: the
      paper's five first);
    - ``table2``: metric -> rows (ours, :func:`table2`); ``table2_paper``: the paper's;
    - ``table4``: ablations and every other method (:func:`ablation_table`);
      ``table4_paper``: the paper's;
    - ``table5``: affine accuracy per test bed (:func:`affine_tables`); ``table5_paper``;
    - ``table1``: dataset statistics (:func:`dataset_statistics`); ``table1_paper``,
      ``synthetic_datasets_paper``;
    - ``table3``: ``None`` (no selfie data), ``table3_note``, ``table3_paper``;
    - ``synthetic_conditions``, ``synthetic_table2`` (camera-path error included) and
      ``synthetic_table4`` for the held-out synthetic set;
    - ``crop_curve``: one clip's shake-vs-crop curve (:func:`load_crop_curve`) or ``None``, and
      ``crop_curve_error`` (why a file that is there could not be read, else ``None``);
    - ``empty``: :func:`empty_tables`;
    - ``claims``: the paper's five claims, each with its verdict on these tables
      (:func:`pipeline.reporting.claims.paper_claims`; the scale's Silver profile is
      :func:`claims_profile`'s).
    """
    rows = load_scores(scores_path) if scores_path and Path(scores_path).is_file() else None
    affine = load_affine(affine_path) if affine_path and Path(affine_path).is_file() else None
    synthetic_path = Path(synthetic_scores_path) if synthetic_scores_path else synthetic_scores_beside(scores_path)
    synthetic = load_scores(synthetic_path) if synthetic_path and synthetic_path.is_file() else None
    curve, curve_error = None, None
    try:  # a broken curve file empties its section; the rest of the report still renders
        curve = load_crop_curve(crop_curve_path or crop_curve_beside(scores_path))
    except ValueError as err:
        curve_error = str(err)
    out = {
        "collection": clip_collection(real_index),
        "methods": methods_in(rows) if rows else [],
        "conditions": conditions_in(rows) if rows else [],
        "table2_conditions": table_conditions(rows) if rows else list(PAPER_CONDITIONS),
        "table2": table2(rows) if rows else None,
        "table2_paper": paper_values.table2(),
        "table4": ablation_table(rows) if rows else None,
        "table4_paper": paper_values.table4(),
        "table5": affine_tables(affine) if affine else None,
        "table5_paper": paper_values.table5(),
        "table1": dataset_statistics(synthetic_root, real_index),
        "table1_paper": paper_values.table1(),
        "synthetic_datasets_paper": paper_values.SYNTHETIC_DATASETS,
        "table3": None,
        "table3_note": SELFIE_NOTE,
        "table3_paper": paper_values.table3(),
        "synthetic_conditions": conditions_in(synthetic) if synthetic else [],
        "synthetic_table2": table2(synthetic, tuple(SYNTHETIC_METRICS), conditions_in(synthetic)) if synthetic else None,
        "synthetic_table4": ablation_table(synthetic, tuple(SYNTHETIC_METRICS)) if synthetic else None,
        "crop_curve": curve,
        "crop_curve_error": curve_error,
    }
    out["empty"] = empty_tables(out)
    profile, known_from = claims_profile(affine, synthetic_root)
    out["claims"] = claims.paper_claims(out, profile=profile, profile_known_from=known_from,
                                        schedule=claims_schedule(affine, models_path))
    return out


def claims_profile(affine: Mapping | None, synthetic_root: str | os.PathLike | None) -> tuple[str | None, str]:
    """``(profile, how it is known)`` for the claims' scale: the ``profile`` the affine-accuracy
    results record (every test bed the same), else the Silver profile of the report's synthetic
    data root (:func:`profile_of`), else ``(None, "")``."""
    recorded = _recorded_once(affine, lambda bed: bed.get("profile"))
    if recorded is not None:
        return recorded, "recorded in metrics/affine_accuracy.json"
    profile = profile_of(synthetic_root)
    if profile is None:
        return None, ""
    return profile, (f"from the report's synthetic data root synthetic/{profile}; the metric files do not "
                     "record their profile")


def claims_schedule(affine: Mapping | None, models_path: str | os.PathLike | None = None) -> str | None:
    """The training schedule of the paper's networks that the affine-accuracy results record
    (the same on every test bed), else the one their finished checkpoints under
    ``models_path`` were trained with (what the evaluation loads when they are finished),
    else ``None``."""
    recorded = _recorded_once(affine, lambda bed: (bed.get("schedules") or {}).get(claims.COMPLETE))
    if recorded is not None or not models_path or not Path(models_path).is_dir():
        return recorded
    from pipeline.evaluation import weight_sources  # reads checkpoints (torch)

    if weight_sources.unfinished(claims.COMPLETE, models_path) is not None:
        return None
    schedule = weight_sources.training_schedule(claims.COMPLETE, models_path)
    return None if schedule == "mixed" else schedule


def _recorded_once(affine: Mapping | None, pick) -> str | None:
    """The one value ``pick(bed)`` gives on every test bed of the affine-accuracy results that
    records one, else ``None`` (none recorded, or beds that disagree)."""
    recorded = {str(v) for v in (pick(bed) for bed in (affine or {}).values() if isinstance(bed, Mapping)) if v}
    return recorded.pop() if len(recorded) == 1 else None


def preview_markdown(tables_dict: Mapping) -> str:
    """A short Markdown preview of :func:`report_tables` (for asset metadata)."""
    parts = []
    label = (tables_dict.get("collection") or {}).get("label", "clips")
    if tables_dict.get("table4"):
        parts.append(f"**Methods on the {label} (condition-averaged)**\n\n" + tables.markdown_table(
            tables_dict["table4"], ["method", "variant", "trained_on", "videos", "stability", "distortion", "cropping",
                                    "success_rate"]))
    if tables_dict.get("table2"):
        conds = list(tables_dict.get("table2_conditions", []))
        parts.append(f"**Stability by condition ({label})**\n\n" + tables.markdown_table(
            tables_dict["table2"]["stability"], ["method", *conds, "average"]))
    if tables_dict.get("synthetic_table2"):
        conds = list(tables_dict.get("synthetic_conditions", []))
        parts.append("**Held-out synthetic set: camera-path error (px) by condition**\n\n" + tables.markdown_table(
            tables_dict["synthetic_table2"]["path_error_px"], ["method", *conds, "average"]))
    if tables_dict.get("table1"):
        parts.append("**Datasets**\n\n" + tables.markdown_table(
            tables_dict["table1"], ["dataset", "videos", "avg_frames", "total_frames", "conditions"]))
    if tables_dict.get("claims"):
        parts.append("**The paper's claims**\n\n" + tables.markdown_table(
            [{"claim": c["claim"], "verdict": c["verdict"]} for c in tables_dict["claims"]["claims"]],
            ["claim", "verdict"]))
    if tables_dict.get("empty"):
        parts.append("**Empty tables**\n\n" + tables.markdown_table(tables_dict["empty"], ["table", "why", "command"]))
    return "\n\n".join(parts) or "(no inputs found)"


# --- executing notebooks ------------------------------------------------------------------


def kernel_manager_class():
    """A jupyter kernel manager that always starts ``sys.executable`` (this interpreter).

    A ``python3`` kernelspec found first on the Jupyter path (a user's, the system's) could
    point at another Python without this project installed; pinning the interpreter makes
    the report run in the same environment as the pipeline, from any shell.
    """
    from jupyter_client import AsyncKernelManager
    from jupyter_client.kernelspec import KernelSpec

    class VenvKernelManager(AsyncKernelManager):
        @property
        def kernel_spec(self):
            return KernelSpec(argv=[sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
                              display_name=f"Python ({sys.prefix})", language="python")

    return VenvKernelManager


_REMOTE_SCRIPT = re.compile(r"<script\b[^>]*\bsrc=[\"']https?://[^>]*>\s*</script>", re.IGNORECASE)
_REMOTE_LINK = re.compile(r"<link\b[^>]*\bhref=[\"']https?://[^>]*>", re.IGNORECASE)


def offline_html(body: str) -> str:
    """The exported HTML without the scripts and style sheets nbconvert's template loads from
    the network (require.js and MathJax from a CDN): the report has no widgets and no
    mathematics, and it must open offline and fetch nothing."""
    return _REMOTE_LINK.sub("", _REMOTE_SCRIPT.sub("", body))


def run_notebook(notebook: str | os.PathLike, out_dir: str | os.PathLike, parameters: Mapping[str, object], *,
                 name: str | None = None, timeout_s: int = 1800) -> tuple[Path, Path]:
    """Execute a jupytext ``.py`` notebook with papermill and export it to HTML.

    Parameters
    ----------
    notebook : a jupytext percent-format notebook with a cell tagged ``parameters``.
    out_dir : where ``<name>.ipynb`` and ``<name>.html`` go (created).
    parameters : injected by papermill (paths only, by convention; make them absolute:
        the kernel runs in this process's working directory, which papermill's ``cwd``
        would change for the whole process).
    name : output base name (default: the notebook's stem).
    timeout_s : per-cell limit.

    Returns
    -------
    (ipynb path, html path), both written atomically. A failing cell raises
    ``papermill.PapermillExecutionError``; the executed notebook with the traceback is then
    kept as ``<name>.failed.ipynb`` for inspection.
    """
    import jupytext
    import nbformat
    import papermill
    from nbconvert import HTMLExporter

    from pipeline.core.atomic import atomic_write_text, temp_path

    notebook, out_dir = Path(notebook), Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    name = name or notebook.stem
    nb = jupytext.read(notebook)
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    partial = temp_path(out_dir / f"{name}.ipynb")
    try:
        executed = papermill.execute_notebook(
            nb, str(partial), parameters=dict(parameters), kernel_name="python3", language="python",
            progress_bar=False, execution_timeout=timeout_s,
            kernel_manager_class=kernel_manager_class())
    except BaseException:
        if partial.is_file():
            os.replace(partial, out_dir / f"{name}.failed.ipynb")
        raise
    ipynb = out_dir / f"{name}.ipynb"
    os.replace(partial, ipynb)
    exporter = HTMLExporter(exclude_input=True, exclude_input_prompt=True, exclude_output_prompt=True)
    body, _ = exporter.from_notebook_node(nbformat.from_dict(executed))
    html_path = atomic_write_text(out_dir / f"{name}.html", offline_html(body))
    return ipynb, html_path
