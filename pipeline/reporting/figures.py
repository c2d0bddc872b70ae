"""The report's figures: trajectory plots, before/after frame strips and the shake-vs-crop curve.

Trajectories are read from a stabilization's ``*.transforms.csv`` (the plan's own paths and
its smoother's layers, nothing recomputed); frames from the trimmed input and the output
of the stabilized folder (``stabilized/<clip>/``).
"""

from __future__ import annotations

import csv
import io
import json
import os
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from pipeline.core import catalogue
from pipeline.core.layout import StabilizedFolder
from pipeline.reporting.recording import PARAMS

# Methods whose path is not the paper's envelope smoothing (nothing to show in a trajectory plot).
NOT_ENVELOPE = tuple(m.name for m in catalogue.METHODS.values() if m.smoothing != catalogue.DEFAULT_SMOOTHER)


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


def trajectory_figure(layers: Mapping[str, np.ndarray], title: str = ""):
    """A matplotlib Figure: one panel per parameter, every layer given (:func:`transforms_layers`)."""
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
                width: int = 200, more: Mapping[str, str | os.PathLike] | None = None,
                output_label: str = "output") -> np.ndarray:
    """Before (top row) / after (next row) frames at ``n`` evenly spaced times, BGR uint8;
    ``more`` adds a row per labelled video (e.g. the full-frame output, vid.stab's).

    Frames are scaled to ``width`` pixels wide; each video is decoded once, streaming.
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

    labels = ["input", output_label, *(more or {})]
    rows = [grab(input_video), grab(output_video), *(grab(p) for p in (more or {}).values())]
    k = min(len(r) for r in rows)
    if k == 0:
        raise ValueError(f"no frames decoded from '{input_video}' or '{output_video}'")
    gap = 4
    lines = []
    for label, frames in zip(labels, rows):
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
    return np.vstack([part for line in lines for part in (line, spacer)][:-1])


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
    """The method to plot: ours or another learned one (``learned``, ``learned-paper``), else
    ``klt``, else the first cropped one smoothed with the paper's envelopes (a full-frame
    output is shown beside it, :func:`clip_views`)."""
    from pipeline.core import catalogue

    for preferred in ("ours", "learned", "learned-paper", "paper", "klt"):
        if preferred in methods:
            return preferred
    full = {name for name, m in catalogue.METHODS.items() if m.fill != "none"}
    return next((m for m in methods if m not in NOT_ENVELOPE and m not in full), None)


def clip_views(rows: Sequence[Mapping], stabilized_root: str | os.PathLike,
               real_index: str | os.PathLike | None = None, *, n_clips: int = 3) -> list[dict]:
    """What to plot per picked clip: ``clip, condition, method, transforms, input, output``
    and ``others`` (label -> video: the full-frame output and vid.stab's, where present).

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
        # beside it, where they were run: our full-frame output and vid.stab's
        others = {label: files.video(name) for label, name in (("full frame", "ours-full"), ("vid.stab", "vidstab"))
                  if name in methods and name != method and files.video(name).is_file()}
        out.append({"clip": clip, "condition": conditions[clip], "method": method,
                    "transforms": files.transforms(method),
                    "input": source if source is not None and source.is_file() else None,
                    "output": output if output.is_file() else None, "others": others})
    return out


def crop_curve_png(curve: Mapping, *, dpi: int = 90) -> bytes:
    """The curve of :func:`load_crop_curve` as a PNG (:func:`pipeline.evaluation.crop_curve.plot_crop_curve`:
    our fixed crops as a line, ``auto`` and vid.stab as marked points)."""
    from pipeline.evaluation import crop_curve

    title = f"{curve.get('clip', '')} — residual shake vs crop ({curve.get('motion', '')})"
    return figure_png(crop_curve.plot_crop_curve(curve["rows"], title=title), dpi=dpi)
