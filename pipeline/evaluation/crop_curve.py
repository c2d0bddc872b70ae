"""One clip's shake-vs-crop curve: residual shake of our stabilizer at several fixed crops,
with vid.stab's point (and our ``--crop auto`` choice) on the same axes.

The motion is estimated once, with the appearance cuts (one decode of the clip); each crop
is then planned over the whole clip (:func:`pipeline.stabilizer.plan.plan_stabilization`,
what ``--lookahead clip`` gives), warped and encoded, and every output, vid.stab's
included, is scored against the source in one pass of the field's metric
(:func:`pipeline.evaluation.metrics.score_many`: ``residual_shake_px`` and ``cropping``).
:func:`plot_crop_curve` draws the rows on a matplotlib ``Figure`` (no pyplot: no global
state, no display) and :func:`save_plot` writes it as a PNG.

A clip passes the stabilization bar when some point of our curve is at least as steady as
vid.stab at a cropping ratio no more than 0.02 below vid.stab's (:func:`passes_below`).

``synthstab crop-curve CLIP --json FILE`` keeps the points as strict JSON (:func:`write_json`);
the report plots the curve from ``metrics/crop_curve.json`` (:func:`read_json`) when it is there.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pipeline.core import tables, video_io
from pipeline.estimation.factory import DEFAULT_METHOD, make_estimator
from pipeline.estimation.protocol import estimate_motion
from pipeline.evaluation import baselines, metrics
from pipeline.stabilizer import warp
from pipeline.stabilizer.cuts import AppearanceMeter
from pipeline.stabilizer.plan import DEFAULT_MIN_CROP, DEFAULT_SMOOTHING, plan_stabilization

DEFAULT_CROPS = (1.0, 0.97, 0.94, 0.91, 0.88, 0.85, 0.82, 0.79)
#: Format tag of :func:`write_json`'s file.
JSON_FORMAT = "synthstab-crop-curve/1"
#: Number fields of a point (strict JSON writes a NaN as null; :func:`read_json` reads it back as NaN).
NUMBER_FIELDS = ("crop_used", "shake_px", "cropping", "stability")
#: How far below vid.stab's cropping ratio a point may be and still count (the bar).
CROP_MARGIN = 0.02


def _render(source: Path, output: Path, matrices: np.ndarray, info: video_io.VideoInfo, crf: int) -> None:
    with video_io.VideoWriter(output, fps=info.fps_fraction, width=info.width, height=info.height, crf=crf) as out:
        for i, frame in enumerate(video_io.iter_frames(source, max_frames=len(matrices))):
            out.write(warp.warp_frame(frame, matrices[i]))


def crop_curve(source: str | os.PathLike, work_dir: str | os.PathLike, *, crops: Sequence[float] = DEFAULT_CROPS,
               motion_method: str = DEFAULT_METHOD, smoothing: str = DEFAULT_SMOOTHING,
               min_crop: float = DEFAULT_MIN_CROP, include_auto: bool = True, include_vidstab: bool = True,
               crf: int = 18) -> list[dict]:
    """Residual shake and cropping of our stabilizer at each of ``crops`` (and ``auto``), and vid.stab's.

    Parameters
    ----------
    source : the clip (trim it first for a quick curve: :func:`pipeline.core.video_io.trim_video`).
    work_dir : where the stabilized outputs are written (kept; one mp4 per point).
    crops : fixed crop ratios in (0, 1].
    include_vidstab : add vid.stab's point (skipped when ffmpeg lacks vid.stab).

    Returns
    -------
    list of dict, one per point: ``method`` (``"ours"`` or ``"vidstab"``), ``crop`` (the
    ratio asked, ``"auto"`` for the automatic choice, NaN for vid.stab), ``crop_used``,
    ``shake_px`` (residual shake), ``cropping``, ``stability``, ``valid``.
    """
    source, work = Path(source), Path(work_dir)
    work.mkdir(parents=True, exist_ok=True)
    info = video_io.probe_video(source)
    estimator = make_estimator(motion_method)
    if getattr(estimator, "accepts_gray", False):
        frames = video_io.iter_gray_frames(source, max_side=estimator.max_side)
    else:
        frames = video_io.iter_frames(source)
    meter = AppearanceMeter()
    track = estimate_motion(meter.wrap(frames), estimator, frame_size=(info.width, info.height))
    similarity = meter.similarity[:max(track.n_frames - 1, 0)]
    points: list[tuple[str, object, float, Path]] = []
    asked: list[object] = [float(c) for c in crops] + (["auto"] if include_auto else [])
    for crop in asked:
        plan = plan_stabilization(track, smoothing=smoothing, crop=crop, min_crop=min_crop, similarity=similarity)
        label = "auto" if crop == "auto" else f"{float(crop):.3f}"
        out = work / f"{source.stem}.crop-{label}.mp4"
        _render(source, out, plan.matrices, info, crf)
        points.append(("ours", crop, plan.crop, out))
    if include_vidstab and baselines.has_vidstab():
        out = work / f"{source.stem}.vidstab.mp4"
        baselines.run_vidstab(source, out, crf=crf)
        points.append(("vidstab", float("nan"), float("nan"), out))
    streams = {str(i): video_io.iter_frames(p) for i, (_, _, _, p) in enumerate(points)}
    scores = metrics.score_many(video_io.iter_frames(source, max_frames=track.n_frames), streams)
    rows = []
    for i, (method, crop, used, _path) in enumerate(points):
        s = scores[str(i)]
        rows.append({"method": method, "crop": crop, "crop_used": used, "shake_px": s.residual_shake_px,
                     "cropping": s.cropping, "stability": s.stability, "valid": bool(s.valid)})
    return rows


def passes_below(rows: Sequence[dict], *, margin: float = CROP_MARGIN) -> bool | None:
    """Whether some point of ours is as steady as vid.stab's at a cropping ratio at least
    vid.stab's minus ``margin`` (None without a vid.stab point)."""
    base = [r for r in rows if r["method"] == "vidstab" and np.isfinite(r["shake_px"])]
    if not base:
        return None
    vs = base[0]
    return any(r["method"] == "ours" and r["shake_px"] <= vs["shake_px"] and r["cropping"] >= vs["cropping"] - margin
               for r in rows)


def plot_crop_curve(rows: Sequence[dict], *, title: str = ""):
    """A matplotlib Figure: residual shake (px) against cropping ratio, our fixed crops as a
    line, ``auto`` and vid.stab as marked points, and the bar (vid.stab's shake at its
    cropping minus :data:`CROP_MARGIN`) as a shaded region."""
    from matplotlib.figure import Figure  # lazy: only the plot needs matplotlib

    fig = Figure(figsize=(6.0, 4.0), dpi=110)
    ax = fig.add_subplot(1, 1, 1)
    ours = sorted((r for r in rows if r["method"] == "ours" and r["crop"] != "auto"), key=lambda r: r["cropping"])
    if ours:
        ax.plot([r["cropping"] for r in ours], [r["shake_px"] for r in ours], "o-", color="tab:blue",
                label="ours, fixed crop")
    for r in rows:
        if r["method"] == "ours" and r["crop"] == "auto":
            ax.plot([r["cropping"]], [r["shake_px"]], "*", ms=14, color="tab:blue",
                    label=f"ours, --crop auto ({r['crop_used']:.2f})")
        elif r["method"] == "vidstab":
            ax.plot([r["cropping"]], [r["shake_px"]], "s", ms=9, color="tab:red", label="vid.stab")
            ax.axvspan(r["cropping"] - CROP_MARGIN, 1.0, ymax=1.0, color="tab:green", alpha=0.08)
            ax.axhline(r["shake_px"], color="tab:red", lw=0.8, ls=":")
    ax.set_xlabel("cropping ratio (higher keeps more of the frame)")
    ax.set_ylabel("residual shake (px, lower is steadier)")
    ax.set_title(title or "residual shake vs crop")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return fig


def save_plot(fig, path: str | os.PathLike) -> Path:
    """Write a Figure as a PNG (through a temporary name, then renamed)."""
    from pipeline.core.atomic import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return Path(path)


def format_rows(rows: Sequence[dict]) -> str:
    """Markdown table of the curve's points."""
    lines = ["| method | crop asked | crop used | residual shake px | cropping | valid |", "|---|---|---|---|---|---|"]
    cell = tables.format_cell  # a score that could not be computed is "–", never "nan"
    for r in rows:
        asked = r["crop"] if isinstance(r["crop"], str) else ("" if not np.isfinite(r["crop"]) else f"{r['crop']:.2f}")
        used = "" if not np.isfinite(r["crop_used"]) else f"{r['crop_used']:.2f}"
        lines.append(f"| {r['method']} | {asked} | {used} | {cell(r['shake_px'])} | {cell(r['cropping'])} | "
                     f"{cell(bool(r['valid']))} |")
    return "\n".join(lines)


def write_json(path: str | os.PathLike, rows: Sequence[dict], *, clip: str, motion: str,
               frames: int | None = None) -> Path:
    """The curve as strict JSON (NaN is null), atomically: ``format``, ``clip``, ``motion``,
    ``frames`` (those scored), ``margin`` (:data:`CROP_MARGIN`), ``passes_below``
    (:func:`passes_below`) and ``rows`` (:func:`crop_curve`'s points). The report reads it."""
    from pipeline.core.atomic import atomic_write_json

    data = {"format": JSON_FORMAT, "clip": str(clip), "motion": str(motion), "frames": frames,
            "margin": CROP_MARGIN, "passes_below": passes_below(rows), "rows": [dict(r) for r in rows]}
    return atomic_write_json(path, data)


def read_json(path: str | os.PathLike) -> dict:
    """A file of :func:`write_json`, its nulls back as NaN (so :func:`plot_crop_curve` and
    :func:`passes_below` take its rows as they are). ValueError for any other file."""
    import json

    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"cannot read the crop curve '{path}': {err}") from None
    if not isinstance(data, dict) or data.get("format") != JSON_FORMAT or not isinstance(data.get("rows"), list):
        raise ValueError(f"'{path}' is not a crop curve (format {JSON_FORMAT}; synthstab crop-curve --json)")
    rows = []
    for r in data["rows"]:
        if not isinstance(r, dict) or r.get("method") not in ("ours", "vidstab"):
            raise ValueError(f"'{path}' has a point that is neither ours nor vid.stab's: {str(r)[:80]}")
        row = dict(r)
        for key in NUMBER_FIELDS:
            value = row.get(key)
            row[key] = float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else float("nan")
        crop = row.get("crop")
        row["crop"] = crop if crop == "auto" else (float(crop) if isinstance(crop, (int, float)) else float("nan"))
        row["valid"] = bool(row.get("valid"))
        rows.append(row)
    return {**data, "rows": rows}
