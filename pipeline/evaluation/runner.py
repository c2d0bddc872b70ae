"""Running the evaluated methods on one video, and scoring them (pure; no Dagster).

The methods are the catalogue's (:data:`pipeline.core.catalogue.METHODS`): ours, the
paper's Table 4 ablations and the baselines. A method stabilizes with a motion estimator of
:mod:`pipeline.estimation` and a smoother of :mod:`pipeline.stabilizer.smoothing` (run by
:func:`pipeline.stabilizer.stabilize_video`), or is an external baseline (FFmpeg's
vid.stab, the ``vidstab`` Python package).

A method whose dependencies are missing here (a learned variant not trained yet, an
ffmpeg without vid.stab, the optional ``vidstab`` package not installed) is *skipped with a
reason* (:func:`available_methods`), never silently dropped and never a failure of the run.

Camera-path error (synthetic videos, whose true pair motions are known)
-----------------------------------------------------------------------
For a video with true pair motions ``x_i`` (``gt_motion.npz``, :mod:`pipeline.core.motion`
convention), the stabilizer applies per-frame corrections ``C_i`` (the additive
``delta_i = smooth_i - raw_i`` of its estimated path, limited so the crop window never
shows a border). The *ideal* corrections ``C*_i`` are what the same stabilizer would apply
knowing the true motions: the true camera path ``camera_path(x)`` smoothed by the method's
own smoother, limited at the crop ratio the stabilizer chooses for the true path
(``crop="auto"``, :func:`true_plan`), not the method's own: a method whose estimate saw
no shake crops nothing, and the ideal at *its* crop could not correct either, so doing
nothing would score 0. Output frame ``i``
draws input pixel ``p`` at ``C_i p``; the ideal output draws it at ``C*_i p``. Since the
stabilized camera path is the true path plus the applied correction and the ideal path is
the true path smoothed, their difference *is* the difference of corrections, so

    path_error_px = sqrt( mean over frames i and the 4 frame corners p of |C_i p - C*_i p|^2 )

in input pixels (:func:`path_error_px`). It is 0 when the method's corrections equal the
ideal ones; a slow bias of the estimated motion that the smoother follows anyway costs
little, a jittery estimate costs its jitter. It is estimate-free (no feature matching on
the output). External baselines do not expose their corrections: their path error is NaN.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import math
import os
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.core import catalogue, geometry, motion, video_io
from pipeline.core.errors import SynthstabError
from pipeline.core.layout import StabilizedFolder
from pipeline.estimation.factory import make_estimator, missing_weights
from pipeline.estimation.protocol import MotionTrack, bridge_failures
from pipeline.evaluation import baselines, metrics
from pipeline.stabilizer.driver import StabilizationResult, stabilize_video, write_transforms_csv
from pipeline.stabilizer.plan import DEFAULT_SMOOTHING, StabilizationPlan, plan_stabilization

#: Every evaluated method, in table order (:data:`pipeline.core.catalogue.METHODS`).
METHODS = catalogue.METHODS
MethodSpec = catalogue.Method
STABILIZER, FFMPEG_VIDSTAB, PYTHON_VIDSTAB = catalogue.STABILIZER, catalogue.FFMPEG_VIDSTAB, catalogue.PYTHON_VIDSTAB
EXTERNAL_KINDS = catalogue.EXTERNAL_KINDS


def resolve_method(name: str, *, smoothing: str = DEFAULT_SMOOTHING) -> MethodSpec:
    """The spec of a method of :data:`METHODS`, or of a bare estimator name (``"orb-ransac"``)
    with ``smoothing`` (so configs listing estimators keep working)."""
    if name in METHODS:
        return METHODS[name]
    if name in catalogue.ESTIMATORS:
        return MethodSpec(name, name, smoothing, description=f"estimator {name} + {smoothing}")
    raise SynthstabError(f"unknown method {name!r}; choose one of {', '.join([*METHODS, *catalogue.ESTIMATORS])}")


def _python_vidstab_missing() -> str | None:
    if importlib.util.find_spec("vidstab") is None:
        return "the optional 'vidstab' package is not installed (pip install 'synthstab[vidstab]')"
    try:
        importlib.import_module("vidstab")
    except Exception as err:  # noqa: BLE001  (a broken optional dependency only skips this baseline)
        return f"the 'vidstab' package does not import: {type(err).__name__}: {err}"
    return None


def unavailable_reason(spec: MethodSpec, *, weights: str | os.PathLike | None = None) -> str | None:
    """Why ``spec`` cannot run on this machine (``None`` when it can).

    Learned variants need their checkpoint files in ``weights`` (default ``assets/models``);
    vid.stab needs an ffmpeg with its filters; the Python baseline needs ``vidstab``.
    """
    if spec.kind == FFMPEG_VIDSTAB:
        return None if baselines.has_vidstab() else "ffmpeg with the vid.stab filters is not installed"
    if spec.kind == PYTHON_VIDSTAB:
        return _python_vidstab_missing()
    if spec.motion not in catalogue.ESTIMATORS:
        return f"unknown motion estimator {spec.motion!r}"
    if catalogue.ESTIMATORS[spec.motion].learned:
        reason = missing_weights(spec.motion, weights)
        return f"{reason}: not trained yet" if reason else None
    return None


def available_methods(names: Iterable[str] | None = None, *, smoothing: str = DEFAULT_SMOOTHING,
                      weights: str | os.PathLike | None = None) -> tuple[dict[str, MethodSpec], dict[str, str]]:
    """The methods of ``names`` (default: all of :data:`METHODS`) that can run here.

    Returns
    -------
    runnable : name -> MethodSpec, in the order asked.
    skipped : name -> reason, for the others.
    """
    runnable, skipped = {}, {}
    for name in (list(METHODS) if names is None else names):
        spec = resolve_method(name, smoothing=smoothing)
        reason = unavailable_reason(spec, weights=weights)
        if reason is None:
            runnable[name] = spec
        else:
            skipped[name] = reason
    return runnable, skipped


# --- running methods ----------------------------------------------------------------------


@dataclass
class MethodRun:
    """One method on one video: its output, run time, and (our stabilizer) what it did.

    ``error`` is set (and ``video`` may be absent) when the method failed on this video.
    """

    name: str
    spec: MethodSpec
    video: Path
    seconds: float
    result: StabilizationResult | None = None
    error: str = ""


def run_python_vidstab(source: str | os.PathLike, output: str | os.PathLike, *, smoothing_window: int = 30) -> None:
    """Stabilize with the ``vidstab`` package's frame-by-frame API, one output frame per input.

    Its file API calls ``cv2.destroyAllWindows``, which headless OpenCV does not have, so
    frames go through :meth:`VidStab.stabilize_frame` and our own writer (H.264, atomic).
    That API answers with a delay of ``smoothing_window`` frames (black frames first) and
    drops the last frame, so the last input frame is fed twice and the first
    ``smoothing_window`` answers are dropped.
    """
    # optional dependency, imported only when this baseline runs
    from vidstab import VidStab

    info = video_io.probe_video(source)
    frames = video_io.iter_frames(source)
    n = max(info.frame_count, 2)
    window = int(max(1, min(smoothing_window, n // 2)))
    stabilizer = VidStab()
    answers, count, last = 0, 0, None
    with video_io.VideoWriter(output, fps=info.fps_fraction, width=info.width, height=info.height) as writer:
        def feed(frame):
            nonlocal answers
            out = stabilizer.stabilize_frame(input_frame=frame, smoothing_window=window, border_type="black")
            if out is None:
                return False
            if window <= answers < window + count:
                writer.write(np.ascontiguousarray(out[:, :, :3]))
            answers += 1
            return True

        for frame in frames:
            last, count = frame, count + 1
            feed(frame)
        if last is None:
            raise SynthstabError(f"'{source}' has no decodable frames")
        feed(last)
        while answers < window + count and feed(None):
            pass
    if answers < window + count:
        raise SynthstabError(f"vidstab package returned {answers - window} of {count} frames for '{source}'")


def run_method(name: str, spec: MethodSpec, source: str | os.PathLike, out_dir: str | os.PathLike, *,
               weights: str | os.PathLike | None = None) -> MethodRun:
    """Stabilize ``source`` with one method into ``out_dir/<name>.mp4`` (full-frame when the
    method's ``fill`` says so).

    Our stabilizer also writes ``<name>.transforms.csv`` (pair motion, paths, corrections).
    A :class:`~pipeline.core.errors.SynthstabError` of the method (e.g. a checkpoint that does
    not load) is returned as ``MethodRun.error`` so the other methods still run.
    """
    files = StabilizedFolder(Path(out_dir))
    out = files.video(name)
    t0 = time.perf_counter()
    try:
        if spec.kind == FFMPEG_VIDSTAB:
            baselines.run_vidstab(source, out)
            result = None
        elif spec.kind == PYTHON_VIDSTAB:
            run_python_vidstab(source, out)
            result = None
        else:
            result = stabilize_video(source, out, motion_method=spec.motion, smoothing=spec.smoothing,
                                     estimator=make_estimator(spec.motion, weights=weights), fill_mode=spec.fill)
            write_transforms_csv(files.transforms(name), result)
    except SynthstabError as err:
        return MethodRun(name, spec, out, time.perf_counter() - t0, error=str(err))
    return MethodRun(name, spec, out, time.perf_counter() - t0, result=result)


# --- camera-path error --------------------------------------------------------------------


def true_plan(true_params: np.ndarray, width: int, height: int, *, smoothing: str, crop: str | float = "auto",
              smoothing_options: Mapping | None = None) -> StabilizationPlan:
    """What our stabilizer would do knowing the true pair motions (the ideal of the module doc).

    Parameters
    ----------
    true_params : (N-1, 4) true motions (:mod:`pipeline.core.motion`); NaN pairs are bridged
        by interpolation, as the stabilizer bridges failed estimates.
    width, height : frame size in pixels.
    smoothing : the method's smoother; crop : a ratio, or ``"auto"`` (the stabilizer's choice
        for the true path).
    """
    params = np.asarray(true_params, dtype=np.float64).reshape(-1, 4)
    ok = np.all(np.isfinite(params), axis=1)
    track = MotionTrack(params=bridge_failures(np.where(ok[:, None], params, motion.IDENTITY), ok), ok=ok,
                        n_inliers=np.zeros(len(params), dtype=int), width=width, height=height)
    return plan_stabilization(track, smoothing=smoothing, crop=crop, smoothing_options=dict(smoothing_options or {}))


def path_error_px(applied_delta: np.ndarray, true_params: np.ndarray, width: int, height: int, *,
                  smoothing: str, crop: str | float = "auto", smoothing_options: Mapping | None = None) -> float:
    """Camera-path error of a stabilization against the true path (module doc), input pixels.

    Parameters
    ----------
    applied_delta : (N, 4) additive corrections the stabilizer applied (``StabilizationPlan.delta``).
    true_params : (N-1, 4) true pair motions.
    width, height : frame size; smoothing : the method's smoother (the ideal uses the same).
    crop : the ideal's crop ratio; ``"auto"`` (the default, what the evaluation uses): the
        one the stabilizer chooses for the true path, independent of the method's.

    Returns
    -------
    float; NaN for fewer than two frames.
    """
    delta = np.asarray(applied_delta, dtype=np.float64).reshape(-1, 4)
    if len(delta) != len(np.asarray(true_params).reshape(-1, 4)) + 1:
        raise ValueError(f"need N-1 = {len(delta) - 1} true pair motions for N = {len(delta)} corrections, "
                         f"got {len(np.asarray(true_params).reshape(-1, 4))}")
    if len(delta) < 2:
        return float("nan")
    ideal = true_plan(true_params, width, height, smoothing=smoothing, crop=crop, smoothing_options=smoothing_options)
    applied = motion.additive_to_matrix(delta, width, height)
    wanted = motion.additive_to_matrix(ideal.delta, width, height)
    # RMS over frames and the four frame corners (module doc)
    return float(np.sqrt(np.mean(geometry.corner_distances(applied, wanted, width, height) ** 2)))


def run_path_error(run: MethodRun, true_params: np.ndarray) -> float:
    """:func:`path_error_px` of one run (NaN for external baselines and failed runs)."""
    if run.result is None or run.spec.kind in EXTERNAL_KINDS:
        return float("nan")
    plan = run.result.plan
    n_true = len(np.asarray(true_params).reshape(-1, 4))
    delta = plan.delta[: n_true + 1]
    if len(delta) != n_true + 1:  # fewer decoded frames than ground-truth pairs: compare what exists
        true_params = np.asarray(true_params).reshape(-1, 4)[: len(delta) - 1]
    return path_error_px(delta, true_params, run.result.track.width, run.result.track.height,
                         smoothing=run.spec.smoothing)


# --- scoring ------------------------------------------------------------------------------


def _nan_scores() -> dict:
    """A score row for a method that produced no video (it counts as processed, not valid)."""
    row = {f.name: float("nan") for f in dataclasses.fields(metrics.VideoScores)}
    row.update(n_frames=0, n_failed_io=0, n_failed_oo=0, valid=False)
    return row


def score_runs(source: str | os.PathLike, runs: Sequence[MethodRun], *, true_params: np.ndarray | None = None,
               workers: int = 2) -> list[dict]:
    """Score every run against ``source`` in one pass (:func:`pipeline.evaluation.metrics.score_many`).

    Returns
    -------
    One row per run, in order: ``method, seconds, crop_used, failed_pairs, error``, the
    :class:`~pipeline.evaluation.metrics.VideoScores` fields and, with ``true_params``, ``path_error_px``.
    A failed run is a row with ``valid=False`` (it lowers the success rate).
    """
    scored = [r for r in runs if not r.error]
    streams = {r.name: video_io.iter_frames(r.video) for r in scored}
    scores = metrics.score_many(video_io.iter_frames(source), streams, workers=workers) if streams else {}
    rows = []
    for run in runs:
        res = run.result
        row = {"method": run.name, "seconds": round(run.seconds, 2),
               "crop_used": round(res.plan.crop, 3) if res is not None else float("nan"),
               "failed_pairs": res.track.n_failed if res is not None else 0, "error": run.error,
               **(scores[run.name].as_dict() if run.name in scores else _nan_scores())}
        if true_params is not None:
            row["path_error_px"] = run_path_error(run, true_params) if not run.error else float("nan")
        rows.append(row)
    return rows


def load_true_motion(path: str | os.PathLike) -> np.ndarray:
    """(N-1, 4) true pair motions from a ``gt_motion.npz`` (its ``params``)."""
    with np.load(path) as data:
        if "params" not in data:
            raise SynthstabError(f"'{path}' has no 'params' array of true pair motions")
        return np.asarray(data["params"], dtype=np.float64).reshape(-1, 4)


def merge_score_rows(previous: Sequence[Mapping], new: Sequence[Mapping]) -> list[dict]:
    """One video's score rows after running some methods again: ``new``'s rows, and
    ``previous``'s rows of the methods ``new`` did not run, in catalogue order (unknown
    names last, in their order). Rows of another clip in ``previous`` are an error."""
    clips = {r.get("clip") for r in new} | {r.get("clip") for r in previous}
    if len(clips) > 1:
        raise ValueError(f"score rows of more than one clip: {sorted(map(str, clips))}")
    ran = {r["method"] for r in new}
    rows = [dict(r) for r in previous if r["method"] not in ran] + [dict(r) for r in new]
    order = {name: i for i, name in enumerate(catalogue.METHODS)}
    return sorted(rows, key=lambda r: order.get(r["method"], len(order)))  # stable: unknown names keep order


def is_finite_number(value) -> bool:
    """Whether a table cell is a finite number (not a bool)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(float(value))


def method_summary(rows: Sequence[Mapping]) -> list[dict]:
    """Per (method, condition) and per method over all videos: :func:`pipeline.core.tables.condition_summary`
    (success rate, means of valid scores) plus the mean ``path_error_px`` where rows have one.

    The path error is averaged over every run that has one (it needs no valid metric fit).
    """
    from pipeline.core import tables

    summary = tables.condition_summary([dict(r) for r in rows])
    if not any("path_error_px" in r for r in rows):
        return summary
    for entry in summary:
        vals = [float(r["path_error_px"]) for r in rows if r["method"] == entry["method"]
                and entry["condition"] in ("all", r["condition"]) and is_finite_number(r.get("path_error_px"))]
        entry["path_error_px"] = sum(vals) / len(vals) if vals else float("nan")
    return summary
