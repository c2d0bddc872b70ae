"""Registration of an output frame to its known intended view (for methods that do not
report their transforms, and to check those that do).

DIS flow gives a first similarity; Gauss-Newton on the 4 similarity parameters refines it
at exact sub-pixel positions (cubic B-spline sampling, :func:`register_similarity`).
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.core import geometry, motion

#: Minimum normalised correlation of a registered frame with its reference; below it the
#: frame counts as failed (NaN) rather than as a wrong measurement.
MIN_CORRELATION = 0.9


def _flow_start(reference: np.ndarray, moving: np.ndarray, mask: np.ndarray | None) -> np.ndarray | None:
    """A first similarity reference -> moving: DIS flow on a grid, RANSAC (None when too few points)."""
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    ref8 = np.clip(reference, 0, 255).astype(np.uint8)
    mov8 = np.clip(moving, 0, 255).astype(np.uint8)
    flow = dis.calc(ref8, mov8, None)
    h, w = reference.shape
    ys, xs = np.mgrid[4:h - 4:6, 4:w - 4:6]
    src = np.column_stack([xs.ravel(), ys.ravel()]).astype(np.float32)
    dst = src + flow[ys.ravel(), xs.ravel()]
    if mask is not None:
        xi, yi = np.round(dst[:, 0]).astype(int), np.round(dst[:, 1]).astype(int)
        inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
        keep = np.zeros(len(src), bool)
        keep[inside] = mask[yi[inside], xi[inside]] > 0
        src, dst = src[keep], dst[keep]
    if len(src) < 8:
        return None
    m, _ = cv2.estimateAffinePartial2D(src, dst, method=cv2.RANSAC, ransacReprojThreshold=1.0)
    return m


def _similarity_update(dp: np.ndarray, c: np.ndarray) -> np.ndarray:
    """3x3 of ``p' = [[1 + da, -db], [db, 1 + da]] (p - c) + c + (dtx, dty)``."""
    m = np.array([[1.0 + dp[0], -dp[1], 0.0], [dp[1], 1.0 + dp[0], 0.0], [0.0, 0.0, 1.0]])
    m[:2, 2] = c - m[:2, :2] @ c + dp[2:4]
    return m


def _refine(reference: np.ndarray, moving: np.ndarray, mask: np.ndarray | None, start: np.ndarray, *,
            sigma: float, stride: int, iterations: int, tol: float = 1e-4, margin: int = 3
            ) -> tuple[np.ndarray, float]:
    """Gauss-Newton (inverse compositional) on the 4 similarity parameters, with a gain and an
    offset fitted each step, sampling ``moving`` at exact float coordinates (cubic B-spline,
    :func:`scipy.ndimage.map_coordinates`). OpenCV's warps quantise sub-pixel positions to
    1/32 px, a floor of ~0.02 px that an exact yardstick cannot have. Both images are
    blurred by ``sigma`` (the reference by ``sigma / scale``, so they match after the warp).

    Returns (2x3 map reference -> moving, normalised correlation at the end).
    """
    from scipy import ndimage

    h, w = reference.shape
    c = motion.image_centre(w, h)
    t = geometry.homogeneous(np.asarray(start, dtype=np.float64))
    scale = float(np.sqrt(abs(np.linalg.det(t[:2, :2]))))
    mov = ndimage.gaussian_filter(np.asarray(moving, np.float64), sigma, mode="mirror")
    coeffs = ndimage.spline_filter(mov, order=3, mode="mirror")
    ref = ndimage.gaussian_filter(np.asarray(reference, np.float64), sigma / scale, mode="mirror")
    gy, gx = np.gradient(ref)
    ys, xs = np.mgrid[margin:h - margin:stride, margin:w - margin:stride].astype(np.float64)
    xs, ys = xs.ravel(), ys.ravel()
    px, py = xs - c[0], ys - c[1]
    gxs, gys = gx[ys.astype(int), xs.astype(int)], gy[ys.astype(int), xs.astype(int)]
    steepest = np.column_stack([gxs * px + gys * py, -gxs * py + gys * px, gxs, gys])
    refs = ref[ys.astype(int), xs.astype(int)]
    valid_src = None if mask is None else (np.asarray(mask) > 0).astype(np.float64)
    corners = np.array([[0, 0, 1], [w - 1, 0, 1], [0, h - 1, 1], [w - 1, h - 1, 1.0]]).T
    corr = float("nan")
    for _ in range(iterations):
        mx = t[0, 0] * xs + t[0, 1] * ys + t[0, 2]
        my = t[1, 0] * xs + t[1, 1] * ys + t[1, 2]
        ok = (mx >= margin) & (mx <= w - 1 - margin) & (my >= margin) & (my <= h - 1 - margin)
        if valid_src is not None:
            ok[ok] = ndimage.map_coordinates(valid_src, [my[ok], mx[ok]], order=1, mode="constant") > 0.999
        if ok.sum() < 64:
            return np.full((2, 3), np.nan), float("nan")
        warped = ndimage.map_coordinates(coeffs, [my[ok], mx[ok]], order=3, prefilter=False, mode="mirror")
        r = refs[ok]
        design = np.column_stack([r, np.ones_like(r)])
        (gain, offset), *_ = np.linalg.lstsq(design, warped, rcond=None)
        err = warped - (gain * r + offset)
        sd = steepest[ok] * gain
        try:
            dp = np.linalg.solve(sd.T @ sd, sd.T @ err)
        except np.linalg.LinAlgError:
            return np.full((2, 3), np.nan), float("nan")
        step = _similarity_update(dp, c)
        t = t @ np.linalg.inv(step)
        corr = float(np.corrcoef(warped, r)[0, 1]) if len(r) > 2 else float("nan")
        if np.abs((step @ corners - corners)[:2]).max() < tol:
            break
    return t[:2], corr


def register_similarity(reference: np.ndarray, moving: np.ndarray, *, mask: np.ndarray | None = None,
                        start: np.ndarray | None = None) -> np.ndarray:
    """The similarity ``T`` (2x3) with ``moving(T p) ~ reference(p)``: reference -> moving pixels.

    DIS flow + a RANSAC similarity give the start (unless ``start`` is given); Gauss-Newton
    on the valid pixels ``mask`` of ``moving`` refines it, coarse (blur 3 px) then fine
    (blur 1 px), at exact sub-pixel positions. On exact renders it recovers the map to
    ~0.001 px. NaNs when it fails (no start, too few valid pixels, correlation below
    :data:`MIN_CORRELATION`).
    """
    ref = np.asarray(reference, dtype=np.float32)
    mov = np.asarray(moving, dtype=np.float32)
    m0 = _flow_start(ref, mov, mask) if start is None else np.asarray(start, dtype=np.float64)[:2]
    if m0 is None or not np.isfinite(m0).all():
        return np.full((2, 3), np.nan)
    t, _ = _refine(ref, mov, mask, m0, sigma=3.0, stride=4, iterations=10)
    if not np.isfinite(t).all():
        return t
    t, corr = _refine(ref, mov, mask, t, sigma=1.0, stride=2, iterations=15)
    if not np.isfinite(t).all() or not corr >= MIN_CORRELATION:
        return np.full((2, 3), np.nan)
    return t


def valid_mask(input_to_output: np.ndarray, width: int, height: int, erode: int = 2) -> np.ndarray:
    ones = np.full((height, width), 255, np.uint8)
    warped = cv2.warpAffine(ones, np.asarray(input_to_output, dtype=np.float64)[:2], (width, height),
                            flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return cv2.erode(warped, np.ones((2 * erode + 1, 2 * erode + 1), np.uint8))


def register_outputs(references: np.ndarray, outputs: np.ndarray, masks: np.ndarray | None = None) -> np.ndarray:
    """(N, 3, 3) measured maps intended view -> output, one :func:`register_similarity` per frame."""
    maps = np.empty((len(references), 3, 3))
    for i, (ref, out) in enumerate(zip(references, outputs)):
        maps[i] = geometry.homogeneous(register_similarity(ref, out, mask=None if masks is None else masks[i]))
    return maps


def gray_frames(frames: np.ndarray) -> np.ndarray:
    """(N, H, W) uint8 grayscale of (N, H, W, 3) BGR frames."""
    return np.stack([cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in frames])
