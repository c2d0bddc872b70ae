"""The yardstick's scenes and their exact rendering.

A scene is a still (a sharp frame of a real clip, else a textured canvas) scaled so the
camera never leaves it. Frames are rendered at exact sub-pixel positions (cubic B-spline,
:func:`render_exact`): OpenCV's warps quantise positions to 1/32 px, which would put a
~0.02 px floor under an "exact" measure; only the night's motion-blurred sub-frames use
OpenCV (:func:`render_views`; their 1/64 px error is far below the blur).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.core import clips, geometry, video_io
from pipeline.core.errors import SynthstabError
from pipeline.evaluation.sample import textured_canvas
from pipeline.evaluation.yardstick.trajectory import Trajectory

DEFAULT_SCENES = 3


@dataclass
class Scene:
    """One still to film: ``image`` (BGR uint8), scaled so its camera's footprint fits
    (:func:`fit_scene`); ``source_image`` is the frame as decoded."""

    key: str
    image: np.ndarray
    source: str
    frame_index: int | None = None
    scale: float = 1.0  # still px per source px
    source_image: np.ndarray | None = None


def fit_scene(scene: Scene, traj: Trajectory) -> Scene:
    """``scene`` with its still scaled (from the source frame) to ``traj``'s footprint."""
    source = scene.image if scene.source_image is None else scene.source_image
    still, scale = fit_still(source, traj)
    return Scene(scene.key, still, scene.source, scene.frame_index, scale, source)


def required_still_size(traj: Trajectory) -> tuple[int, int]:
    """Smallest still (w, h) the camera never leaves at unit scale."""
    ex, ey = traj.footprint()
    return int(math.ceil(2 * ex + 1)), int(math.ceil(2 * ey + 1))


def fit_still(image: np.ndarray, traj: Trajectory) -> tuple[np.ndarray, float]:
    """Scale ``image`` (area resampling) so the camera's footprint just fits, with a margin.

    Returns the still and its scale (still px per source px; > 1 means it was enlarged).
    """
    need_w, need_h = required_still_size(traj)
    h, w = image.shape[:2]
    scale = max(need_w / w, need_h / h)
    if abs(scale - 1.0) < 1e-9:
        return image.copy(), 1.0
    size = (int(math.ceil(w * scale)), int(math.ceil(h * scale)))
    interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_CUBIC
    return cv2.resize(image, size, interpolation=interp), size[0] / w


def _still_from_clip(clip: clips.Clip, rng: np.random.Generator, candidates: int = 5) -> tuple[np.ndarray, int]:
    """The sharpest of a few seeded frames of the clip's middle 70 % (variance of the Laplacian)."""
    n = video_io.probe_video(clip.path).frame_count or video_io.count_frames(clip.path)
    lo, hi = int(0.15 * n), max(int(0.85 * n), int(0.15 * n) + 1)
    wanted = sorted(set(int(i) for i in rng.integers(lo, hi, size=candidates)))
    best, best_score, best_index = None, -1.0, -1
    for i, frame in enumerate(video_io.iter_frames(clip.path, max_frames=wanted[-1] + 1)):
        if i in wanted:
            gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
            score = float(cv2.Laplacian(cv2.resize(gray, (480, 480 * gray.shape[0] // gray.shape[1])),
                                        cv2.CV_64F).var())
            if score > best_score:
                best, best_score, best_index = frame, score, i
    if best is None:
        raise SynthstabError(f"no frame decodes from '{clip.path}'")
    return best, best_index


def pick_scenes(traj: Trajectory, *, n: int = DEFAULT_SCENES, seed: int = 0, videos=None,
                keys: Sequence[str] | None = None) -> list[Scene]:
    """``n`` scenes, deterministically: stills of real clips, else textured canvases.

    Eligible clips are those of ``videos`` (default :func:`pipeline.core.clips.default_video_folder`,
    read in place) labelled ``normal`` (the overlays make the weather) that are large enough
    for the camera without enlarging; ``n`` of them are drawn with ``seed`` (or ``keys`` are
    taken as named). Missing scenes are filled with :func:`pipeline.evaluation.sample.textured_canvas`.
    Stills are fitted to ``traj`` (:func:`fit_scene`); refit them to another trajectory before
    filming with it (each seed's shake has its own footprint).
    """
    need_w, need_h = required_still_size(traj)
    found = clips.list_clips(videos)
    if keys:
        by_key = {c.key: c for c in found}
        unknown = [k for k in keys if k not in by_key]
        if unknown:
            raise SynthstabError(f"unknown scene clip(s) {', '.join(unknown)}; have {', '.join(by_key) or 'none'}")
        chosen = [by_key[k] for k in keys]
    else:
        eligible = []
        for c in found:
            if c.condition != "normal":
                continue
            info = video_io.probe_video(c.path)
            if info.width >= need_w and info.height >= need_h:
                eligible.append(c)
        rng = np.random.default_rng([seed, 1])
        idx = sorted(rng.choice(len(eligible), size=min(n, len(eligible)), replace=False)) if eligible else []
        chosen = [eligible[i] for i in idx]
    scenes = []
    for c in chosen:
        frame, index = _still_from_clip(c, np.random.default_rng([seed, 2, *map(ord, c.key)]))
        scenes.append(fit_scene(Scene(c.key, frame, str(c.path), index), traj))
    k = 0
    while len(scenes) < n:
        canvas = textured_canvas(need_w + 32, need_h + 32, seed=seed * 100 + k)
        scenes.append(fit_scene(Scene(f"canvas{k}", canvas, "pipeline.evaluation.sample.textured_canvas"), traj))
        k += 1
    return scenes


def still_trajectory(scene_image: np.ndarray, traj: Trajectory) -> Trajectory:
    """``traj`` about the centre of a still of this image's size."""
    h, w = scene_image.shape[:2]
    return traj.recentred(((w - 1) / 2.0, (h - 1) / 2.0))


def render_views(image: np.ndarray, maps: np.ndarray, width: int, height: int, *,
                 interpolation: int = cv2.INTER_CUBIC) -> np.ndarray:
    """(n, H, W, ...) views of ``image`` through still -> view maps, with OpenCV (fast; its
    sub-pixel positions are quantised to 1/32 px, so only for motion-blurred sub-frames)."""
    out = [cv2.warpAffine(image, m[:2], (width, height), flags=interpolation, borderMode=cv2.BORDER_REFLECT101)
           for m in np.asarray(maps)]
    return np.stack(out)


def spline_coefficients(image: np.ndarray) -> np.ndarray:
    """Cubic B-spline coefficients of each channel of ``image``, (H, W, C) float64."""
    from scipy import ndimage

    img = np.asarray(image, dtype=np.float64)
    img = img[..., None] if img.ndim == 2 else img
    return np.stack([ndimage.spline_filter(img[..., k], order=3, mode="mirror") for k in range(img.shape[2])], -1)


def sample_spline(coeffs: np.ndarray, sx: np.ndarray, sy: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """(h, w, C) float64: the cubic B-spline of ``coeffs`` (:func:`spline_coefficients`) at still
    positions ``sx``, ``sy`` ((h, w) each), exactly (no 1/32 px quantisation); into ``out`` if given."""
    from scipy import ndimage

    out = np.empty(sx.shape + (coeffs.shape[2],)) if out is None else out
    for k in range(coeffs.shape[2]):
        out[..., k] = ndimage.map_coordinates(coeffs[..., k], [sy, sx], order=3, prefilter=False, mode="mirror")
    return out


def render_exact(coeffs: np.ndarray, maps: np.ndarray, width: int, height: int) -> np.ndarray:
    """(n, H, W, C) float64 views through still -> view maps at exact sub-pixel positions
    (:func:`sample_spline`): the geometry of every rendered frame is its map to float precision."""
    ys, xs = np.mgrid[0:height, 0:width].astype(np.float64)
    out = np.empty((len(maps), height, width, coeffs.shape[2]))
    for i, m in enumerate(np.asarray(maps)):
        inv = np.linalg.inv(geometry.homogeneous(m))
        sample_spline(coeffs, inv[0, 0] * xs + inv[0, 1] * ys + inv[0, 2], inv[1, 0] * xs + inv[1, 1] * ys + inv[1, 2],
                      out[i])
    return out


def render_clean(scene: Scene, traj: Trajectory) -> np.ndarray:
    """(N, H, W, 3) uint8: the shaky frames, no weather (exact geometry)."""
    t = still_trajectory(scene.image, traj)
    views = render_exact(spline_coefficients(scene.image), t.frames_at(np.arange(t.n_frames)), t.width, t.height)
    return np.clip(views + 0.5, 0, 255).astype(np.uint8)


def render_intended(scene: Scene, traj: Trajectory) -> np.ndarray:
    """(N, H, W) float32 grayscale intended views (the registration references, exact geometry)."""
    t = still_trajectory(scene.image, traj)
    gray = cv2.cvtColor(scene.image, cv2.COLOR_BGR2GRAY)
    return render_exact(spline_coefficients(gray), t.intended, t.width, t.height)[..., 0].astype(np.float32)
