"""Long shaky test clips at any size, rendered and encoded one frame at a time.

:func:`pipeline.evaluation.sample.make_shaky_frames` keeps every frame in a list (fine for the small
sample and tests); the memory and throughput benchmarks need 1080p clips of a minute, so
this module streams: a procedural canvas (:func:`pipeline.evaluation.sample.textured_canvas`) filmed
by a camera with a slow pan and a random similarity shake, each frame warped and handed
straight to the encoder.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from pipeline.core import geometry, motion
from pipeline.core.video_io import VideoWriter
from pipeline.evaluation.sample import textured_canvas


def parse_size(text: str) -> tuple[int, int]:
    """``"640x360"`` -> ``(640, 360)``; a one-line ``ValueError`` otherwise."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"size must look like 640x360, got {text!r}") from None
    if w < 16 or h < 16:
        raise ValueError(f"size must be at least 16x16, got {text!r}")
    return w, h


def shaky_camera(n_frames: int, width: int, height: int, *, shake_px: float = 6.0, shake_deg: float = 0.8,
                 pan_px: float = 1.5, seed: int = 0) -> np.ndarray:
    """(N, 4) additive camera path: a slow pan plus band-limited random shake.

    Amplitudes are given at 480 px of shorter side and scale with the frame, so every size
    shakes alike (motion parameters are in shorter-side units).
    """
    rng = np.random.default_rng(seed)
    kernel = np.hanning(7) / np.hanning(7).sum()

    def shake(amplitude: float) -> np.ndarray:
        return np.convolve(rng.normal(0, 1, n_frames + 8), kernel, mode="same")[4:4 + n_frames] * amplitude * 2.5

    t = np.arange(n_frames)
    # The pan swings back and forth (peak speed pan_px per frame) so a long clip stays
    # inside the canvas, which is twice the frame.
    reach = 0.3
    tx = reach * np.sin(t * pan_px / 480.0 / reach) + shake(shake_px) / 480.0
    ty = (3.0 * pan_px * np.sin(t / 25.0) + shake(shake_px)) / 480.0
    return np.column_stack([tx, ty, np.deg2rad(shake(shake_deg)), shake(0.003)])


def write_shaky_video(path: str | os.PathLike, *, width: int, height: int, n_frames: int, fps: float = 30.0,
                      seed: int = 0, crf: int = 18, preset: str = "veryfast") -> Path:
    """Render and encode a shaky clip of ``n_frames`` at ``width`` x ``height`` (H.264).

    Memory is one canvas (2x the frame) plus one frame, whatever the length. The output is
    written atomically (:class:`pipeline.core.video_io.VideoWriter`).
    """
    path = Path(path)
    canvas = textured_canvas(width * 2, height * 2, seed=seed)
    camera = shaky_camera(n_frames, width, height, seed=seed)
    mats = motion.additive_to_matrix(camera, width, height)
    origin = np.array([[1, 0, width / 2], [0, 1, height / 2], [0, 0, 1.0]])  # frame centred on the canvas
    to_canvas = np.linalg.inv(origin)
    with VideoWriter(path, fps=fps, width=width, height=height, crf=crf, preset=preset) as writer:
        for i in range(n_frames):
            full = geometry.homogeneous(mats[i]) @ to_canvas
            writer.write(cv2.warpAffine(canvas, full[:2], (width, height), flags=cv2.INTER_LINEAR,
                                        borderMode=cv2.BORDER_REFLECT))
    return path
