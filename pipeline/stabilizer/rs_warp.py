"""The rolling-shutter warp: a correction per input row, interpolated between sample rows.

Under a rolling shutter each input row was exposed at its own instant, so each needs its own
correction: rectify the row to the frame's mid-exposure instant, then apply the frame's
stabilizing correction (and the crop). The corrections are given at ``K`` sample rows of the
input frame as ``(K, 2, 3)`` input -> output pixel maps (:func:`rectifying_corrections`
makes them from the camera path) and interpolated linearly in the input row between the
sample rows (continued along the end segments beyond the first and last), so the warp is
continuous: no seams.

The warp is backward: an output pixel ``q`` samples the input at the ``p`` with
``A(p_y) p = q``, found by a few fixed-point steps (:func:`backward_points`; the
corrections vary slowly with the row, so it converges in two or three). The maps are
computed on a coarse grid of output pixels and resized (they are smooth), then
``cv2.remap`` samples each plane; planes follow :mod:`pipeline.stabilizer.warp`'s
conventions (I420 ``(H * 3/2, W)`` with chroma sited at luma ``2 c + 0.5``, 4:4:4
``(3, H, W)``, or a single ``(H, W[, C])`` image).
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.core import geometry, motion
from pipeline.stabilizer.warp import crop_matrix

#: Output pixels between the nodes of the coarse map grid (the maps are smooth in x and
#: piecewise linear in y between sample rows, so bilinear resizing loses < 0.01 px).
GRID_STEP = 8
#: Fixed-point steps of the backward map.
BACKWARD_STEPS = 3


def rectifying_corrections(delta: np.ndarray, row_samples: np.ndarray, reference_sample: np.ndarray,
                           width: int, height: int, *, crop: float = 1.0) -> np.ndarray:
    """Per-row corrections that rectify each row to the reference instant, then stabilize.

    Row ``k`` was drawn by the camera at path value ``row_samples[k]``; the frame's
    stabilizing correction ``delta`` (``smooth - raw``, :mod:`pipeline.core.motion`'s
    additive coordinates) refers to the camera at ``reference_sample`` (the frame's
    mid-exposure instant). The row's correction is
    ``delta + (reference_sample - row_samples[k])``, composed with the crop zoom.

    Parameters
    ----------
    delta : (4,) additive correction of the frame (``plan.delta[i]``).
    row_samples : (K, 4) camera path at the sample rows' exposure times.
    reference_sample : (4,) camera path at the frame's reference instant.
    width, height : frame size (px).
    crop : crop ratio in (0, 1] (:func:`pipeline.stabilizer.warp.crop_matrix`).

    Returns
    -------
    (K, 2, 3) float64 input -> output pixel maps.
    """
    delta = np.asarray(delta, dtype=np.float64).reshape(4)
    rows = np.asarray(row_samples, dtype=np.float64).reshape(-1, 4)
    ref = np.asarray(reference_sample, dtype=np.float64).reshape(4)
    corrections = motion.additive_to_matrix(delta[None] + ref[None] - rows, width, height)
    return (crop_matrix(crop, width, height)[None] @ geometry.homogeneous(corrections))[:, :2, :]


def _check_bands(matrices: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    m = np.asarray(matrices, dtype=np.float64).reshape(-1, 2, 3)
    r = np.asarray(rows, dtype=np.float64).reshape(-1)
    if len(m) != len(r) or len(m) == 0:
        raise ValueError(f"need one sample row per matrix, got {len(m)} matrices and {len(r)} rows")
    if len(r) > 1 and np.any(np.diff(r) <= 0):
        raise ValueError("sample rows must increase")
    return m, r


def _row_coefficients(m: np.ndarray, r: np.ndarray):
    """``y -> (n, 6)`` the corrections' coefficients ``[a b tx c d ty]`` at input rows ``y``:
    linear between sample rows, continued along the end segments beyond them (per segment,
    its start row's coefficients and their slope: one gather per call)."""
    coef = m.reshape(len(m), 6)
    if len(r) == 1:
        return lambda y: np.broadcast_to(coef[0], (len(y), 6))
    slope = np.diff(coef, axis=0) / np.diff(r)[:, None]

    def at(y: np.ndarray) -> np.ndarray:
        k = np.clip(np.searchsorted(r, y) - 1, 0, len(r) - 2)
        return coef[k] + (y - r[k])[:, None] * slope[k]

    return at


def matrices_at_rows(matrices: np.ndarray, rows: np.ndarray, y) -> np.ndarray:
    """(n, 2, 3) corrections at input rows ``y``: linear between sample rows, and beyond them
    continued along the end segments (no kink at the frame's edge rows: the coarse map grid
    has nodes just outside the plane, and a kink there would bend the rows inside)."""
    m, r = _check_bands(matrices, rows)
    y = np.asarray(y, dtype=np.float64).reshape(-1)
    return _row_coefficients(m, r)(y).reshape(-1, 2, 3).copy()


def backward_points(points: np.ndarray, matrices: np.ndarray, rows: np.ndarray, *,
                    steps: int = BACKWARD_STEPS) -> np.ndarray:
    """Input positions ``p`` that the per-row warp sends to output ``points``: ``A(p_y) p = q``.

    Parameters
    ----------
    points : (n, 2) output pixel positions ``q``.
    matrices : (K, 2, 3) input -> output maps at the sample ``rows``.
    rows : (K,) increasing input rows (px) of the samples.

    Returns
    -------
    (n, 2) float64 input positions.
    """
    m, r = _check_bands(matrices, rows)
    q = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    at = _row_coefficients(m, r)
    qx, qy = q[:, 0], q[:, 1]

    def solve(c: np.ndarray) -> np.ndarray:  # (n, 6) maps [a b tx; c d ty] inverted at q
        a, b, tx, cc, d, ty = c.T
        det = a * d - b * cc
        x, y = qx - tx, qy - ty
        return np.column_stack([(d * x - b * y) / det, (-cc * x + a * y) / det])

    p = solve(np.broadcast_to(at(np.array([0.5 * (r[0] + r[-1])])), (len(q), 6)))
    for _ in range(steps if len(r) > 1 else 0):  # the row an output pixel comes from fixes its correction
        p = solve(at(p[:, 1]))
    return p


def plane_maps(matrices: np.ndarray, rows: np.ndarray, width: int, height: int, *, subsample: int = 1,
               step: int = GRID_STEP) -> tuple[np.ndarray, np.ndarray]:
    """``cv2.remap`` maps (float32, ``(height // subsample, width // subsample)`` each) of a plane.

    ``matrices`` and ``rows`` are in luma pixels; a plane subsampled by 2 (4:2:0 chroma)
    holds sample ``c`` at luma ``2 c + 0.5`` (:func:`pipeline.stabilizer.warp.chroma_matrix`).
    The maps are exact on nodes every ``step`` plane pixels, at ``(j + 1/2) step - 1/2``
    (with a ring of nodes outside the plane), and bilinear in between: that is exactly
    what ``cv2.resize`` by the factor ``step`` computes from the nodes (float weights, no
    quantisation), so the dense maps cost one resize each.
    """
    pw, ph = width // subsample, height // subsample
    if step <= 1:
        gx, gy = np.arange(pw, dtype=np.float64), np.arange(ph, dtype=np.float64)
    else:
        gx = (np.arange(-1, -(-pw // step) + 1) + 0.5) * step - 0.5
        gy = (np.arange(-1, -(-ph // step) + 1) + 0.5) * step - 0.5
    xx, yy = np.meshgrid(gx, gy)
    q = np.column_stack([xx.ravel(), yy.ravel()])
    if subsample != 1:
        q = q * subsample + 0.5 * (subsample - 1)
    p = backward_points(q, matrices, rows)
    if subsample != 1:
        p = (p - 0.5 * (subsample - 1)) / subsample
    px = p[:, 0].reshape(xx.shape).astype(np.float32)
    py = p[:, 1].reshape(xx.shape).astype(np.float32)
    if step <= 1:
        return px, py

    def dense(nodes: np.ndarray) -> np.ndarray:
        big = cv2.resize(nodes, (nodes.shape[1] * step, nodes.shape[0] * step), interpolation=cv2.INTER_LINEAR)
        return np.ascontiguousarray(big[step:step + ph, step:step + pw])

    return dense(px), dense(py)


def _chroma_maps(luma: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """4:2:0 chroma maps from the luma maps: chroma sample ``c`` sits at luma ``2 c + 0.5``, the
    centre of a 2x2 luma block, where the (locally affine) map is the block's mean; in chroma
    pixels ``(p - 0.5) / 2``."""
    h, w = luma[0].shape
    return tuple(((cv2.resize(m, (w // 2, h // 2), interpolation=cv2.INTER_AREA) - 0.5) * 0.5).astype(np.float32)
                 for m in luma)


def _remap(plane: np.ndarray, maps: tuple[np.ndarray, np.ndarray], out: np.ndarray | None = None) -> np.ndarray:
    return cv2.remap(np.ascontiguousarray(plane), maps[0], maps[1], interpolation=cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE, dst=out)


def warp_frame_rolling(frame: np.ndarray, matrices: np.ndarray, rows: np.ndarray, *,
                       step: int = GRID_STEP) -> np.ndarray:
    """Warp one (H, W) or (H, W, C) image with per-row corrections, same output size."""
    h, w = frame.shape[:2]
    return _remap(frame, plane_maps(matrices, rows, w, h, step=step))


def warp_planes_rolling(frame: np.ndarray, matrices: np.ndarray, rows: np.ndarray, *,
                        step: int = GRID_STEP) -> np.ndarray:
    """:func:`pipeline.stabilizer.warp.warp_planes` with per-row corrections.

    Parameters
    ----------
    frame : I420 ``(H * 3/2, W)`` (8 or 16 bit, even H and W) or 4:4:4 ``(3, H, W)`` planes.
    matrices : (K, 2, 3) input -> output luma-pixel maps at the sample ``rows``.
    rows : (K,) increasing input rows (luma px).

    Returns
    -------
    Planes of the input's shape and dtype.
    """
    arr = np.asarray(frame)
    if arr.ndim == 3 and arr.shape[0] == 3:
        h, w = arr.shape[1:]
        maps = plane_maps(matrices, rows, w, h, step=step)
        out = np.empty_like(arr)
        for k in range(3):
            _remap(arr[k], maps, out[k])
        return out
    if arr.ndim != 2 or arr.shape[0] % 3:
        raise ValueError(f"expected I420 (H * 3/2, W) or 4:4:4 (3, H, W) planes, got shape {arr.shape}")
    rows_total, w = arr.shape
    h = rows_total * 2 // 3
    if h % 2 or w % 2:
        raise ValueError(f"I420 needs an even frame size, got {w}x{h}")
    hc, wc = h // 2, w // 2
    src, out = np.ascontiguousarray(arr).reshape(-1), np.empty(arr.size, dtype=arr.dtype)
    luma = plane_maps(matrices, rows, w, h, step=step)
    chroma = _chroma_maps(luma)
    offset = 0
    for (ph, pw), maps in (((h, w), luma), ((hc, wc), chroma), ((hc, wc), chroma)):
        size = ph * pw
        _remap(src[offset:offset + size].reshape(ph, pw), maps, out[offset:offset + size].reshape(ph, pw))
        offset += size
    return out.reshape(rows_total, w)


def border_rows(matrices: np.ndarray, rows: np.ndarray, width: int, height: int, *,
                tolerance: float = 0.5, samples: int = 16) -> bool:
    """Whether the output frame shows a border: some output edge pixel samples the input more
    than ``tolerance`` px outside it."""
    xs = np.linspace(0.0, width - 1.0, samples)
    ys = np.linspace(0.0, height - 1.0, samples)
    edge = np.vstack([np.column_stack([xs, np.zeros_like(xs)]), np.column_stack([xs, np.full_like(xs, height - 1.0)]),
                      np.column_stack([np.zeros_like(ys), ys]), np.column_stack([np.full_like(ys, width - 1.0), ys])])
    p = backward_points(edge, matrices, rows)
    lo, hi = -tolerance, np.array([width - 1.0, height - 1.0]) + tolerance
    return bool(((p < lo) | (p > hi)).any())


def sample_rows(height: int, n_rows: int = 16) -> np.ndarray:
    """(n_rows,) input rows (px) where the per-row corrections are sampled, first to last row."""
    return np.linspace(0.0, height - 1.0, max(int(n_rows), 2))


def plan_corrections(path, delta: np.ndarray, crops, width: int, height: int, *,
                     n_rows: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Per-row corrections of every frame: rectify to mid-exposure, then the plan's correction.

    Parameters
    ----------
    path : :class:`pipeline.estimation.rolling_shutter.ShutterPath` of the clip.
    delta : (N, 4) the plan's additive corrections (``plan.delta``).
    crops : one crop ratio, or (N,) per frame (``plan.crops`` when not None).
    width, height : the video's frame size (px).
    n_rows : sample rows per frame (:func:`sample_rows`).

    Returns
    -------
    matrices : (N, n_rows, 2, 3) input -> output maps; rows : (n_rows,) their input rows.
    """
    delta = np.asarray(delta, dtype=np.float64).reshape(-1, 4)
    crops = np.broadcast_to(np.asarray(crops, dtype=np.float64), (len(delta),))
    rows = sample_rows(height, n_rows)
    out = np.empty((len(delta), len(rows), 2, 3))
    for i, d in enumerate(delta):
        samples = path.at(path.row_times(i, rows, height))
        reference = path.at(path.mid_exposure(i))[0]
        out[i] = rectifying_corrections(d, samples, reference, width, height, crop=float(crops[i]))
    return out, rows


def rectification_margin(path, n_frames: int, width: int, height: int, *, n_rows: int = 16) -> float:
    """The most (px) the rectification moves any frame corner beyond the frame's own correction.

    The planner keeps the crop window inside each frame's similarity-corrected input; the
    per-row rectification (``c(mid) - c(row)``) then moves rows by up to this much more,
    so a window this many pixels smaller on each side keeps every row covered.

    Parameters
    ----------
    path : :class:`pipeline.estimation.rolling_shutter.ShutterPath` of the clip.
    n_frames : frames of the clip.
    width, height : the video's frame size (px).
    """
    if path.readout <= 0.0 or n_frames == 0:
        return 0.0
    rows = sample_rows(height, n_rows)
    frames = np.arange(n_frames)
    samples = path.at(path.row_times(frames[:, None], rows[None, :], height).reshape(-1)).reshape(n_frames, -1, 4)
    offsets = path.at(path.mid_exposure(frames))[:, None, :] - samples             # (N, R, 4) additive
    maps = motion.additive_to_matrix(offsets, width, height)                        # (N, R, 2, 3)
    corners = np.array([[0.0, 0.0], [width - 1.0, 0.0], [0.0, height - 1.0], [width - 1.0, height - 1.0]])
    moved = np.einsum("nrij,kj->nrki", maps[..., :2], corners) + maps[..., None, :, 2]
    return float(np.linalg.norm(moved - corners, axis=-1).max())
