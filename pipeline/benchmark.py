"""Benchmark: our stabilizer vs FFmpeg's vid.stab on a folder of clips.

Per clip and method: end-to-end frames per second (decode, estimate, smooth, warp, encode)
and the field's metrics; then the ratio ours / vid.stab measured in the same run.
Run it with ``synthstab benchmark`` (or ``make benchmark``); it is not a test.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from . import baselines, clips, metrics, video_io
from .stabilize import stabilize_video

DEFAULT_METHODS = ("klt", "orb-ransac")
COLUMNS = ("fps", "stability", "shake_px", "distortion", "cropping", "valid")


def _score(original: Path, stabilized: Path) -> metrics.VideoScores:
    return metrics.score_videos(video_io.iter_frames(original), video_io.iter_frames(stabilized))


def _row(clip: clips.Clip, method: str, n_frames: int, seconds: float, s: metrics.VideoScores | None) -> dict:
    row = {"clip": clip.key, "condition": clip.condition, "method": method,
           "fps": n_frames / seconds if seconds > 0 else float("nan")}
    if s is None:
        row.update(stability=float("nan"), shake_px=float("nan"), distortion=float("nan"),
                   cropping=float("nan"), valid=False)
    else:
        row.update(stability=s.stability, shake_px=s.residual_shake_px, distortion=s.distortion,
                   cropping=s.cropping, valid=bool(s.valid))
    return row


def benchmark_clip(clip: clips.Clip, methods, out_dir: Path, *, include_vidstab: bool, max_frames: int | None):
    """Rows (dicts) for one clip: each of our methods, then vid.stab."""
    source = clip.path
    if max_frames:  # trim once so every method sees the same frames
        source = out_dir / f"{clip.key}.input.mp4"
        video_io.trim_video(clip.path, source, max_frames=max_frames)
    n_frames = video_io.count_frames(source)
    rows = []
    for method in methods:
        out = out_dir / f"{clip.key}.{method}.mp4"
        t0 = time.perf_counter()
        try:
            stabilize_video(source, out, motion_method=method)
            seconds, scores = time.perf_counter() - t0, _score(source, out)
        except Exception as err:  # a failure is a data point (success rate), not a crash
            print(f"  {clip.key} {method}: failed: {err}", file=sys.stderr)
            seconds, scores = float("nan"), None
        rows.append(_row(clip, method, n_frames, seconds, scores))
    if include_vidstab:
        out = out_dir / f"{clip.key}.vidstab.mp4"
        t0 = time.perf_counter()
        try:
            baselines.run_vidstab(source, out)
            seconds, scores = time.perf_counter() - t0, _score(source, out)
        except Exception as err:
            print(f"  {clip.key} vidstab: failed: {err}", file=sys.stderr)
            seconds, scores = float("nan"), None
        rows.append(_row(clip, "vidstab", n_frames, seconds, scores))
    return rows


def format_table(rows: list[dict], *, markdown: bool = False) -> str:
    """Rows + per-method means + ours/vid.stab ratios, as text or Markdown."""
    methods = list(dict.fromkeys(r["method"] for r in rows))
    lines = []
    head = ["clip", "cond", "method", *COLUMNS]
    table = [[r["clip"][:34], r["condition"], r["method"], *(_fmt(r[c]) for c in COLUMNS)] for r in rows]
    for m in methods:
        sel = [r for r in rows if r["method"] == m]
        table.append(["MEAN", "all", m, *(_fmt(_mean([r[c] for r in sel])) for c in COLUMNS)])
    if "vidstab" in methods:
        base = {r["clip"]: r for r in rows if r["method"] == "vidstab"}
        for m in methods:
            if m == "vidstab":
                continue
            ratios = {c: [] for c in COLUMNS if c != "valid"}
            for r in rows:
                if r["method"] == m and r["clip"] in base:
                    for c in ratios:
                        b = base[r["clip"]][c]
                        ratios[c].append(r[c] / b if b else float("nan"))
            table.append(["RATIO", "ours/vidstab", m, *(_fmt(_mean(ratios[c])) if c in ratios else "" for c in COLUMNS)])
    if markdown:
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "|".join("---" for _ in head) + "|")
        lines += ["| " + " | ".join(row) + " |" for row in table]
    else:
        widths = [max(len(str(x)) for x in col) for col in zip(head, *table)]
        lines.append("  ".join(h.ljust(w) for h, w in zip(head, widths)))
        lines += ["  ".join(str(x).ljust(w) for x, w in zip(row, widths)) for row in table]
    return "\n".join(lines)


def _mean(values) -> float:
    vals = [float(v) for v in values if v is not None and np.isfinite(float(v))]
    return float(np.mean(vals)) if vals else float("nan")


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return "nan" if not np.isfinite(value) else (f"{value:.1f}" if abs(value) >= 10 else f"{value:.3f}")
    return str(value)


def run_benchmark(*, videos=None, methods=None, out_dir=None, max_frames=None, include_vidstab=True,
                  markdown=False) -> list[dict]:
    """Benchmark every clip of ``videos``; prints the table and returns the rows."""
    selected = clips.list_clips(videos)
    if not selected:
        from .errors import SynthstabError
        raise SynthstabError(f"no video clips found in '{videos or clips.default_video_folder()}'")
    if include_vidstab and not baselines.has_vidstab():
        print("ffmpeg with vid.stab not found: skipping the baseline", file=sys.stderr)
        include_vidstab = False
    tmp = None
    if out_dir is None:
        tmp = tempfile.mkdtemp(prefix="synthstab-bench-")
        out_dir = tmp
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    try:
        for clip in selected:
            print(f"benchmarking {clip.key} ({clip.condition})", file=sys.stderr)
            rows += benchmark_clip(clip, methods or DEFAULT_METHODS, out, include_vidstab=include_vidstab,
                                   max_frames=max_frames)
    finally:
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)
    print(format_table(rows, markdown=markdown))
    return rows
