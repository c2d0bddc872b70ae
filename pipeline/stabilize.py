"""The stabilizer: motion -> trajectory -> smoothing -> corrections -> warp + crop.

Two streaming passes over the video (frames are never all in memory):

1. decode and estimate the pair motions (:mod:`pipeline.estimators`);
2. plan (:func:`plan_stabilization`: path, smoothing, crop, limited corrections), then
   decode again, warp, crop and encode (audio copied through). A BT.709 yuv420p input is
   warped plane by plane as decoded (:func:`pipeline.warp.warp_yuv420`), with no colour
   conversion; other inputs go through BGR frames.

Memory is bounded whatever the length: pass 1 keeps two prepared frames and the (N-1, 4)
pair motions; pass 2 a few frames in flight (``synthstab memory-benchmark``).
"""

from __future__ import annotations

import csv
import io
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from . import motion, video_io, warp
from .errors import SynthstabError
from .estimators import DEFAULT_METHOD, MotionTrack, estimate_motion, make_estimator
from .prefetch import prefetch
from .smoothing import SMOOTHERS, smooth_path
from .storage import atomic_write_text

DEFAULT_SMOOTHING = "envelope_savgol"
# The field counts cropping >= 0.85 as good; on strongly shaking clips this limits the
# corrections (more residual shake than at 0.8: README benchmark).
DEFAULT_MIN_CROP = 0.85
# A pair motion beyond these is not camera shake but a shot cut (or a wrong fit): hand-held
# clips measured here stay under 0.051 (t, short-side units), 0.023 rad and 0.012 (log s).
CUT_TRANSLATION = 0.08
CUT_ROTATION_RAD = 0.08
CUT_LOG_SCALE = 0.05


def find_cuts(pair_params: np.ndarray) -> np.ndarray:
    """(N-1,) bool: pairs whose motion is implausible for one camera (a cut between shots)."""
    add = motion.to_additive(np.asarray(pair_params).reshape(-1, 4))
    return ((np.abs(add[:, :2]) > CUT_TRANSLATION).any(axis=1) | (np.abs(add[:, 2]) > CUT_ROTATION_RAD)
            | (np.abs(add[:, 3]) > CUT_LOG_SCALE))


def smooth_segments(path: np.ndarray, cuts: np.ndarray, *, method: str, **options) -> np.ndarray:
    """Smooth each shot separately: a cut after frame i starts a new segment at i + 1."""
    out = np.empty_like(path)
    bounds = [0, *(np.flatnonzero(cuts) + 1), len(path)]
    for start, stop in zip(bounds[:-1], bounds[1:]):
        if stop > start:
            out[start:stop] = smooth_path(path[start:stop], method=method, **options)
    return out


@dataclass
class StabilizationPlan:
    """Everything decided between the two passes.

    Attributes
    ----------
    raw_path, smooth_path : (N, 4) additive camera paths (``tx, ty, theta, log s``).
    delta : (N, 4) applied additive corrections (``smooth - raw``, limited by the crop).
    alpha : (N,) limiting factors (1 = the smoothed path was followed exactly).
    cuts : (N-1,) pairs whose motion was implausible (shot cuts); each shot is smoothed alone.
    crop : float, crop ratio used.
    matrices : (N, 2, 3) input -> output pixel maps (correction and crop composed).
    """

    raw_path: np.ndarray
    smooth_path: np.ndarray
    delta: np.ndarray
    alpha: np.ndarray
    crop: float
    matrices: np.ndarray
    cuts: np.ndarray  # (N-1,) bool, pairs treated as shot cuts


def parse_crop(value: str | float) -> str | float:
    """``"auto"`` or a ratio in (0, 1]."""
    if isinstance(value, str) and value.strip().lower() == "auto":
        return "auto"
    try:
        ratio = float(value)
    except (TypeError, ValueError):
        raise SynthstabError(f"--crop must be 'auto' or a ratio in (0, 1], got {value!r}") from None
    if not 0.0 < ratio <= 1.0:
        raise SynthstabError(f"--crop must be in (0, 1], got {ratio}")
    return ratio


def plan_stabilization(track: MotionTrack, *, smoothing: str = DEFAULT_SMOOTHING, crop: str | float = "auto",
                       min_crop: float = DEFAULT_MIN_CROP, smoothing_options: dict | None = None) -> StabilizationPlan:
    """Smooth the camera path of ``track`` and choose per-frame warps.

    ``crop="auto"`` picks the largest window that the unlimited corrections allow on
    every frame, but not below ``min_crop``; corrections are then limited so the chosen
    window never shows a border (:func:`pipeline.warp.limit_corrections`).
    """
    if smoothing not in SMOOTHERS:
        raise SynthstabError(f"unknown smoothing {smoothing!r}; choose one of {', '.join(SMOOTHERS)}")
    w, h = track.width, track.height
    cuts = find_cuts(track.params)
    # Across a cut there is no camera motion to follow: hold the path, smooth each shot alone.
    raw = motion.camera_path(np.where(cuts[:, None], motion.IDENTITY, track.params))
    smooth = smooth_segments(raw, cuts, method=smoothing, **(smoothing_options or {}))
    delta = smooth - raw
    if crop == "auto":
        needed = warp.max_crop_ratio(motion.params_to_matrix(motion.from_additive(delta), w, h), w, h)
        ratio = float(np.clip(needed.min(initial=1.0), min_crop, 1.0))
    else:
        ratio = float(crop)
    limited, alpha = warp.limit_corrections(delta, ratio, w, h)
    corrections = motion.params_to_matrix(motion.from_additive(limited), w, h)
    return StabilizationPlan(raw_path=raw, smooth_path=smooth, delta=limited, alpha=alpha, crop=ratio,
                             matrices=warp.output_matrices(corrections, ratio, w, h), cuts=cuts)


@dataclass
class StabilizationResult:
    """What a run did: the motion track, the plan, timings in seconds, and how pass 2 ran
    (``warp_path``: ``"yuv420"``, planes warped as decoded, or ``"bgr"``)."""

    track: MotionTrack
    plan: StabilizationPlan
    info: video_io.VideoInfo
    timings: dict[str, float] = field(default_factory=dict)
    warp_path: str = "bgr"

    @property
    def n_frames(self) -> int:
        return self.track.n_frames

    def summary(self) -> dict:
        return {"frames": self.n_frames, "failed_pairs": self.track.n_failed, "cuts": int(self.plan.cuts.sum()),
                "crop": round(self.plan.crop, 4),
                "limited_frames": int((self.plan.alpha < 0.999).sum()),
                **{f"{k}_s": round(v, 3) for k, v in self.timings.items()}}


def write_transforms_csv(path: str | os.PathLike, result: StabilizationResult) -> None:
    """Per-frame CSV: pair motion (frame i -> i+1), raw and smoothed paths, correction.

    Written atomically (temp file + rename).
    """
    track, plan = result.track, result.plan
    names = motion.PARAM_NAMES
    add_names = ("tx", "ty", "theta", "log_s")
    header = (["frame"] + [f"pair_{n}" for n in names] + ["pair_ok", "pair_inliers", "pair_cut"]
              + [f"raw_{n}" for n in add_names] + [f"smooth_{n}" for n in add_names]
              + [f"correction_{n}" for n in add_names] + ["limit_alpha", "crop"])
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
                     + [f"{v:.8g}" for v in plan.delta[i]] + [f"{plan.alpha[i]:.6g}", f"{plan.crop:.6g}"])
    atomic_write_text(path, buf.getvalue())


def stabilize_video(input_path: str | os.PathLike, output_path: str | os.PathLike, *,
                    motion_method: str = DEFAULT_METHOD, smoothing: str = DEFAULT_SMOOTHING,
                    crop: str | float = "auto", min_crop: float = DEFAULT_MIN_CROP,
                    smoothing_options: dict | None = None, estimator=None, crf: int = 18,
                    progress: Callable[[str, int], Callable[[int], None]] | None = None) -> StabilizationResult:
    """Stabilize a video file into ``output_path`` (H.264, audio copied, same fps and size).

    Parameters
    ----------
    input_path, output_path : paths; the input is never modified and the output is
        written atomically (nothing is left behind on failure).
    motion_method : name of a registered estimator (ignored when ``estimator`` is given).
    smoothing : name in :data:`pipeline.smoothing.SMOOTHERS`.
    crop : ``"auto"`` or a ratio in (0, 1].
    progress : factory ``progress(stage, total) -> update(i)``, for progress bars.

    Returns
    -------
    StabilizationResult
    """
    input_path, output_path = Path(input_path), Path(output_path)
    info = video_io.probe_video(input_path)
    if output_path.exists() and os.path.samefile(input_path, output_path):
        raise SynthstabError(f"output '{output_path}' is the input file; choose another path")
    crop = parse_crop(crop)
    if estimator is None:
        try:
            estimator = make_estimator(motion_method)
        except ValueError as err:
            raise SynthstabError(str(err)) from None
    total = info.frame_count if info.frame_count > 0 else 0
    timings: dict[str, float] = {}

    t0 = time.perf_counter()
    on_frame = progress("motion", total) if progress else None
    if getattr(estimator, "accepts_gray", False):  # classical: decode small grayscale frames
        frames = video_io.iter_gray_frames(input_path, max_side=estimator.max_side)
    else:
        frames = video_io.iter_frames(input_path)
    track = estimate_motion(frames, estimator, on_frame=on_frame, frame_size=(info.width, info.height))
    timings["motion"] = time.perf_counter() - t0
    if track.n_frames < 2:
        raise SynthstabError(f"'{input_path}' has {track.n_frames} decodable frame(s); need at least 2")

    t0 = time.perf_counter()
    plan = plan_stabilization(track, smoothing=smoothing, crop=crop, min_crop=min_crop,
                              smoothing_options=smoothing_options)
    timings["plan"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    on_frame = progress("warp", track.n_frames) if progress else None
    h, w = track.height, track.width
    with video_io.VideoWriter(output_path, fps=info.fps_fraction, width=w, height=h, crf=crf,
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
                               warp_path="yuv420" if warp_one is warp.warp_yuv420 else "bgr")
