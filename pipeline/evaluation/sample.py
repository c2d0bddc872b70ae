"""A procedurally generated shaky clip with exact motion ground truth.

A large textured canvas (street-like facades, windows, signs, noise at several scales)
is filmed by a virtual 2-D camera that pans smoothly and shakes; each frame is the
canvas warped by the camera's similarity, so the true pair motions are known exactly.
It is the project's own embedded sample (no licence questions) and a test fixture.
"""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Mapping
from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.core import motion
from pipeline.core.errors import SynthstabError

#: Smallest frame side the renderer can draw (its facades need a canvas 3 rows high).
MIN_SIDE = 2
#: Fewest frames of a shaky clip ``synthstab sample`` writes (one pair motion); the library
#: renders a single frame too (a still for tests).
MIN_FRAMES = 2
#: The clip is rendered in memory (every frame, and a float canvas of twice the frame's
#: size): refuse a request that needs more than this many bytes, instead of running out.
MAX_BYTES = 4 * 2**30


def _bytes_needed(width: int, height: int, n_frames: int) -> int:
    """Bytes :func:`make_shaky_frames` holds at its peak: the frames, and the canvas's float64 noise."""
    return n_frames * width * height * 3 + (2 * width) * (2 * height) * 3 * 8 * 2


def check_sample_options(*, width, height, n_frames, seed, shake_px, haze, fps=24.0, min_frames: int = 1,
                         names: Mapping[str, str] | None = None) -> None:
    """Refuse, in one :class:`~pipeline.core.errors.SynthstabError` line, a parameter of
    :func:`make_shaky_frames` it cannot render (NaN and infinities included).

    ``names`` maps a parameter to what the caller calls it (the CLI passes its options,
    ``{"n_frames": "--frames", ...}``); by default the messages name the keywords.
    """
    label = {k: (names or {}).get(k, k) for k in ("width", "height", "n_frames", "seed", "shake_px", "haze", "fps")}

    def integer(key: str, value, low: int) -> int:
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise SynthstabError(f"{label[key]} must be an integer, got {value!r}")
        if value < low:
            raise SynthstabError(f"{label[key]} must be at least {low}, got {value}")
        return int(value)

    def real(key: str, value) -> float:
        try:
            number = float(value)
        except (TypeError, ValueError, OverflowError):
            number = math.nan
        if isinstance(value, bool) or not math.isfinite(number):
            raise SynthstabError(f"{label[key]} must be a finite number, got {value!r}")
        return number

    from pipeline.core.video_io import MAX_PIXELS  # the readers' own limit (8K UHD)

    w, h = integer("width", width, MIN_SIDE), integer("height", height, MIN_SIDE)
    n = integer("n_frames", n_frames, min_frames)
    integer("seed", seed, 0)
    if w * h > MAX_PIXELS:
        raise SynthstabError(f"{label['width']} x {label['height']} is {w}x{h}, more than the limit of "
                             f"{MAX_PIXELS:,} pixels (8K UHD, 7680x4320)")
    if real("shake_px", shake_px) < 0:
        raise SynthstabError(f"{label['shake_px']} must be at least 0, got {shake_px!r}")
    if not 0.0 <= real("haze", haze) < 1.0:
        raise SynthstabError(f"{label['haze']} must be in [0, 1) (1 would be a blank grey clip), got {haze!r}")
    if not real("fps", fps) > 0:
        raise SynthstabError(f"{label['fps']} must be positive, got {fps!r}")
    need = _bytes_needed(w, h, n)
    if need > MAX_BYTES:
        raise SynthstabError(f"{n} frames of {w}x{h} need {need / 2**30:.1f} GiB of memory to render "
                             f"(at most {MAX_BYTES // 2**30} GiB): ask for fewer {label['n_frames']} "
                             "or a smaller size")


def textured_canvas(width: int, height: int, *, seed: int = 0) -> np.ndarray:
    """A (height, width, 3) uint8 BGR canvas with texture at many scales."""
    rng = np.random.default_rng(seed)
    canvas = np.zeros((height, width, 3), np.float32)
    for scale in (64, 16, 4):  # multi-scale value noise
        small = rng.random((height // scale + 2, width // scale + 2, 3)).astype(np.float32)
        canvas += cv2.resize(small, (width, height), interpolation=cv2.INTER_CUBIC)[:height, :width] * (scale / 84)
    canvas = (canvas * 160).clip(0, 255).astype(np.uint8)
    x = 0
    while x < width:  # facades with window grids
        bw = int(rng.integers(80, 220))
        top = int(rng.integers(0, height // 3))
        colour = tuple(int(v) for v in rng.integers(40, 200, 3))
        cv2.rectangle(canvas, (x, top), (x + bw, height), colour, -1)
        win = int(rng.integers(10, 22))
        for wy in range(top + 10, height - win, win * 2):
            for wx in range(x + 8, x + bw - win, win * 2):
                shade = int(rng.integers(20, 255))
                cv2.rectangle(canvas, (wx, wy), (wx + win, wy + win), (shade, shade, min(255, shade + 30)), -1)
        if rng.random() < 0.6:
            cv2.putText(canvas, f"SHOP {int(rng.integers(1, 99))}", (x + 5, top + 40), cv2.FONT_HERSHEY_SIMPLEX,
                        1.0, tuple(int(v) for v in rng.integers(0, 255, 3)), 2, cv2.LINE_AA)
        x += bw + int(rng.integers(0, 30))
    noise = rng.normal(0, 6, canvas.shape)
    return np.clip(canvas + noise, 0, 255).astype(np.uint8)


@dataclass
class ShakyClip:
    """Frames of a synthetic shaky clip and its exact pair motions."""

    frames: list[np.ndarray]       # N x (H, W, 3) uint8 BGR
    pair_params: np.ndarray        # (N-1, 4) true motions frame i -> i+1
    camera: np.ndarray             # (N, 4) additive camera path of the shaky camera
    fps: float


def make_shaky_frames(*, width: int = 480, height: int = 270, n_frames: int = 96, fps: float = 24.0,
                      shake_px: float = 6.0, shake_deg: float = 1.0, pan_px: float = 1.5,
                      haze: float = 0.0, seed: int = 0) -> ShakyClip:
    """Render a shaky clip: smooth pan + band-limited random shake in tx, ty, theta, s.

    The camera of frame i is an additive path ``C_i`` (motion convention); frame i shows
    the canvas through the similarity ``C_i``, so the pair motion is the difference of
    consecutive path rows composed exactly (computed from the matrices). ``haze`` in
    [0, 1) blends every frame towards a grey airlight (a uniform fog: low contrast).

    Sizes are at least :data:`MIN_SIDE` pixels (an odd size is fine), at least one frame;
    ``shake_px`` >= 0 and ``haze`` in [0, 1) are finite; ``seed``
    is an integer >= 0. Anything else raises one :class:`~pipeline.core.errors.SynthstabError` line
    (:func:`check_sample_options`).
    """
    check_sample_options(width=width, height=height, n_frames=n_frames, seed=seed, shake_px=shake_px, haze=haze,
                         fps=fps)
    for key, value in (("shake_deg", shake_deg), ("pan_px", pan_px)):
        try:
            finite = math.isfinite(float(value))
        except (TypeError, ValueError, OverflowError):
            finite = False
        if not finite:
            raise SynthstabError(f"{key} must be a finite number, got {value!r}")
    rng = np.random.default_rng(seed)
    cw, ch = width * 2, height * 2
    canvas = textured_canvas(cw, ch, seed=seed)
    t = np.arange(n_frames)
    ref = motion.reference_length(width, height)

    def shake(amplitude: float) -> np.ndarray:
        raw = rng.normal(0, 1, n_frames + 8)
        kernel = np.hanning(7) / np.hanning(7).sum()
        return np.convolve(raw, kernel, mode="same")[4:4 + n_frames] * amplitude * 2.5

    tx = (-pan_px * t + shake(shake_px)) / ref
    ty = (0.3 * pan_px * np.sin(t / 25.0) * 10 + shake(shake_px)) / ref
    theta = np.deg2rad(shake(shake_deg))
    log_s = shake(0.004)
    camera = np.column_stack([tx, ty, theta, log_s])
    # Frame i = canvas viewed by camera i: frame pixel p <- canvas pixel origin + C_i^{-1}(p)
    origin = np.array([[1, 0, (cw - width) / 2], [0, 1, (ch - height) / 2], [0, 0, 1.0]])
    mats = motion.additive_to_matrix(camera, width, height)
    full = np.concatenate([mats, np.tile([[[0, 0, 1.0]]], (n_frames, 1, 1))], axis=1)
    frames = []
    for i in range(n_frames):
        canvas_to_frame = full[i] @ np.linalg.inv(origin)
        frame = cv2.warpAffine(canvas, canvas_to_frame[:2], (width, height), flags=cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_REFLECT)
        if haze > 0:
            frame = cv2.addWeighted(frame, 1.0 - haze, np.full_like(frame, 200), haze, 0.0)
        frames.append(frame)
    pair_mats = full[1:] @ np.linalg.inv(full[:-1])
    pair_params = motion.matrix_to_params(pair_mats[:, :2], width, height)
    return ShakyClip(frames=frames, pair_params=pair_params, camera=camera, fps=fps)


def write_shaky_clip(path: str | os.PathLike, **kwargs) -> ShakyClip:
    """Render :func:`make_shaky_frames` and encode it to ``path`` (H.264)."""
    from pipeline.core.video_io import VideoWriter

    clip = make_shaky_frames(**kwargs)
    h, w = clip.frames[0].shape[:2]
    # mbtree off: the same bytes on every run (as video_io.trim_video), so tests built on the
    # clip repeat exactly
    with VideoWriter(path, fps=clip.fps, width=w, height=h, crf=16, x264_params="mbtree=0") as writer:
        for frame in clip.frames:
            writer.write(frame)
    return clip
