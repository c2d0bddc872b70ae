"""The stabilizer: motion -> trajectory -> smoothing -> corrections -> warp + crop.

Two streaming passes over the video (frames are never all in memory):

1. decode and estimate the pair motions (:mod:`pipeline.estimation`), measuring on the way how
   alike consecutive frames look (:class:`pipeline.stabilizer.cuts.AppearanceMeter`: shot cuts);
2. plan (:func:`pipeline.stabilizer.plan.plan_stabilization`: shots, target path, crop, the
   path planned inside the crop window), then decode again, warp, crop and encode (audio
   copied through).
   A BT.709 yuv420p input is warped plane by plane as decoded
   (:func:`pipeline.stabilizer.warp.warp_yuv420`), with no colour conversion; other inputs
   go through BGR frames.

:func:`prepare_stabilization` checks everything that can be checked before any work (the
input is probed once, the crop parsed once, the output compared with the input once) and
returns a :class:`StabilizationJob`; :func:`run_stabilization` runs it.
:func:`stabilize_video` does both.

Memory is bounded whatever the length: pass 1 keeps two prepared frames, one thumbnail and
the (N-1, 4) pair motions; the planner solves windows of frames; pass 2 keeps a few frames
in flight (``synthstab memory-benchmark``).
"""

from __future__ import annotations

import csv
import io
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from pipeline.core import motion, video_io
from pipeline.core.atomic import atomic_write_text
from pipeline.core.errors import SynthstabError
from pipeline.core.prefetch import prefetch
from pipeline.core.threads import single_threaded_blas
from pipeline.estimation.factory import DEFAULT_METHOD, make_estimator
from pipeline.estimation.protocol import MotionTrack, estimate_motion
from pipeline.stabilizer import warp
from pipeline.stabilizer.cuts import AppearanceMeter
from pipeline.stabilizer.plan import (
    DEFAULT_MIN_CROP,
    DEFAULT_SMOOTHING,
    STABILIZE_ZOOM,
    StabilizationPlan,
    check_crop_ratio,
    check_zoom_option,
    parse_crop,
    plan_stabilization,
)
from pipeline.stabilizer.smoothing import SMOOTHERS

Progress = Callable[[str, int], Callable[[int], None]]


@dataclass
class StabilizationJob:
    """A checked request: the probed input, the output path, the built estimator and the options."""

    input_path: Path
    output_path: Path
    info: video_io.VideoInfo
    estimator: Any
    smoothing: str = DEFAULT_SMOOTHING
    smoothing_options: dict = field(default_factory=dict)
    crop: str | float = "auto"
    min_crop: float = DEFAULT_MIN_CROP
    crf: int = 18
    stabilize_zoom: bool | str = STABILIZE_ZOOM


@dataclass
class StabilizationResult:
    """What a run did: the motion track, the plan, timings in seconds, and how pass 2 ran
    (``warp_path``: ``"yuv420"``, planes warped as decoded, or ``"bgr"``)."""

    track: MotionTrack
    plan: StabilizationPlan
    info: video_io.VideoInfo
    estimator: str = ""  # the estimator's catalogue name
    timings: dict[str, float] = field(default_factory=dict)
    warp_path: str = "bgr"

    @property
    def n_frames(self) -> int:
        return self.track.n_frames

    def summary(self) -> dict:
        return {"estimator": self.estimator, "smoothing": self.plan.smoothing, "frames": self.n_frames,
                "failed_pairs": self.track.n_failed, "cuts": int(self.plan.cuts.sum()),
                "crop": round(self.plan.crop, 4), "zoom_stabilized": self.plan.zoom_stabilized,
                "limited_frames": int((self.plan.alpha < 0.999).sum()),
                "repaired_frames": int(self.plan.repaired_frames),
                **{f"{k}_s": round(v, 3) for k, v in self.timings.items()}}


def write_transforms_csv(path: str | os.PathLike, result: StabilizationResult) -> None:
    """Per-frame CSV: pair motion (frame i -> i+1), raw and planned paths, correction, and
    the smoother's signals (``target_*``: its path; ``upper_*``, ``lower_*``, ``average_*``
    envelopes).

    Written atomically (temp file + rename).
    """
    track, plan = result.track, result.plan
    names = motion.PARAM_NAMES
    add_names = ("tx", "ty", "theta", "log_s")
    header = (["frame"] + [f"pair_{n}" for n in names] + ["pair_ok", "pair_inliers", "pair_cut"]
              + [f"raw_{n}" for n in add_names] + [f"smooth_{n}" for n in add_names]
              + [f"correction_{n}" for n in add_names] + ["limit_alpha", "crop"]
              + [f"{layer}_{n}" for layer in plan.layers for n in add_names])
    buf = io.StringIO()
    out = csv.writer(buf, lineterminator="\n")
    out.writerow(header)
    for i in range(track.n_frames):
        if i < len(track.params):
            pair = [f"{v:.8g}" for v in track.params[i]] + [int(track.ok[i]), int(track.n_inliers[i]),
                                                             int(plan.cuts[i])]
        else:
            pair = [""] * 7
        out.writerow([i] + pair + [f"{v:.8g}" for v in plan.raw_path[i]] + [f"{v:.8g}" for v in plan.smooth_path[i]]
                     + [f"{v:.8g}" for v in plan.delta[i]] + [f"{plan.alpha[i]:.6g}", f"{plan.crop:.6g}"]
                     + [f"{v:.8g}" for layer in plan.layers.values() for v in layer[i]])
    atomic_write_text(path, buf.getvalue())


def prepare_stabilization(input_path: str | os.PathLike, output_path: str | os.PathLike, *,
                          motion_method: str = DEFAULT_METHOD, weights: str | os.PathLike | None = None,
                          smoothing: str = DEFAULT_SMOOTHING, crop: str | float = "auto",
                          min_crop: float = DEFAULT_MIN_CROP, smoothing_options: dict | None = None,
                          estimator=None, crf: int = 18, stabilize_zoom: bool | str = STABILIZE_ZOOM) -> StabilizationJob:
    """Check a request before any work and build its estimator.

    Parameters
    ----------
    input_path, output_path : paths; the output must not be the input (symlinks and hard
        links included).
    motion_method : an estimator of :data:`pipeline.core.catalogue.ESTIMATORS` (ignored when
        ``estimator`` is given); ``weights`` : its checkpoint folder, for learned ones.
    smoothing : a smoother of :data:`pipeline.stabilizer.smoothing.SMOOTHERS`.
    crop : ``"auto"`` or a ratio in [0.1, 1] (:data:`pipeline.stabilizer.plan.MIN_CROP_RATIO`); ``min_crop`` likewise.
    stabilize_zoom : smooth the zoom too: ``"auto"``, True or False
        (:data:`pipeline.stabilizer.plan.STABILIZE_ZOOM`).

    Raises
    ------
    SynthstabError (one line) for a missing or unreadable input, an output that is the
    input, an unknown estimator or smoother, a bad crop or missing weights.
    """
    input_path, output_path = Path(input_path), Path(output_path)
    info = video_io.probe_video(input_path)
    if video_io.same_file(input_path, output_path):
        raise SynthstabError(f"output '{output_path}' is the input file; choose another path")
    crop = parse_crop(crop)
    min_crop = check_crop_ratio(min_crop, "min_crop")
    zoom = check_zoom_option(stabilize_zoom)
    if smoothing not in SMOOTHERS:
        raise SynthstabError(f"unknown smoothing {smoothing!r}; choose one of {', '.join(SMOOTHERS)}")
    if estimator is None:
        try:
            estimator = make_estimator(motion_method, weights=weights)
        except ValueError as err:
            raise SynthstabError(str(err)) from None
    return StabilizationJob(input_path, output_path, info, estimator, smoothing, dict(smoothing_options or {}),
                            crop, min_crop, crf, zoom)


def run_stabilization(job: StabilizationJob, *, progress: Progress | None = None) -> StabilizationResult:
    """Run a :class:`StabilizationJob`: motion pass, plan, warp pass (output written atomically).

    ``progress`` is a factory ``progress(stage, total) -> update(i)``, for progress bars.
    """
    with single_threaded_blas():  # see pipeline.core.threads: the stages are the parallelism
        return _run_stabilization(job, progress)


def _run_stabilization(job: StabilizationJob, progress: Progress | None) -> StabilizationResult:
    input_path, info, estimator = job.input_path, job.info, job.estimator
    total = info.frame_count if info.frame_count > 0 else 0
    timings: dict[str, float] = {}

    t0 = time.perf_counter()
    on_frame = progress("motion", total) if progress else None
    if getattr(estimator, "accepts_gray", False):  # classical: decode small grayscale frames
        frames = video_io.iter_gray_frames(input_path, max_side=estimator.max_side)
    else:
        frames = video_io.iter_frames(input_path)
    appearance = AppearanceMeter()  # shot cuts: where consecutive frames stop looking alike
    track = estimate_motion(appearance.wrap(frames), estimator, on_frame=on_frame,
                            frame_size=(info.width, info.height))
    timings["motion"] = time.perf_counter() - t0
    if track.n_frames < 2:
        raise SynthstabError(f"'{input_path}' has {track.n_frames} decodable frame(s); need at least 2")

    t0 = time.perf_counter()
    similarity = appearance.similarity[:max(track.n_frames - 1, 0)]
    plan = plan_stabilization(track, smoothing=job.smoothing, crop=job.crop, min_crop=job.min_crop,
                              smoothing_options=job.smoothing_options, similarity=similarity,
                              stabilize_zoom=job.stabilize_zoom)
    timings["plan"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    on_frame = progress("warp", track.n_frames) if progress else None
    h, w = track.height, track.width
    with video_io.VideoWriter(job.output_path, fps=info.fps_fraction, width=w, height=h, crf=job.crf,
                              audio_from=str(input_path) if info.has_audio else None) as writer:
        # BT.709 yuv420p input (what our writer produces, and most HD video): warp the decoded
        # planes as they are, skipping two colour conversions per frame (~15 % of the CPU
        # at 1080p) and swscale's round-trip bias; anything else goes through BGR.
        if video_io.yuv420_passthrough(input_path):
            frames, warp_one, write = (video_io.iter_yuv420_frames(input_path, max_frames=track.n_frames),
                                       warp.warp_yuv420, writer.write_yuv420)
        else:
            frames, warp_one, write = (video_io.iter_frames(input_path, max_frames=track.n_frames),
                                       warp.warp_frame, writer.write)
        # Decode + warp run ahead in a thread while this one encodes (both release the GIL).
        warped = (warp_one(frame, plan.matrices[i]) for i, frame in enumerate(frames))
        for i, frame in enumerate(prefetch(warped, depth=8)):
            write(frame)
            if on_frame:
                on_frame(i)
    timings["warp"] = time.perf_counter() - t0
    return StabilizationResult(track=track, plan=plan, info=info, timings=timings,
                               warp_path="yuv420" if warp_one is warp.warp_yuv420 else "bgr",
                               estimator=getattr(estimator, "name", type(estimator).__name__))


def stabilize_video(input_path: str | os.PathLike, output_path: str | os.PathLike, *,
                    motion_method: str = DEFAULT_METHOD, weights: str | os.PathLike | None = None,
                    smoothing: str = DEFAULT_SMOOTHING, crop: str | float = "auto", min_crop: float = DEFAULT_MIN_CROP,
                    smoothing_options: dict | None = None, estimator=None, crf: int = 18,
                    stabilize_zoom: bool | str = STABILIZE_ZOOM, progress: Progress | None = None) -> StabilizationResult:
    """Stabilize a video file into ``output_path`` (H.264, audio copied, same fps and size).

    :func:`prepare_stabilization` (checks, estimator) then :func:`run_stabilization`; the
    input is never modified and nothing is left behind on failure.

    Returns
    -------
    StabilizationResult
    """
    job = prepare_stabilization(input_path, output_path, motion_method=motion_method, weights=weights,
                                smoothing=smoothing, crop=crop, min_crop=min_crop,
                                smoothing_options=smoothing_options, estimator=estimator, crf=crf,
                                stabilize_zoom=stabilize_zoom)
    return run_stabilization(job, progress=progress)
