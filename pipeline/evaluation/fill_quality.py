"""How good the full-frame fill is: the filled border against the exact truth, beside naive fills.

The full-frame mode (``--fill neighbours``, :mod:`pipeline.stabilizer.fill`) shows output
pixels that the current frame does not cover, taken from its neighbours. This benchmark
films the exact yardstick's worlds (:mod:`pipeline.evaluation.yardstick`: real stills, a known
smooth camera path plus hand shake, fog / rain / snow / night in screen space), so that
the truth of *every* output pixel is known, the border included, and scores the pixels the
fill makes.

Geometry (3x3 pixel maps of :mod:`pipeline.core.motion`): ``F_i = S_i G_i`` maps the still
to the shaky frame ``i`` (the yardstick's ``Trajectory.frames_at``), ``C_i`` the shaky frame
to the output (the crop-free correction, ``inv(crop_matrix(crop_i)) @ plan.matrices[i]``,
exactly what the stabilizer hands to :func:`pipeline.stabilizer.fill.fill_frame`), so
``K_i = C_i F_i`` maps the still to output ``i``, and the truth of output pixel ``p`` is the
world at ``K_i^-1 p``.

The truth under weather
-----------------------
The overlays live in the shaky frame's screen space and are only defined where a sensor
recorded them. The frames are therefore rendered on a **larger sensor**: the same camera
with :data:`PAD_FRACTION` of the height added on every side (28 px at 270p), the still
fitted to that larger footprint, and the condition applied to the whole padded frame
(:func:`render_sensor`; the same code and seeds as the yardstick: ``core.degrade`` for fog,
rain and snow, the motion-blurred lamp-lit still through the night sensor for night). The
video the stabilizer reads is the centre of the padded frames (the camera's own sensor).
The truth of output pixel ``p`` is the padded frame (the same moment, the same raindrops,
snowflakes, fog wisps and night noise) at ``T(pad) C_i^-1 p``, resampled by cubic B-spline
(:func:`truth_luma`). So where the frame covers, the truth *is* the frame; beyond its edge
it is what a larger sensor would have recorded at that instant. For the clean condition
(``normal``) the truth is the still rendered directly at ``K_i`` (exact, no intermediate
raster); the two routes agree to the rounding of the raster (tested). Why this choice:
screen-space weather cannot be predicted from other frames (streaks and flakes move, noise
is new each frame), so a fill is judged against what the camera would really have shown,
weather included; a weather-free truth would instead score the weather itself, on the
frame's own pixels too. Consequence: PSNR under rain, snow and night is bounded by the
weather's unpredictable part for every fill (the table's "own" column shows the frame's
own pixels for scale). Since the overlays are generated at the padded size, their
feature sizes (streak length, flake radius) scale with the padded height, 1.2x those of the
yardstick at the same frame size; the density per pixel is the same.

Pixels measured
---------------
Those the full-frame output fills: ``filled > 0.5`` (the weight of content not from the
current frame, :func:`pipeline.stabilizer.fill.fill_frame`), where the truth is defined (the
preimage lies on the padded sensor; ``unscored_fraction`` counts the rest, ~0). Every fill is
scored on exactly these pixels of exactly the same output camera. Measures are on luma
(BT.709, TV range, the input's encoding), 0-255 peak:

- ``psnr``: over all measured pixels of the clip (pooled squared error); ``psnr_beyond`` over
  those wholly filled (weight 1: beyond the current frame's edge; the others are the seam's
  cross-fade, where the naive fills still show the frame itself); beside them ``own`` (our
  output's own, unfilled pixels: the codec's and the warp's loss) and ``previous truth``
  (the previous frame's truth, exactly motion-compensated: a perfect copy from the nearest
  neighbour, short only of the world's own change, i.e. the weather);
- ``ssim``: the SSIM map (Gaussian window, sigma 1.5) averaged over the measured pixels;
- ``flicker``: mean absolute change of a measured pixel from the previous output frame,
  motion-compensated by the known output motion ``K_i K_{i-1}^-1``; beside it the same on
  the frame's own pixels of our output (``own``) and on the truth at the measured pixels
  (``truth``: the world's own change, weather and interpolation), so that "the fill
  flickers no more than the frame's own pixels" can be judged.

Fills
-----
- ``ours``: the stabilizer end to end (``stabilize_video(..., fill_mode="neighbours")`` on the
  encoded, degraded input), its own corrections and pair motions; the fill is recomputed
  from the plan with :func:`pipeline.stabilizer.fill.fill_frame` on the decoded input
  planes (checked against the run: each frame's :class:`~pipeline.stabilizer.fill.FillStats`
  must match, and the driver's encoded output is compared on the measured pixels), so it is
  scored before the output's second encode, like the naive fills;
- ``oracle``: the same corrections, the same fill, but exact pair motions (``F_{k+1} F_k^-1``):
  isolates the fill from motion-estimation error;
- ``black``: the warp with a black border (video black, Y = 16);
- ``keep``: vid.stab's ``crop=keep``: where the current frame does not reach, the previous
  *output* frame's pixel at the same position (not motion-compensated); black on frame 0;
- ``inpaint``: OpenCV inpainting (``cv2.inpaint``, Telea, radius :data:`INPAINT_RADIUS`) of
  the pixels the current frame does not reach;
- ``replicate``: :func:`pipeline.stabilizer.warp.warp_planes` (``BORDER_REPLICATE``).

Run it with :func:`run_fill_benchmark` (``synthstab fill-benchmark``).
"""

from __future__ import annotations

import math
import shutil
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from pipeline.core import degrade, geometry, motion
from pipeline.core.errors import SynthstabError
from pipeline.evaluation.yardstick import conditions as weather
from pipeline.evaluation.yardstick.rendering import (Scene, pick_scenes, render_exact, render_views,
                                                     spline_coefficients, still_trajectory)
from pipeline.evaluation.yardstick.trajectory import DEFAULT_FPS, MotionSpec, Trajectory, make_trajectory
from pipeline.evaluation.fill_tables import FILLS, NAIVE, ORACLE, OURS, number, summarise
from pipeline.stabilizer import fill, warp

DEFAULT_SCENES = 2
DEFAULT_FRAMES = 90
DEFAULT_SIZE = (480, 270)
CONDITIONS = weather.CONDITIONS
#: Padding of the larger sensor on every side, as a fraction of the frame height (rounded up to even).
PAD_FRACTION = 0.1
#: A pixel is measured where the fill's weight of content not from the current frame exceeds this.
FILLED = 0.5
#: Video black (luma, TV range) of the ``black`` fill.
BLACK_Y = 16
#: Radius of the Telea inpainting (px).
INPAINT_RADIUS = 3
#: Frames rendered at once (bounds the float64 buffers of :func:`render_exact`).
_CHUNK = 8

# BT.709, TV range (what the yardstick's input encoding writes): Y = 16 + 219 * Y'.
_KR, _KB = 0.2126, 0.0722
_LUMA_BGR = np.array([_KB, 1.0 - _KR - _KB, _KR]) * (219.0 / 255.0)


# -- colour ------------------------------------------------------------------------------------

def luma(bgr: np.ndarray) -> np.ndarray:
    """BT.709 TV-range luma (float) of BGR values in 0-255 (last axis B, G, R)."""
    x = np.asarray(bgr)
    dtype = np.float64 if x.dtype == np.float64 else np.float32
    return x.astype(dtype) @ _LUMA_BGR.astype(dtype) + dtype(16.0)


def planes_from_bgr(bgr: np.ndarray) -> np.ndarray:
    """I420 planes (H * 3/2, W) uint8 of a BGR uint8 frame, BT.709 TV range, chroma averaged
    over each 2x2 block: a lossless stand-in for the encoded input (tests)."""
    f = np.asarray(bgr, dtype=np.float64)
    h, w = f.shape[:2]
    y_full = f @ np.array([_KB, 1.0 - _KR - _KB, _KR])
    cb = 128.0 + (224.0 / 255.0) * (f[..., 0] - y_full) / (2 * (1 - _KB))
    cr = 128.0 + (224.0 / 255.0) * (f[..., 2] - y_full) / (2 * (1 - _KR))
    y = 16.0 + (219.0 / 255.0) * y_full

    def q(a):
        return np.clip(np.rint(a), 0, 255).astype(np.uint8)

    u = cv2.resize(cb, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
    v = cv2.resize(cr, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
    return np.concatenate([q(y).reshape(-1), q(u).reshape(-1), q(v).reshape(-1)]).reshape(h * 3 // 2, w)


def luma_plane(planes: np.ndarray) -> np.ndarray:
    """The Y plane of I420 ``(H * 3/2, W)`` or 4:4:4 ``(3, H, W)`` planes."""
    arr = np.asarray(planes)
    if arr.ndim == 3:
        return arr[0]
    return arr[: arr.shape[0] * 2 // 3]


# -- the world on a larger sensor ---------------------------------------------------------------

def pad_px(height: int) -> int:
    """The larger sensor's padding on every side (even, so 4:2:0 crops stay whole)."""
    return int(2 * math.ceil(PAD_FRACTION * height / 2))


def shift(dx: float, dy: float | None = None) -> np.ndarray:
    dy = dx if dy is None else dy
    return np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]])


def sensor_footprint(traj: Trajectory, pad: int, margin_px: float = 4.0) -> tuple[float, float]:
    """Half extents (x, y) in still px about its centre that the padded sensor ever sees (the
    night's motion-blur times included), as :meth:`Trajectory.footprint` for the frame."""
    t = np.linspace(-1.0, traj.n_frames, 4 * (traj.n_frames + 2))
    back = np.linalg.inv(traj.recentred((0.0, 0.0)).frames_at(t))
    x0, y0, x1, y1 = -pad, -pad, traj.width - 1.0 + pad, traj.height - 1.0 + pad
    corners = np.array([[x0, y0, 1], [x1, y0, 1], [x0, y1, 1], [x1, y1, 1.0]])
    pts = np.einsum("nij,kj->nki", back, corners)[..., :2]
    return float(np.abs(pts[..., 0]).max() + margin_px), float(np.abs(pts[..., 1]).max() + margin_px)


def fit_scene_to_sensor(scene: Scene, traj: Trajectory, pad: int) -> Scene:
    """``scene`` with its still rescaled (from the source frame, as the yardstick's
    :func:`~pipeline.evaluation.yardstick.rendering.fit_still`) so the padded sensor never leaves it."""
    ex, ey = sensor_footprint(traj, pad)
    need_w, need_h = int(math.ceil(2 * ex + 1)), int(math.ceil(2 * ey + 1))
    source = scene.image if scene.source_image is None else scene.source_image
    h, w = source.shape[:2]
    scale = max(need_w / w, need_h / h)
    size = (int(math.ceil(w * scale)), int(math.ceil(h * scale)))
    still = cv2.resize(source, size, interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_CUBIC)
    return Scene(scene.key, still, scene.source, scene.frame_index, size[0] / w, source)


def render_clean_sensor(scene: Scene, traj: Trajectory, pad: int) -> np.ndarray:
    """(N, H + 2 pad, W + 2 pad, 3) uint8: the shaky frames on the larger sensor, exact geometry
    (the yardstick's :func:`~pipeline.evaluation.yardstick.rendering.render_clean`, padded)."""
    t = still_trajectory(scene.image, traj)
    maps = shift(pad) @ t.frames_at(np.arange(t.n_frames))
    coeffs = spline_coefficients(scene.image)
    ws, hs = t.width + 2 * pad, t.height + 2 * pad
    out = np.empty((t.n_frames, hs, ws, 3), np.uint8)
    for a in range(0, t.n_frames, _CHUNK):
        out[a:a + _CHUNK] = np.clip(render_exact(coeffs, maps[a:a + _CHUNK], ws, hs) + 0.5, 0, 255).astype(np.uint8)
    return out


def _night_sensor(scene: Scene, traj: Trajectory, pad: int, rng: np.random.Generator) -> np.ndarray:
    """The yardstick's night (:func:`~pipeline.evaluation.yardstick.conditions.render_night`:
    the lamp-lit still in linear light, motion-blurred, through the night sensor) on the
    padded sensor; the lamps are those of the unpadded frame (same scale, same draws)."""
    t = still_trajectory(scene.image, traj)
    linear = weather.lit_still(scene, t, rng)
    ws, hs = t.width + 2 * pad, t.height + 2 * pad
    out = np.empty((t.n_frames, hs, ws, 3), np.uint8)
    for i in range(t.n_frames):
        views = render_views(linear, shift(pad) @ t.frames_at(i + weather.NIGHT_OFFSETS), ws, hs,
                             interpolation=cv2.INTER_CUBIC)
        out[i] = degrade.night_sensor(views.mean(axis=0), rng)
    return out


def render_sensor(scene: Scene, traj: Trajectory, condition: str, pad: int, *, seed: int = 0,
                  clean: np.ndarray | None = None) -> np.ndarray:
    """(N, H + 2 pad, W + 2 pad, 3) uint8: the padded frames under ``condition``, seeded as the
    yardstick seeds it (``clean``: :func:`render_clean_sensor`'s output, to save rendering it)."""
    condition = weather.canonical(condition)
    rng = weather.condition_rng(seed, condition)
    if condition == "night":
        return _night_sensor(scene, traj, pad, rng)
    clean = render_clean_sensor(scene, traj, pad) if clean is None else clean
    return degrade.degrade(clean, condition, rng, fps=traj.fps)


def crop_sensor(sensor: np.ndarray, pad: int) -> np.ndarray:
    """The camera's own frames: the centre of the padded ones."""
    return np.ascontiguousarray(sensor[:, pad:sensor.shape[1] - pad, pad:sensor.shape[2] - pad])


# -- the truth -------------------------------------------------------------------------------------

def _grid(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    ys, xs = np.mgrid[0:height, 0:width].astype(np.float64)
    return xs, ys


def inside(matrix: np.ndarray, width: int, height: int, src_width: int, src_height: int) -> np.ndarray:
    """(height, width) bool: output pixels whose centre maps, by the inverse of ``matrix``
    (source -> output), inside the source's pixel-centre rectangle."""
    inv = np.linalg.inv(geometry.homogeneous(matrix))
    xs, ys = _grid(width, height)
    qx = inv[0, 0] * xs + inv[0, 1] * ys + inv[0, 2]
    qy = inv[1, 0] * xs + inv[1, 1] * ys + inv[1, 2]
    return (qx >= 0) & (qx <= src_width - 1) & (qy >= 0) & (qy <= src_height - 1)


def truth_luma(corrections: np.ndarray, *, width: int, height: int, pad: int, sensor: np.ndarray | None = None,
               still: np.ndarray | None = None, frames: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The truth (luma) of every output frame and where it is defined.

    Parameters
    ----------
    corrections : (N, 2|3, 3) shaky frame -> output maps ``C_i``.
    width, height : the output (= the camera's frame) size.
    pad : the larger sensor's padding.
    sensor : (N, H + 2 pad, W + 2 pad, 3) the padded frames under the condition: the truth is
        them at ``T(pad) C_i^-1 p`` (cubic B-spline); or
    still, frames : the still (BGR) and the still -> shaky frame maps ``F_i`` (its centred
        trajectory's): the truth is the still at ``(C_i F_i)^-1 p``, exact (clean weather;
        clipped to 0-255 as the frames are, not rounded).

    Returns
    -------
    truth : (N, H, W) float32 luma; valid : (N, H, W) bool, where the preimage lies on the
    padded sensor (the truth is defined; the other pixels are not scored).
    """
    c = geometry.homogeneous(corrections)
    n = len(c)
    ws, hs = width + 2 * pad, height + 2 * pad
    valid = np.stack([inside(ci @ shift(-pad), width, height, ws, hs) for ci in c])
    truth = np.empty((n, height, width), np.float32)
    if sensor is None:
        if still is None or frames is None:
            raise ValueError("truth_luma needs the padded sensor frames, or the still and its frame maps")
        coeffs = spline_coefficients(still)
        maps = c @ geometry.homogeneous(frames)
        for a in range(0, n, _CHUNK):  # clipped as the frames are, not rounded
            truth[a:a + _CHUNK] = luma(np.clip(render_exact(coeffs, maps[a:a + _CHUNK], width, height), 0, 255))
    else:
        for i in range(n):
            coeffs = spline_coefficients(luma(np.asarray(sensor[i], dtype=np.float64)))
            truth[i] = render_exact(coeffs, (c[i] @ shift(-pad))[None], width, height)[0, ..., 0]
    return truth, valid


# -- the fills --------------------------------------------------------------------------------------

@dataclass
class FillRun:
    """Our fill over a clip: output luma, the filled weight and each frame's stats."""

    y: np.ndarray        # (N, H, W) uint8
    filled: np.ndarray   # (N, H, W) float32
    stats: list = field(default_factory=list)


def usable_neighbours(i: int, n: int, ok: np.ndarray | None = None, cuts: np.ndarray | None = None) -> list[int]:
    """Frames ``j`` whose chain to ``i`` the stabilizer uses, in its order
    (:func:`pipeline.stabilizer.fill.neighbour_order`; none reached across a cut or a failed pair)."""
    out = []
    for off in fill.neighbour_order():
        j = i + off
        if not 0 <= j < n:
            continue
        lo, hi = min(i, j), max(i, j)
        if ok is not None and not np.all(ok[lo:hi]):
            continue
        if cuts is not None and np.any(cuts[lo:hi]):
            continue
        out.append(j)
    return out


def ours_fill(planes: Sequence[np.ndarray], corrections: np.ndarray, pairs: Sequence[np.ndarray], *,
              ok: np.ndarray | None = None, cuts: np.ndarray | None = None) -> FillRun:
    """:func:`pipeline.stabilizer.fill.fill_frame` over a clip, its sources as the driver builds
    them: ``C_i @ chain(j -> i)`` of the pair maps ``pairs[k]`` (frame k -> k + 1, 3x3)."""
    c = geometry.homogeneous(corrections)
    n = len(planes)
    pairs = [geometry.homogeneous(p) for p in pairs]
    ys, filled, stats = [], [], []
    for i in range(n):
        sources = [fill.Source(planes[j], (c[i] @ fill.chain_matrix(pairs, i, j))[:2])
                   for j in usable_neighbours(i, n, ok, cuts)]
        out, weight, st = fill.fill_frame(planes[i], c[i][:2], sources)
        ys.append(luma_plane(out).copy())
        filled.append(weight)
        stats.append(st)
    return FillRun(np.stack(ys), np.stack(filled), stats)


def exact_pairs(frames: np.ndarray) -> list[np.ndarray]:
    """Exact pair maps ``F_{k+1} F_k^-1`` (frame k -> frame k + 1) of still -> frame maps."""
    f = geometry.homogeneous(frames)
    return [f[k + 1] @ np.linalg.inv(f[k]) for k in range(len(f) - 1)]


def uncovered(matrix: np.ndarray, width: int, height: int) -> np.ndarray:
    """(H, W) bool: output pixels the current frame does not reach (centre outside it)."""
    return ~inside(matrix, width, height, width, height)


def naive_fills(planes: Sequence[np.ndarray], corrections: np.ndarray) -> dict[str, np.ndarray]:
    """The naive fills' output luma, (N, H, W) uint8 each (module docstring)."""
    c = geometry.homogeneous(corrections)
    out: dict[str, list] = {name: [] for name in NAIVE}
    previous = None
    for planes_i, ci in zip(planes, c):
        y = np.ascontiguousarray(luma_plane(planes_i))
        h, w = y.shape
        m = ci[:2]
        hole = uncovered(ci, w, h)
        replicate = luma_plane(warp.warp_planes(planes_i, m)).copy()
        black = cv2.warpAffine(y, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                               borderValue=BLACK_Y)
        keep = replicate.copy()
        keep[hole] = previous[hole] if previous is not None else BLACK_Y
        previous = keep
        inpainted = cv2.inpaint(replicate, hole.astype(np.uint8) * 255, INPAINT_RADIUS, cv2.INPAINT_TELEA)
        for name, img in (("black", black), ("keep", keep), ("inpaint", inpainted), ("replicate", replicate)):
            out[name].append(img)
    return {name: np.stack(v) for name, v in out.items()}


# -- the measures -----------------------------------------------------------------------------------

def ssim_map(a: np.ndarray, b: np.ndarray, *, peak: float = 255.0) -> np.ndarray:
    """SSIM (Wang et al. 2004: Gaussian window sigma 1.5, K1 0.01, K2 0.03) at every pixel."""
    a, b = a.astype(np.float32), b.astype(np.float32)
    c1, c2 = (0.01 * peak) ** 2, (0.03 * peak) ** 2

    def blur(x):
        return cv2.GaussianBlur(x, (11, 11), 1.5, borderType=cv2.BORDER_REFLECT)

    ma, mb = blur(a), blur(b)
    va, vb, cov = blur(a * a) - ma * ma, blur(b * b) - mb * mb, blur(a * b) - ma * mb
    return ((2 * ma * mb + c1) * (2 * cov + c2)) / ((ma * ma + mb * mb + c1) * (va + vb + c2))


def psnr_of(sq_error: float, count: int, peak: float = 255.0) -> float | None:
    """PSNR (dB) of a pooled squared error; None for no pixels, inf for none wrong."""
    if count == 0:
        return None
    mse = sq_error / count
    return float("inf") if mse == 0 else float(10.0 * math.log10(peak * peak / mse))


def _warp_into(img: np.ndarray, matrix: np.ndarray, *, nearest: bool = False) -> np.ndarray:
    h, w = img.shape
    return cv2.warpAffine(img, np.asarray(matrix, dtype=np.float64)[:2], (w, h),
                          flags=cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)


def score_clip(truth: np.ndarray, valid: np.ndarray, filled: np.ndarray, outputs: dict[str, np.ndarray],
               output_maps: np.ndarray, *, own: str = OURS) -> dict:
    """Every measure of one clip.

    Parameters
    ----------
    truth, valid : :func:`truth_luma`'s.
    filled : (N, H, W) our fill's weight of content not from the current frame.
    outputs : fill name -> (N, H, W) output luma.
    output_maps : (N, 3, 3) still (or any fixed world frame) -> output ``K_i``, for the flicker's
        motion compensation.
    own : the output whose own (unfilled) pixels give the ``own`` references.

    Returns
    -------
    ``{"filled_fraction", "beyond_fraction", "unscored_fraction", "fills": {name: {psnr,
    psnr_beyond, ssim, flicker}}, "own": {psnr, flicker}, "truth_flicker", "previous_truth_psnr"}``; ``psnr_beyond``
    is on the measured pixels wholly filled (``filled == 1``: beyond the current frame's
    edge, where no fill can show the frame's own content); ``previous_truth_psnr`` is the
    previous frame's truth, motion-compensated exactly, as a prediction of this one's at the
    measured pixels: what a perfect copy from the nearest neighbour would score (the world's
    own change, e.g. the weather, is all it misses).
    """
    n, h, w = truth.shape
    measured = (filled > FILLED) & valid
    own_px = (filled <= 0) & valid
    k = geometry.homogeneous(output_maps)
    beyond = (filled >= 1) & valid
    sums = {name: {"sq": 0.0, "sq_beyond": 0.0, "ssim": 0.0, "flick": 0.0} for name in outputs}
    own_sq, own_count = 0.0, 0
    counts, beyond_count, flick_count, own_flick, own_flick_count, truth_flick = 0, 0, 0, 0.0, 0, 0.0
    truth_prev_sq = 0.0
    truth_f = truth.astype(np.float32)
    for i in range(n):
        m, b = measured[i], beyond[i]
        counts += int(m.sum())
        beyond_count += int(b.sum())
        for name, y in outputs.items():
            yi = y[i].astype(np.float32)
            sums[name]["sq"] += float(np.sum((yi[m] - truth_f[i][m]) ** 2))
            sums[name]["sq_beyond"] += float(np.sum((yi[b] - truth_f[i][b]) ** 2))
            if m.any():
                t = np.where(valid[i], truth_f[i], yi)  # outside the truth (rare): no penalty from the window
                sums[name]["ssim"] += float(ssim_map(yi, t)[m].sum())
        if own in outputs:
            o = own_px[i]
            own_sq += float(np.sum((outputs[own][i].astype(np.float32)[o] - truth_f[i][o]) ** 2))
            own_count += int(o.sum())
        if i == 0:
            continue
        d = k[i] @ np.linalg.inv(k[i - 1])  # output i-1 -> output i
        reach = inside(d, w, h, w, h)
        before = _warp_into(valid[i - 1].astype(np.uint8), d, nearest=True) > 0
        mf = m & reach & before
        flick_count += int(mf.sum())
        change = (truth_f[i] - _warp_into(truth_f[i - 1], d))[mf]
        truth_flick += float(np.abs(change).sum())
        truth_prev_sq += float(np.sum(change ** 2))
        for name, y in outputs.items():
            diff = np.abs(y[i].astype(np.float32) - _warp_into(y[i - 1].astype(np.float32), d))
            sums[name]["flick"] += float(diff[mf].sum())
            if name == own:
                was_own = _warp_into((own_px[i - 1]).astype(np.uint8), d, nearest=True) > 0
                mo = own_px[i] & reach & was_own
                own_flick += float(diff[mo].sum())
                own_flick_count += int(mo.sum())
    fills = {name: {"psnr": psnr_of(s["sq"], counts), "psnr_beyond": psnr_of(s["sq_beyond"], beyond_count),
                    "ssim": s["ssim"] / counts if counts else None,
                    "flicker": s["flick"] / flick_count if flick_count else None} for name, s in sums.items()}
    wanted = int((filled > FILLED).sum())
    return {"filled_fraction": float(measured.mean()), "beyond_fraction": float(beyond.mean()),
            "unscored_fraction": float(1.0 - counts / wanted) if wanted else 0.0,
            "fills": fills,
            "own": {"psnr": psnr_of(own_sq, own_count),
                    "flicker": own_flick / own_flick_count if own_flick_count else None},
            "truth_flicker": truth_flick / flick_count if flick_count else None,
            "previous_truth_psnr": psnr_of(truth_prev_sq, flick_count)}


# -- the stabilizer end to end ------------------------------------------------------------------------

def plan_corrections(plan, width: int, height: int) -> np.ndarray:
    """(N, 3, 3) crop-free corrections of a plan: ``inv(crop_matrix(crop_i)) @ matrices[i]``
    (what :meth:`pipeline.stabilizer.rolling.RollingPlanner.correction` hands to the fill)."""
    m = geometry.homogeneous(plan.matrices)
    crops = plan.crops if plan.crops is not None else np.full(len(m), float(plan.crop))
    return np.stack([np.linalg.inv(warp.crop_matrix(float(r), width, height)) @ mi for r, mi in zip(crops, m)])


def track_pairs(track) -> list[np.ndarray]:
    """3x3 pair maps (frame k -> k + 1) of a motion track, one by one as the planner builds them."""
    return [geometry.homogeneous(motion.params_to_matrix(p, track.width, track.height)) for p in np.asarray(track.params)]


def _stats_difference(mine: list, theirs: list) -> dict:
    if len(mine) != len(theirs):
        return {"frames": len(theirs), "max_diff": None, "sources_differ": None}
    diff = max((max(abs(a.filled - b.filled), abs(a.interpolated - b.interpolated)) for a, b in zip(mine, theirs)),
               default=0.0)
    return {"frames": len(theirs), "max_diff": float(diff),
            "sources_differ": int(sum(a.sources != b.sources for a, b in zip(mine, theirs)))}


def _decoded_luma(path: Path, n: int) -> np.ndarray | None:
    from pipeline.core import video_io

    got = [luma_plane(p).copy() for p in video_io.iter_planes(path, max_frames=n)]
    return np.stack(got) if len(got) == n else None


def check_options(*, conditions: Sequence[str], n_scenes: int, width: int, height: int, n_frames: int,
                  motion_method: str) -> list[str]:
    """The canonical conditions; :class:`SynthstabError` for anything the benchmark cannot run."""
    from pipeline.core import catalogue

    if not conditions:
        raise SynthstabError("no conditions given")
    names = list(dict.fromkeys(weather.canonical(c) for c in conditions))
    if n_scenes < 1:
        raise SynthstabError(f"--scenes must be at least 1, got {n_scenes}")
    if width % 2 or height % 2 or width < 32 or height < 32:
        raise SynthstabError(f"the size must be even and at least 32x32 (4:2:0 video), got {width}x{height}")
    if n_frames < 3:
        raise SynthstabError(f"--frames must be at least 3, got {n_frames}")
    if motion_method not in catalogue.ESTIMATORS:
        raise SynthstabError(f"unknown motion estimator {motion_method!r}; choose from "
                             f"{', '.join(sorted(catalogue.ESTIMATORS))}")
    return names


@dataclass
class FullFrameRun:
    """The stabilizer run end to end in full-frame mode, and our fill recomputed from its plan."""

    result: object           # the driver's StabilizationResult
    planes: list             # the decoded input planes, as many as the plan has frames
    corrections: np.ndarray  # (N, 3, 3) crop-free corrections C_i
    ours: FillRun
    out_path: Path

    @property
    def n(self) -> int:
        return len(self.planes)


def stabilize_full_frame(video: Path, out_path: Path, *, motion_method: str, weights=None,
                         lookahead="auto") -> FullFrameRun:
    """``stabilize_video(..., fill_mode="neighbours")`` on ``video``, then our fill recomputed
    from its plan on the decoded input planes (module docstring: "ours")."""
    from pipeline.core import video_io
    from pipeline.stabilizer.driver import stabilize_video

    planes = list(video_io.iter_planes(video))
    result = stabilize_video(video, out_path, motion_method=motion_method, weights=weights, fill_mode="neighbours",
                             lookahead=lookahead)
    n = min(len(planes), len(result.plan.matrices))
    planes = planes[:n]
    corr = plan_corrections(result.plan, result.info.width, result.info.height)[:n]
    cuts = np.asarray(result.plan.cuts, dtype=bool) if result.plan.cuts is not None else None
    if cuts is not None and len(cuts) != n - 1:
        cuts = None
    ours = ours_fill(planes, corr, track_pairs(result.track), ok=np.asarray(result.track.ok, dtype=bool), cuts=cuts)
    return FullFrameRun(result, planes, corr, ours, Path(out_path))


def fill_row(run: FullFrameRun, scores: dict, valid: np.ndarray, **fields) -> dict:
    """One table row: ``fields``, the scores, our fill's summary and the checks of our
    recomputation against the run (its fill stats; its encoded output on the measured pixels)."""
    ours = run.ours
    decoded = _decoded_luma(run.out_path, run.n)
    driver_db = None
    if decoded is not None:
        m = (ours.filled > FILLED) & valid
        err = (decoded.astype(np.float32) - ours.y.astype(np.float32))[m]
        driver_db = psnr_of(float(np.sum(err ** 2)), int(m.sum()))
    return {**fields, "frames": run.n, "crop": float(run.result.plan.crop), **scores,
            "fill": {"weight": float(np.mean(ours.filled)),
                     "interpolated": float(np.mean([s.interpolated for s in ours.stats])),
                     "sources": float(np.mean([s.sources for s in ours.stats]))},
            "driver": {**_stats_difference(ours.stats, run.result.fill_stats), "output_psnr_db": driver_db}}


def measure_condition(scene: Scene, traj: Trajectory, condition: str, work: Path, *, pad: int, seed: int,
                      clean_sensor: np.ndarray, motion_method: str, weights=None, oracle: bool = True,
                      lookahead="auto") -> dict:
    """One row: ``scene`` under ``condition``, stabilized end to end and scored (module docstring)."""
    from pipeline.evaluation.yardstick.run import write_input

    w, h = traj.width, traj.height
    sensor = render_sensor(scene, traj, condition, pad, seed=seed, clean=clean_sensor)
    video = write_input(crop_sensor(sensor, pad), work / "input.mp4", fps=traj.fps)
    run = stabilize_full_frame(video, work / "ours.mp4", motion_method=motion_method, weights=weights,
                               lookahead=lookahead)
    n, corr = run.n, run.corrections
    outputs = {OURS: run.ours.y}
    frames = still_trajectory(scene.image, traj).frames_at(np.arange(n))
    if oracle:
        outputs[ORACLE] = ours_fill(run.planes, corr, exact_pairs(frames)).y
    outputs.update(naive_fills(run.planes, corr))
    if condition == "normal":
        truth, valid = truth_luma(corr, width=w, height=h, pad=pad, still=scene.image, frames=frames)
    else:
        truth, valid = truth_luma(corr, width=w, height=h, pad=pad, sensor=sensor[:n])
    scores = score_clip(truth, valid, run.ours.filled, outputs, corr @ geometry.homogeneous(frames))
    return fill_row(run, scores, valid, scene=scene.key, condition=condition)


def run_fill_benchmark(*, conditions: Sequence[str] = CONDITIONS, n_scenes: int = DEFAULT_SCENES,
                       scenes: Sequence[str] | None = None, videos=None, seed: int = 0,
                       width: int = DEFAULT_SIZE[0], height: int = DEFAULT_SIZE[1], n_frames: int = DEFAULT_FRAMES,
                       fps: float = DEFAULT_FPS, spec: MotionSpec | None = None, motion_method: str | None = None,
                       weights=None, oracle: bool = True, lookahead="auto", json_path=None,
                       quiet: bool = False) -> dict:
    """Run the benchmark; return (and optionally write as strict JSON) ``{"config", "scenes",
    "rows", "summary"}``. Scenes are the yardstick's (:func:`pick_scenes`, per-scene shake
    seeded ``seed * 1000 + k`` as the yardstick does); the table is :func:`format_tables`'."""
    from pipeline.core import catalogue
    from pipeline.core.atomic import atomic_write_json

    motion_method = motion_method or catalogue.DEFAULT_ESTIMATOR
    names = check_options(conditions=conditions, n_scenes=n_scenes, width=width, height=height,
                          n_frames=n_frames, motion_method=motion_method)
    pad = pad_px(height)
    base = make_trajectory(width, height, n_frames, fps=fps, spec=spec, seed=seed)
    chosen = pick_scenes(base, n=n_scenes, seed=seed, videos=videos, keys=scenes)
    rows: list[dict] = []
    work_root = Path(tempfile.mkdtemp(prefix="synthstab-fill-"))
    try:
        for si, scene in enumerate(chosen):
            traj = make_trajectory(width, height, n_frames, fps=fps, spec=spec, seed=seed * 1000 + si)
            scene = chosen[si] = fit_scene_to_sensor(scene, traj, pad)
            clean = render_clean_sensor(scene, traj, pad)
            for condition in names:
                work = work_root / f"{si}-{condition}"
                work.mkdir(parents=True, exist_ok=True)
                row = measure_condition(scene, traj, condition, work, pad=pad, seed=seed * 1000 + si,
                                        clean_sensor=clean, motion_method=motion_method, weights=weights,
                                        oracle=oracle, lookahead=lookahead)
                rows.append(row)
                shutil.rmtree(work, ignore_errors=True)
                if not quiet:
                    f = row["fills"]
                    print(f"fill-benchmark: {scene.key} / {condition}: filled {row['filled_fraction']:.3f}, "
                          + ", ".join(f"{k} {number(v['psnr'], 1)} dB" for k, v in f.items()), file=sys.stderr)
    finally:
        shutil.rmtree(work_root, ignore_errors=True)
    results = {"config": {"conditions": names, "scenes": n_scenes, "seed": seed, "width": width, "height": height,
                          "frames": n_frames, "fps": fps, "motion": motion_method, "lookahead": lookahead,
                          "pad_px": pad, "filled_threshold": FILLED, "fills": list(outputs_of(oracle)),
                          "shake": vars(spec or MotionSpec())},
               "scenes": [{"key": s.key, "source": s.source, "frame": s.frame_index, "scale": s.scale}
                          for s in chosen],
               "rows": rows, "summary": summarise(rows)}
    if json_path:
        atomic_write_json(json_path, results)
    return results


def outputs_of(oracle: bool) -> tuple[str, ...]:
    return FILLS if oracle else tuple(f for f in FILLS if f != ORACLE)
