"""Benchmark: our stabilizer vs FFmpeg's vid.stab on a folder of clips.

Per clip and method: end-to-end frames per second (decode, estimate, smooth, warp, encode)
and the field's metrics; then the ratio ours / vid.stab measured in the same run.
Run it with ``synthstab benchmark`` (or ``make benchmark``); it is not a test.
"""

from __future__ import annotations

import os
import resource
import shutil
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from pipeline.core import clips, tables, video_io
from pipeline.core.catalogue import DEFAULT_ESTIMATOR
from pipeline.evaluation import baselines, metrics
from pipeline.stabilizer.driver import stabilize_video

DEFAULT_METHODS = (DEFAULT_ESTIMATOR, "klt")  # the default, and the classical tracker beside it
COLUMNS = ("fps", "stability", "shake_px", "distortion", "cropping", "valid")
#: The row of each clip that scores the input itself (its residual shake is the bar).
INPUT = "input"
#: The row that scores the input re-encoded as every output is (x264 at the outputs' crf): a
#: stabilizer that does nothing. How far it lands from the input row is the metric's own
#: noise on that clip (dense fog at 1080p: 31.6 vs 23.5 px), so the check reports the clips
#: shakier than the input and, of those, the ones beyond that noise.
REENCODED = "re-encoded"
#: The crf of our outputs (``stabilize_video``'s default) and so of the re-encoded row.
OUTPUT_CRF = 18
#: A stabilized clip must keep at least this distortion score.
MIN_DISTORTION = 0.95
#: Against vid.stab a clip passes when its shake is no higher at a cropping ratio at most
#: this much below vid.stab's.
CROP_SLACK = 0.02


@contextmanager
def work_folder(out_dir: str | os.PathLike | None, *, prefix: str) -> Iterator[Path]:
    """``out_dir`` (created; kept), or a temporary folder removed afterwards when it is None."""
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        yield out
        return
    tmp = tempfile.mkdtemp(prefix=prefix)
    try:
        yield Path(tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _vidstab_wanted(include_vidstab: bool) -> bool:
    """``include_vidstab``, unless ffmpeg lacks vid.stab (then say so once)."""
    if include_vidstab and not baselines.has_vidstab():
        print("ffmpeg with vid.stab not found: skipping the baseline", file=sys.stderr)
        return False
    return include_vidstab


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
    # The input scored as its own output: the shake a stabilizer must never exceed; and the
    # input through the outputs' encoder (a stabilizer that does nothing).
    reencoded = out_dir / f"{clip.key}.{REENCODED}.mp4"
    rows = []
    for name, video in ((INPUT, source), (REENCODED, reencoded)):
        try:
            if video is reencoded:
                video_io.trim_video(source, reencoded, max_frames=n_frames, crf=OUTPUT_CRF)
            rows.append(_row(clip, name, n_frames, float("nan"), _score(source, video)))
        except Exception as err:
            print(f"  {clip.key} {name}: cannot score: {err}", file=sys.stderr)
            rows.append(_row(clip, name, n_frames, float("nan"), None))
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
    base = {r["clip"]: r for r in rows if r["method"] == "vidstab"}  # vid.stab's row of each clip
    inputs = {r["clip"]: r for r in rows if r["method"] == INPUT}
    noise = {r["clip"]: abs(r["shake_px"] - inputs[r["clip"]]["shake_px"]) for r in rows
             if r["method"] == REENCODED and r["clip"] in inputs and np.isfinite(r["shake_px"])}
    if base:
        for m in methods:
            if m in ("vidstab", INPUT, REENCODED):
                continue
            ratios = {c: [] for c in COLUMNS if c != "valid"}
            for r in rows:
                if r["method"] == m and r["clip"] in base:
                    for c in ratios:
                        b = base[r["clip"]][c]
                        ratios[c].append(r[c] / b if b else float("nan"))
            table.append(["RATIO", "ours/vidstab", m, *(_fmt(_mean(ratios[c])) if c in ratios else "" for c in COLUMNS)])
    for m in methods:
        if m in (INPUT, REENCODED):
            continue
        sel = [r for r in rows if r["method"] == m]
        shakier = [r for r in sel if r["clip"] in inputs
                   and not r["shake_px"] <= inputs[r["clip"]]["shake_px"]]  # NaN (failed) counts as shakier
        beyond = [r for r in shakier
                  if not r["shake_px"] <= inputs[r["clip"]]["shake_px"] + noise.get(r["clip"], 0.0)]
        warped = [r for r in sel if not r["distortion"] >= MIN_DISTORTION]
        table.append(["CHECK", "all", m, "", "",
                      f"{len(shakier)} shakier than input{_keys(shakier)}, {len(beyond)} beyond re-encode noise"
                      f"{_keys(beyond)}", f"{len(warped)} below {MIN_DISTORTION}{_keys(warped)}", "", ""])
        if m != "vidstab" and base:
            # the planner's bar: no shakier than vid.stab at a crop no more than 0.02 tighter
            behind = [r for r in sel if r["clip"] in base
                      and not (r["shake_px"] <= base[r["clip"]]["shake_px"]
                               and r["cropping"] >= base[r["clip"]]["cropping"] - CROP_SLACK)]
            table.append(["CHECK", "vs vidstab", m, "", "", f"{len(behind)} behind vid.stab{_keys(behind)}",
                          "", "", ""])
    if markdown:
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "|".join("---" for _ in head) + "|")
        lines += ["| " + " | ".join(row) + " |" for row in table]
    else:
        widths = [max(len(str(x)) for x in col) for col in zip(head, *table)]
        lines.append("  ".join(h.ljust(w) for h, w in zip(head, widths)))
        lines += ["  ".join(str(x).ljust(w) for x, w in zip(row, widths)) for row in table]
    return "\n".join(lines)


def _keys(rows: list[dict]) -> str:
    """`` (13, 19)``: the clips' numbers (their keys' first field), or nothing for none."""
    return f" ({', '.join(r['clip'].split('_')[0] for r in rows)})" if rows else ""


def _mean(values) -> float:
    vals = [float(v) for v in values if v is not None and np.isfinite(float(v))]
    return float(np.mean(vals)) if vals else float("nan")


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return tables.MISSING if not np.isfinite(value) else (f"{value:.1f}" if abs(value) >= 10 else f"{value:.3f}")
    return str(value)


def run_benchmark(*, videos=None, methods=None, out_dir=None, max_frames=None, include_vidstab=True,
                  markdown=False) -> list[dict]:
    """Benchmark every clip of ``videos``; prints the table and returns the rows."""
    selected = clips.list_clips(videos)
    if not selected:
        from pipeline.core.errors import SynthstabError
        raise SynthstabError(f"no video clips found in '{videos or clips.default_video_folder()}'")
    include_vidstab = _vidstab_wanted(include_vidstab)
    rows: list[dict] = []
    with work_folder(out_dir, prefix="synthstab-bench-") as out:
        for clip in selected:
            print(f"benchmarking {clip.key} ({clip.condition})", file=sys.stderr)
            rows += benchmark_clip(clip, methods or DEFAULT_METHODS, out, include_vidstab=include_vidstab,
                                   max_frames=max_frames)
    print(format_table(rows, markdown=markdown))
    return rows


# --------------------------------------------------------------------------- throughput on generated clips

SYNTHETIC_SIZES = ("640x360", "1920x1080")


def _median_fps(n_frames: int, seconds: list[float]) -> float:
    done = [s for s in seconds if np.isfinite(s) and s > 0]
    return n_frames / float(np.median(done)) if done else float("nan")


def throughput_on_clip(source: Path, out_dir: Path, *, methods, repeats: int, include_vidstab: bool,
                       label: str) -> list[dict]:
    """Median end-to-end fps of each method and vid.stab on one clip, ``repeats`` runs each.

    The methods alternate within every repeat (ours, vid.stab, ours, ...), so load from
    other processes on a shared machine hits both alike; compare the ratio, not the fps.
    """
    n_frames = video_io.count_frames(source)
    runners = {m: (lambda out, m=m: stabilize_video(source, out, motion_method=m)) for m in methods}
    if include_vidstab:
        runners["vidstab"] = lambda out: baselines.run_vidstab(source, out)
    seconds: dict[str, list[float]] = {name: [] for name in runners}
    cpu: dict[str, list[float]] = {name: [] for name in runners}
    for rep in range(repeats):
        for name, run in runners.items():
            out = out_dir / f"{source.stem}.{name}.mp4"
            c0, t0 = _cpu_seconds(), time.perf_counter()
            try:
                run(out)
                seconds[name].append(time.perf_counter() - t0)
                cpu[name].append(_cpu_seconds() - c0)
            except Exception as err:  # a failure is reported, the other runs still count
                print(f"  {label} {name}: failed: {err}", file=sys.stderr)
                seconds[name].append(float("nan"))
                cpu[name].append(float("nan"))
            out.unlink(missing_ok=True)
            print(f"  {label} {name} run {rep + 1}/{repeats}: {seconds[name][-1]:.2f} s "
                  f"({cpu[name][-1]:.2f} CPU s)", file=sys.stderr)
    rows = []
    for name, secs in seconds.items():
        done = [c for c in cpu[name] if np.isfinite(c)]
        rows.append({"size": label, "frames": n_frames, "method": name, "fps": _median_fps(n_frames, secs),
                     "runs_s": [round(s, 2) for s in secs],
                     "cpu_ms_per_frame": 1000 * float(np.median(done)) / n_frames if done else float("nan")})
    base = next((r for r in rows if r["method"] == "vidstab"), None)
    for r in rows:
        mine = r["method"] != "vidstab" and base is not None
        r["ratio"] = r["fps"] / base["fps"] if mine and base["fps"] > 0 else float("nan")
        # CPU per frame hardly depends on what else runs on the machine: vid.stab's over ours.
        r["cpu_ratio"] = base["cpu_ms_per_frame"] / r["cpu_ms_per_frame"] if mine else float("nan")
    return rows


def _cpu_seconds() -> float:
    """User + system CPU of this process (all threads) and of its finished children (ffmpeg)."""
    me, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + children.ru_utime + children.ru_stime


def format_throughput_table(rows: list[dict], *, markdown: bool = False) -> str:
    """One line per size and method: median fps, the runs (s), CPU per frame, ratios to vid.stab.

    ``fps ratio`` is ours / vid.stab (higher is faster); ``CPU ratio`` is vid.stab's CPU
    per frame over ours (higher: we need less CPU), the number a loaded machine distorts least.
    """
    head = ["size", "frames", "method", "fps (median)", "runs (s)", "CPU ms/frame", "fps ratio", "CPU ratio"]
    table = [[r["size"], str(r["frames"]), r["method"], _fmt(r["fps"]), " ".join(f"{s:.2f}" for s in r["runs_s"]),
              _fmt(r["cpu_ms_per_frame"]), "" if r["method"] == "vidstab" else _fmt(r["ratio"]),
              "" if r["method"] == "vidstab" else _fmt(r["cpu_ratio"])] for r in rows]
    if markdown:
        return "\n".join(["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|",
                          *("| " + " | ".join(row) + " |" for row in table)])
    widths = [max(len(x) for x in col) for col in zip(head, *table)]
    return "\n".join("  ".join(x.ljust(w) for x, w in zip(row, widths)) for row in [head, *table])


def run_synthetic_benchmark(*, sizes=SYNTHETIC_SIZES, n_frames: int = 150, fps: float = 30.0, repeats: int = 3,
                            methods=("klt",), out_dir=None, include_vidstab=True, markdown=False,
                            seed: int = 0) -> list[dict]:
    """Throughput on generated shaky clips (:mod:`pipeline.evaluation.shaky_clips`) of each size.

    Parameters
    ----------
    sizes : ``"WxH"`` strings.
    n_frames, fps : length of each generated clip.
    repeats : runs per method; the table reports the median.

    Returns
    -------
    list of dict, one per size and method (also printed as a table).
    """
    from pipeline.core.errors import SynthstabError
    from pipeline.evaluation.shaky_clips import parse_size, write_shaky_video

    try:
        parsed = [(s, *parse_size(s)) for s in sizes]
    except ValueError as err:
        raise SynthstabError(str(err)) from None
    if repeats < 1:
        raise SynthstabError(f"--repeats must be at least 1, got {repeats}")
    if n_frames < 2:
        raise SynthstabError(f"--synthetic-frames must be at least 2, got {n_frames}")
    include_vidstab = _vidstab_wanted(include_vidstab)
    rows: list[dict] = []
    with work_folder(out_dir, prefix="synthstab-throughput-") as out:
        for label, width, height in parsed:
            clip = out / f"shaky_{label}.mp4"
            print(f"generating {clip.name} ({n_frames} frames)", file=sys.stderr)
            write_shaky_video(clip, width=width, height=height, n_frames=n_frames, fps=fps, seed=seed)
            rows += throughput_on_clip(clip, out, methods=methods, repeats=repeats, include_vidstab=include_vidstab,
                                       label=label)
    print(format_throughput_table(rows, markdown=markdown))
    return rows
