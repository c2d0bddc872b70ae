"""Running the yardstick: every scene under every condition through every method, and the tables.

:func:`run_yardstick` renders each scene's clean and intended views once, degrades them per
condition (:mod:`pipeline.evaluation.yardstick.conditions`), encodes the degraded input every
method reads (:func:`write_input`), measures each method
(:mod:`pipeline.evaluation.yardstick.measures`), and summarises the rows into tables of the
mean and worst scene per method and condition (:func:`summarise`, :func:`format_tables`).
"""

from __future__ import annotations

import json
import math
import shutil
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pipeline.core import catalogue, video_io
from pipeline.core.atomic import atomic_write_json
from pipeline.core.errors import SynthstabError
from pipeline.evaluation import baselines
from pipeline.evaluation.yardstick.conditions import CONDITIONS, canonical, motion_blurred, render_condition, seen_shake
from pipeline.evaluation.yardstick.measures import (HP_WINDOW, VIDSTAB_OPTIONS, measure_ours, measure_vidstab,
                                                    residual_measures)
from pipeline.evaluation.yardstick.rendering import (DEFAULT_SCENES, Scene, fit_scene, pick_scenes, render_clean,
                                                     render_intended)
from pipeline.evaluation.yardstick.trajectory import (DEFAULT_FPS, DEFAULT_FRAMES, DEFAULT_SIZE, MotionSpec,
                                                      Trajectory, make_trajectory)

VIDSTAB = "vid.stab"
INPUT = "input"
DEFAULT_METHODS = ("learned", "klt", VIDSTAB)
#: CRF of the degraded input video every method reads.
INPUT_CRF = 18


def _check_methods(methods: Sequence[str]) -> list[str]:
    """The methods asked for, named once each (``vidstab`` read as ``vid.stab``); unknown ones refused."""
    out = []
    for m in methods:
        m = VIDSTAB if m in ("vidstab", VIDSTAB) else m
        if m != VIDSTAB and m != INPUT and m not in catalogue.ESTIMATORS:
            raise SynthstabError(f"unknown method {m!r}; choose {VIDSTAB} or an estimator of "
                                 f"{', '.join(catalogue.ESTIMATORS)}")
        if m not in out:
            out.append(m)
    return out


def _row(scene: Scene, condition: str, method: str, measures: dict, border: float | None, **extra) -> dict:
    row = {"scene": scene.key, "condition": condition, "method": method, **measures, "border": border}
    row.update(extra)
    return row


def write_input(frames: np.ndarray, path: Path, *, fps: float = DEFAULT_FPS, crf: int = INPUT_CRF) -> Path:
    """The degraded video every method reads: H.264 at ``crf``, reproducibly
    (:func:`pipeline.evaluation.baselines.encode_frames`, one x264 thread: a multi-threaded
    encode changes the bytes, and the scores by up to ~0.1 px, from run to run). Without
    ffmpeg, or at an odd size, :class:`pipeline.core.video_io.VideoWriter` (not bit-reproducible)."""
    h, w = frames.shape[1:3]
    if shutil.which("ffmpeg") and w % 2 == 0 and h % 2 == 0:
        return baselines.encode_frames(frames, path, fps=fps, crf=crf)
    with video_io.VideoWriter(path, fps=fps, width=w, height=h, crf=crf) as writer:
        for f in frames:
            writer.write(f)
    return Path(path)


def clean_json(value):
    """Strict JSON: NaN and infinities become None, numpy scalars plain numbers."""
    if isinstance(value, dict):
        return {str(k): clean_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean_json(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(float(value)) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def _pooled(checks: list) -> dict | None:
    """RMS and worst of several :func:`_agreement` results (None when there are none)."""
    checks = [c for c in checks if c and c.get("rms") is not None]
    if not checks:
        return None
    return {"rms_px": float(np.sqrt(np.mean([c["rms"] ** 2 for c in checks]))),
            "max_px": float(max(c["max"] for c in checks)), "failed_frames": int(sum(c["failed"] for c in checks))}


def _refuse(name: str):
    raise ValueError(f"non-strict JSON constant {name} in the yardstick's results")


def summarise(rows: list[dict]) -> dict:
    """``{method: {condition: {shake_px, shake_px_worst, roll_deg, roll_deg_worst, zoom, border, scenes}}}``."""
    out: dict = {}
    for r in rows:
        cell = out.setdefault(r["method"], {}).setdefault(r["condition"], {"_rows": []})
        cell["_rows"].append(r)
    for method in out.values():
        for cond, cell in method.items():
            rs = cell.pop("_rows")

            def vals(key):
                return [r[key] for r in rs if r.get(key) is not None and math.isfinite(r[key])]

            for key in ("shake_px", "roll_deg", "mid_exposure_shake_px"):
                v = vals(key)
                if v or key != "mid_exposure_shake_px":
                    cell[key] = float(np.mean(v)) if v else None
                    cell[f"{key}_worst"] = float(np.max(v)) if v else None
            for key in ("zoom", "border"):
                v = vals(key)
                cell[key] = float(np.mean(v)) if v else None
            cell["scenes"] = len(rs)
    return out


def _cell(value, worst=None, digits: int = 2) -> str:
    if value is None:
        return "n/a"
    text = f"{value:.{digits}f}"
    return f"{text} ({worst:.{digits}f})" if worst is not None else text


def format_tables(summary: dict, conditions: Sequence[str]) -> str:
    """Markdown tables: shake (mean over scenes, worst in brackets), roll, zoom, border."""
    parts = []
    blurred = [c for c in conditions if any("mid_exposure_shake_px" in cells.get(c, {}) for cells in summary.values())]
    tables = [("Residual shake, px (mean over scenes, worst in brackets)", "shake_px", True, 2, conditions)]
    if blurred:  # the same outputs against the older truth: the pose at mid-exposure
        tables.append(("Residual shake against the mid-exposure pose, px (mean, worst)", "mid_exposure_shake_px",
                       True, 2, blurred))
    tables += [("Residual roll, deg (mean, worst)", "roll_deg", True, 3, conditions),
               ("Zoom (mean scale of the output)", "zoom", False, 3, conditions),
               ("Border (fraction of frames showing one)", "border", False, 2, conditions)]
    for title, key, worst, digits, columns in tables:
        head = "| method | " + " | ".join(columns) + " |\n|---|" + "---|" * len(columns) + "\n"
        lines = [f"**{title}**\n", head.rstrip("\n")]
        for method, cells in summary.items():
            row = [_cell(cells.get(c, {}).get(key), cells.get(c, {}).get(f"{key}_worst") if worst else None, digits)
                   for c in columns]
            lines.append(f"| {method} | " + " | ".join(row) + " |")
        parts.append("\n".join(lines))
    return "\n\n".join(parts)


def _measure_method(method: str, video: Path, work: Path, traj: Trajectory, clean: np.ndarray,
                    references: np.ndarray, *, check_output: bool, weights, verify: bool,
                    keep_videos: bool, lookahead="auto", seen: np.ndarray | None = None) -> tuple[dict, dict]:
    """(measures, extras) of one method on one degraded input; a failure is a row of Nones."""
    try:
        if method == VIDSTAB:
            return measure_vidstab(video, work, traj, clean, references, keep_output=keep_videos, seen=seen)
        return measure_ours(method, video, work, traj, weights=weights, clean=clean if verify else None,
                            references=references if verify else None, check_output=verify and check_output,
                            keep_output=keep_videos, lookahead=lookahead, seen=seen)
    except SynthstabError as err:
        print(f"  {method} failed: {err}", file=sys.stderr)
        return {"shake_px": None, "roll_deg": None, "zoom": None}, {"error": str(err)}


def _scene_rows(scene: Scene, traj: Trajectory, conditions: Sequence[str], methods: Sequence[str], *,
                seed: int, work_root: Path, keep_work: bool, **options) -> list[dict]:
    """Every row of one scene: the input's and each method's, per condition."""
    clean = render_clean(scene, traj)
    references = render_intended(scene, traj)
    rows = []
    for condition in conditions:
        print(f"yardstick: {scene.key} / {condition}", file=sys.stderr)
        frames = render_condition(scene, traj, condition, seed=seed, clean=clean)
        work = work_root / scene.key / condition
        work.mkdir(parents=True, exist_ok=True)
        video = write_input(frames, work / "input.mp4", fps=traj.fps)
        # a night frame shows the camera's mean pose over its exposure; a sharp one its instant's
        seen = seen_shake(traj, condition) if motion_blurred(condition) else None
        extra = {} if seen is None else {
            "mid_exposure_shake_px": residual_measures(traj.shake, traj.width, traj.height)["shake_px"]}
        rows.append(_row(scene, condition, INPUT, residual_measures(traj.shake if seen is None else seen,
                                                                    traj.width, traj.height), 0.0, **extra))
        for method in methods:
            # the encoded output is checked on the clean input only (H.264 noise aside, nothing else differs)
            measures, extra = _measure_method(method, video, work, traj, clean, references,
                                              check_output=condition == "normal", seen=seen, **options)
            rows.append(_row(scene, condition, method, measures, extra.pop("border", None), **extra))
            r = rows[-1]
            print(f"  {method}: shake {_cell(r['shake_px'])} px, roll {_cell(r['roll_deg'], digits=3)} deg,"
                  f" zoom {_cell(r['zoom'], digits=3)}, border {_cell(r['border'])}", file=sys.stderr)
        if not keep_work:
            shutil.rmtree(work, ignore_errors=True)
    return rows


def _print_tables(results: dict, conditions: Sequence[str], markdown: bool) -> None:
    tables = format_tables(results["summary"], conditions)
    print(tables if markdown else tables.replace("**", ""))
    check, output_check = results["registration_check"], results["output_check"]
    if check:
        print(f"\nregistration vs analytic maps (ours, clean frames warped by plan.matrices): "
              f"rms {check['rms_px']:.4f} px, max {check['max_px']:.4f} px, {check['failed_frames']} failed")
    if output_check:
        print(f"registration of our encoded outputs (normal condition) vs analytic maps: "
              f"rms {output_check['rms_px']:.4f} px, max {output_check['max_px']:.4f} px, "
              f"{output_check['failed_frames']} failed")


def run_yardstick(*, methods: Sequence[str] = DEFAULT_METHODS, conditions: Sequence[str] = CONDITIONS,
                  n_scenes: int = DEFAULT_SCENES, scenes: Sequence[str] | None = None, videos=None, seed: int = 0,
                  width: int = DEFAULT_SIZE[0], height: int = DEFAULT_SIZE[1], n_frames: int = DEFAULT_FRAMES,
                  fps: float = DEFAULT_FPS, spec: MotionSpec | None = None, weights=None,
                  json_path=None, out_dir=None, verify: bool = True, keep_videos: bool = False,
                  markdown: bool = True, lookahead="auto") -> dict:
    """Run the yardstick; print the tables; return (and optionally write) the results.

    Parameters
    ----------
    methods : estimator names of :data:`pipeline.core.catalogue.ESTIMATORS` and/or ``"vid.stab"``
        (the input's own numbers, method ``"input"``, are always reported first).
    conditions : a subset of :data:`CONDITIONS` (aliases such as ``clean`` are read; results
        name the vocabulary's ``normal``).
    n_scenes, scenes, videos, seed : which stills (:func:`pick_scenes`); ``seed`` also seeds
        the shake (per scene) and every overlay.
    width, height, n_frames, fps : the rendered clips.
    weights : checkpoint folder for learned estimators.
    json_path : write the results there (strict JSON, atomically).
    out_dir : keep the degraded inputs (and with ``keep_videos``, vid.stab's real output) there.
    verify : also register our outputs like vid.stab's and report the agreement with the
        analytic maps (``registration_check_px``).
    """
    methods = _check_methods(methods)
    conditions = list(dict.fromkeys(canonical(c) for c in conditions))
    if VIDSTAB in methods and not baselines.has_vidstab():
        print("ffmpeg with vid.stab not found: skipping it", file=sys.stderr)
        methods.remove(VIDSTAB)
    base = make_trajectory(width, height, n_frames, fps=fps, spec=spec, seed=seed)
    chosen = pick_scenes(base, n=n_scenes, seed=seed, videos=videos, keys=scenes)
    rows: list[dict] = []
    work_root = Path(out_dir) if out_dir else Path(tempfile.mkdtemp(prefix="synthstab-yardstick-"))
    work_root.mkdir(parents=True, exist_ok=True)
    try:
        for si, scene in enumerate(chosen):
            traj = make_trajectory(width, height, n_frames, fps=fps, spec=spec, seed=seed * 1000 + si)
            scene = chosen[si] = fit_scene(scene, traj)  # each shake has its own footprint
            rows += _scene_rows(scene, traj, conditions, methods, seed=seed * 1000 + si, work_root=work_root,
                                keep_work=bool(out_dir), weights=weights, verify=verify, keep_videos=keep_videos,
                                lookahead=lookahead)
    finally:
        if not out_dir:
            shutil.rmtree(work_root, ignore_errors=True)
    results = clean_json({
        "config": {"methods": [INPUT, *methods], "conditions": conditions, "seed": seed, "width": width,
                   "height": height, "frames": n_frames, "fps": fps, "hp_window": HP_WINDOW,
                   "motion": vars(spec or MotionSpec()), "vidstab": VIDSTAB_OPTIONS, "input_crf": INPUT_CRF,
                   "lookahead": lookahead,
                   "truth": "what each frame shows: the shake at its instant; a night frame's mean pose over "
                            "its exposure (rows give mid_exposure_shake_px beside)"},
        "scenes": [{"key": s.key, "source": s.source, "frame": s.frame_index, "scale": s.scale} for s in chosen],
        "rows": rows, "summary": summarise(rows), "registration_check": _pooled([r.get("registration_check_px")
                                                                                  for r in rows]),
        "output_check": _pooled([r.get("output_check_px") for r in rows])})
    _print_tables(results, conditions, markdown)
    if json_path:
        atomic_write_json(json_path, results)
        json.loads(Path(json_path).read_text(), parse_constant=_refuse)  # strict JSON, or fail loudly
    return results
