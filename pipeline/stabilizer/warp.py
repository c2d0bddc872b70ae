"""Warp and crop: per-frame corrections -> output frames with no border showing.

The output frame has the input's size. A crop ratio ``r`` in (0, 1] keeps the centred
window of ``r * W`` by ``r * H`` (same aspect) of the corrected frame and scales it back
to ``W x H``; correction and crop are composed into one ``cv2.warpAffine`` per frame.

The planner (:mod:`pipeline.stabilizer.planner`) keeps the window inside every corrected
frame by construction; :func:`max_crop_ratio` is the exact check it verifies against, and
:func:`limit_corrections` (a frame's correction scaled towards the identity, in additive
coordinates, by the largest factor ``alpha`` in [0, 1] that keeps the window inside, optionally
eased over time) is its last safety net for the odd frame its linearised window let slip.
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.core import geometry, motion


def _half_extents(width: int, height: int) -> np.ndarray:
    return np.array([(width - 1) / 2.0, (height - 1) / 2.0])


def max_crop_ratio(corrections: np.ndarray, width: int, height: int) -> np.ndarray:
    """Largest centred crop ratio per frame whose window stays inside the input frame.

    Parameters
    ----------
    corrections : (N, 2, 3) pixel-space matrices mapping input to corrected coordinates.
    width, height : int

    Returns
    -------
    (N,) ratios in [0, 1] (0 when even the centre maps outside the frame).
    """
    m = np.asarray(corrections, dtype=np.float64).reshape(-1, 2, 3)
    a_inv = np.linalg.inv(m[:, :, :2])                                   # (N, 2, 2)
    c = motion.image_centre(width, height)
    base = np.einsum("nij,nj->ni", a_inv, c[None] - m[:, :, 2])          # input point of window centre
    signs = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]], dtype=np.float64)
    dirs = signs * _half_extents(width, height)                          # (4, 2) corner offsets at r=1
    step = np.einsum("nij,kj->nki", a_inv, dirs)                          # (N, 4, 2) d p / d r
    lo, hi = np.zeros(2), np.array([width - 1.0, height - 1.0])
    inside = np.all((base >= lo - 1e-9) & (base <= hi + 1e-9), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        # base + r * step within [lo, hi]  =>  r <= (hi - base)/step if step > 0, (lo - base)/step if step < 0
        limit = np.where(step > 0, (hi - base[:, None]) / step, np.where(step < 0, (lo - base[:, None]) / step, np.inf))
    r = np.clip(limit.reshape(len(m), -1).min(axis=1), 0.0, 1.0)
    return np.where(inside, r, 0.0)


def limit_corrections(delta: np.ndarray, crop: float, width: int, height: int, *,
                      smooth_frames: int = 15, iterations: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """Scale corrections down so the crop window of ratio ``crop`` never leaves the frame.

    Parameters
    ----------
    delta : (N, 4) additive corrections ``smooth_path - raw_path``.
    crop : float in (0, 1].
    smooth_frames : int
        Temporal support over which the limiting factor is eased in and out.

    Returns
    -------
    limited : (N, 4) additive corrections.
    alpha : (N,) factors applied (1 = unchanged).
    """
    delta = np.asarray(delta, dtype=np.float64).reshape(-1, 4)

    def fits(alpha: np.ndarray) -> np.ndarray:
        mats = motion.additive_to_matrix(delta * alpha[:, None], width, height)
        return max_crop_ratio(mats, width, height) >= crop - 1e-9

    alpha = np.ones(len(delta))
    bad = ~fits(alpha)
    if not bad.any():
        return delta.copy(), alpha
    lo, hi = np.zeros(len(delta)), np.ones(len(delta))
    for _ in range(iterations):  # per-frame bisection on alpha, vectorised
        mid = (lo + hi) / 2
        ok = fits(mid)
        lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
    alpha = np.where(bad, lo, 1.0)
    if smooth_frames > 1 and len(alpha) > 1:
        eased = _ease(alpha, smooth_frames)
        alpha = np.minimum(eased, alpha)  # easing may never exceed what fits
    return delta * alpha[:, None], alpha


def _ease(alpha: np.ndarray, frames: int) -> np.ndarray:
    """Running minimum over +-``frames``, then a Gaussian (sigma ``frames / 2``), edges held.

    numpy only: scipy.ndimage would add ~0.3 s to every CLI start."""
    padded = np.pad(alpha, frames, mode="edge")
    low = np.lib.stride_tricks.sliding_window_view(padded, 2 * frames + 1).min(axis=1)
    sigma = frames / 2
    radius = int(4 * sigma + 0.5)
    kernel = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    return np.convolve(np.pad(low, radius, mode="edge"), kernel / kernel.sum(), mode="valid")


def crop_matrix(crop: float, width: int, height: int) -> np.ndarray:
    """3x3 zoom by ``1 / crop`` about the image centre (crop window -> full frame)."""
    c = motion.image_centre(width, height)
    z = 1.0 / crop
    return np.array([[z, 0, c[0] * (1 - z)], [0, z, c[1] * (1 - z)], [0, 0, 1.0]])


def output_matrices(corrections: np.ndarray, crop: float | np.ndarray, width: int, height: int) -> np.ndarray:
    """Compose corrections with the crop zoom: (N, 2, 3) input -> output pixel maps
    (``crop`` one ratio, or one per frame)."""
    m = np.asarray(corrections, dtype=np.float64).reshape(-1, 2, 3)
    full = geometry.homogeneous(m)
    if np.ndim(crop) == 0:
        return (crop_matrix(crop, width, height)[None] @ full)[:, :2, :]
    zooms = np.stack([crop_matrix(float(r), width, height) for r in np.asarray(crop).reshape(-1)])
    return (zooms @ full)[:, :2, :]


def warp_frame(frame: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """Warp one (H, W, C) frame with a 2x3 input -> output matrix, same output size."""
    h, w = frame.shape[:2]
    return cv2.warpAffine(frame, np.asarray(matrix, dtype=np.float64), (w, h), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REPLICATE)


def chroma_matrix(matrix: np.ndarray) -> np.ndarray:
    """The 2x3 map of a luma-pixel matrix on 4:2:0 chroma planes (half size each way).

    Chroma sample ``c`` sits at luma position ``2 c + 0.5`` (centre siting; H.264's default
    left siting differs by a quarter luma pixel, far below what a warp of a few percent
    moves it), so ``M_c(c) = (M (2 c + 0.5) - 0.5) / 2``.
    """
    s = np.array([[2.0, 0.0, 0.5], [0.0, 2.0, 0.5], [0.0, 0.0, 1.0]])
    full = geometry.homogeneous(np.reshape(matrix, (2, 3)))
    return (np.linalg.inv(s) @ full @ s)[:2]


def warp_yuv420(frame: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """:func:`warp_frame` for an I420 frame of shape (H * 3 / 2, W) (even H and W).

    The buffer holds the Y plane (H, W), then U and V (H/2, W/2 each), back to back. Each
    plane is warped where it lies (chroma with :func:`chroma_matrix`), so no colour
    conversion is needed around the warp, and half the samples of a BGR frame are
    interpolated.
    """
    rows, w = frame.shape
    h = rows * 2 // 3
    hc, wc = h // 2, w // 2
    src, out = np.ascontiguousarray(frame).reshape(-1), np.empty(frame.size, dtype=frame.dtype)
    m = np.asarray(matrix, dtype=np.float64)
    mc = chroma_matrix(m)
    offset = 0
    for (ph, pw), pm in (((h, w), m), ((hc, wc), mc), ((hc, wc), mc)):
        size = ph * pw
        cv2.warpAffine(src[offset:offset + size].reshape(ph, pw), pm, (pw, ph),
                       dst=out[offset:offset + size].reshape(ph, pw), flags=cv2.INTER_LINEAR,
                       borderMode=cv2.BORDER_REPLICATE)
        offset += size
    return out.reshape(rows, w)


def warp_planes(frame: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """:func:`warp_frame` for planes as the video I/O carries them
    (:class:`pipeline.core.video_io.PlaneLayout`): I420 ``(H * 3/2, W)`` (8 or 16 bit),
    warped by :func:`warp_yuv420`, or 4:4:4 ``(3, H, W)``, each plane with ``matrix``."""
    arr = np.asarray(frame)
    if arr.ndim == 2:
        return warp_yuv420(arr, matrix)
    if arr.ndim != 3 or arr.shape[0] != 3:
        raise ValueError(f"expected I420 (H * 3/2, W) or 4:4:4 (3, H, W) planes, got shape {arr.shape}")
    m = np.asarray(matrix, dtype=np.float64)
    out = np.empty_like(arr)
    h, w = arr.shape[1:]
    for k in range(3):
        cv2.warpAffine(np.ascontiguousarray(arr[k]), m, (w, h), dst=out[k], flags=cv2.INTER_LINEAR,
                       borderMode=cv2.BORDER_REPLICATE)
    return out
