"""Full-resolution refinement of a coarse pair motion by guided sparse tracks.

The learned coarse estimate (FlowFitNet at a low resolution) is robust — its learned
confidences ignore rain, snow and moving objects — but a 96-pixel image bounds its
precision. Corners tracked at the tracking resolution (Lucas-Kanade, started at the
position the coarse motion predicts) are precise but, alone, follow whatever moves
coherently (falling snow). Together: the coarse motion predicts each corner's position,
only corners that land near their prediction are kept (the coarse estimate decides what
is scene), each keeps the learned confidence of its cell, and a weighted Huber
least-squares similarity of the kept tracks is the answer.

Pure numpy / OpenCV; coordinates are OpenCV pixel coordinates of the tracking image.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.core import geometry, motion

#: Lucas-Kanade window and pyramid depth: the start is already within a pixel or two, and
#: a 9x9 window was as precise as 15x15 on the affine benchmark at a third of the cost.
LK_WINDOW, LK_LEVELS = (9, 9), 1
#: Fewer agreeing tracks than this fraction gate again around the refined motion.
REGATE_BELOW = 0.7


@dataclass(frozen=True)
class Refinement:
    """Outcome of :func:`refine_with_tracks`.

    Attributes
    ----------
    params : (4,) refined motion, or the coarse one when ``ok`` is False.
    ok : enough tracks agreed with the coarse motion to refine it.
    n_tracks, n_agreeing : corners tracked, and those near their predicted position.
    rms_px : weighted RMS residual of the final fit (tracking pixels).
    tracks : ``(p0, p1)``, (M, 2) each: every corner Lucas-Kanade tracked and where it
        landed, agreeing or not (None when none was tracked). The rolling-shutter model
        fits its row bands to them (:func:`pipeline.estimation.rolling_shutter.tracked_band_motions`).
    """

    params: np.ndarray
    ok: bool
    n_tracks: int
    n_agreeing: int
    rms_px: float
    tracks: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def standard_error(self) -> float:
        """RMS residual over the square root of the tracks kept (smaller: the better fit)."""
        return self.rms_px / np.sqrt(max(self.n_agreeing, 1)) if self.ok else float("inf")


def corner_distance_px(a: np.ndarray, b: np.ndarray, width: int, height: int) -> float | np.ndarray:
    """Mean distance (pixels) between where two motions send the four frame corners.

    The agreement test of the refinement and the affine benchmark's error of a pair (the
    paper's Table 5 on our test beds): :func:`pipeline.core.geometry.corner_distances` of the
    motions' pixel maps, averaged over the corners.

    Parameters
    ----------
    a, b : (..., 4) array_like
        Motions ``(tx, ty, theta, s)`` (:mod:`pipeline.core.motion`); leading shapes broadcast.
    width, height : int
        Frame size in pixels.

    Returns
    -------
    float for two single motions, else a (...,) float64 array.
    """
    maps = (motion.params_to_matrix(p, width, height) for p in (a, b))
    mean = geometry.corner_distances(*maps, width, height).mean(axis=-1)
    return float(mean) if mean.ndim == 0 else mean


def find_corners(gray: np.ndarray, *, max_corners: int = 300) -> np.ndarray | None:
    """Shi-Tomasi corners ``(K, 1, 2)`` float32 of a uint8 image (None when there are none).

    Scored on the image halved (4x fewer pixels: ~0.4 ms instead of ~1.8 ms at 480x270);
    Lucas-Kanade then tracks each corner at full resolution, so its start only has to sit
    on good texture.
    """
    h, w = gray.shape
    if min(h, w) < 64:
        return cv2.goodFeaturesToTrack(gray, maxCorners=max_corners, qualityLevel=0.01, minDistance=4, blockSize=5)
    return corners_on_half(gray, max_corners=max_corners, quality=0.01, spacing=80)


def corners_on_half(gray: np.ndarray, *, max_corners: int, quality: float, spacing: int,
                    mask: np.ndarray | None = None) -> np.ndarray | None:
    """Shi-Tomasi corners ``(K, 1, 2)`` float32 in ``gray``'s pixels, scored on the image
    halved (block size 3, at least a ``1 / spacing`` of the half width apart; ``mask``:
    full-size uint8, corners only where it is non-zero); None when there are none."""
    h, w = gray.shape
    half = cv2.resize(gray, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
    if mask is not None:
        mask = cv2.resize(mask, (w // 2, h // 2), interpolation=cv2.INTER_NEAREST)
    corners = cv2.goodFeaturesToTrack(half, maxCorners=max_corners, qualityLevel=quality,
                                      minDistance=max(2, half.shape[1] // spacing), blockSize=3, mask=mask)
    return None if corners is None else corners * 2.0 + 0.5  # half-image pixel centres -> full-image pixels


def weighted_similarity(src: np.ndarray, dst: np.ndarray, weights: np.ndarray, width: int, height: int,
                        *, huber_px: float = 1.0, steps: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Weighted Huber-IRLS 4-DoF similarity ``dst ~ x(src)``.

    Parameters
    ----------
    src, dst : (K, 2) matching pixel coordinates in frames i and i + 1.
    weights : (K,) prior confidences >= 0.
    width, height : the tracking image's size (the motion convention's centre and unit).

    Returns
    -------
    params : (4,) motion ``(tx, ty, theta, s)``.
    residual : (K,) final residual lengths in pixels.
    """
    params, residual = weighted_similarities(src, dst, np.asarray(weights, dtype=np.float64)[None, :], width, height,
                                             huber_px=huber_px, steps=steps)
    return params[0], residual[0]


def weighted_similarities(src: np.ndarray, dst: np.ndarray, weights: np.ndarray, width: int, height: int, *,
                          huber_px: float = 1.0, steps: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """:func:`weighted_similarity` for B weightings of the same matches at once (the
    rolling-shutter model's row bands).

    The weighted least-squares similarity in closed form (both point sets centred on their
    weighted means, rotation and scale from the cross moments: every weighted sum from one
    matrix product of the weights with the matches' moments), then ``steps`` Huber
    reweightings.

    Parameters
    ----------
    src, dst : (M, 2) matching pixel coordinates; weights : (B, M) prior weights >= 0.

    Returns
    -------
    params : (B, 4) motions; residual : (B, M) final residual lengths (px).
    """
    c = motion.image_centre(width, height)
    px, py = src[:, 0] - c[0], src[:, 1] - c[1]
    qx, qy = dst[:, 0] - c[0], dst[:, 1] - c[1]
    moments = np.column_stack([np.ones_like(px), px, py, qx, qy, px * px + py * py, px * qx + py * qy,
                               px * qy - py * qx])
    prior = np.asarray(weights, dtype=np.float64)
    w = prior
    for step in range(steps + 1):
        sw, spx, spy, sqx, sqy, spp, spq, scross = (w @ moments).T
        mpx, mpy, mqx, mqy = spx / sw, spy / sw, sqx / sw, sqy / sw
        spread = spp - sw * (mpx * mpx + mpy * mpy) + 1e-9
        a = (spq - sw * (mpx * mqx + mpy * mqy)) / spread
        b = (scross - sw * (mpx * mqy - mpy * mqx)) / spread
        ox, oy = mqx - (a * mpx - b * mpy), mqy - (b * mpx + a * mpy)
        residual = np.hypot(a[:, None] * px - b[:, None] * py + (ox[:, None] - qx),
                            b[:, None] * px + a[:, None] * py + (oy[:, None] - qy))
        w = prior * (huber_px / np.maximum(residual, huber_px))
    ref = motion.reference_length(width, height)
    return np.column_stack([ox / ref, oy / ref, np.arctan2(b, a), np.hypot(a, b)]), residual


def moved_by(points: np.ndarray, params: np.ndarray, width: int, height: int) -> np.ndarray:
    """(M, 2) where the motion ``params`` (:mod:`pipeline.core.motion`) moves ``points`` (M, 2)."""
    m = motion.params_to_matrix(np.asarray(params, dtype=np.float64), width, height)
    return points @ m[:, :2].T + m[:, 2]


def refine_with_tracks(prev_gray: np.ndarray, curr_gray: np.ndarray, corners: np.ndarray | None,
                       coarse: np.ndarray, *, confidence=None, gate_px: float = 2.5,
                       min_tracks: int = 12) -> Refinement:
    """Refine ``coarse`` with corners of ``prev_gray`` tracked into ``curr_gray``.

    Parameters
    ----------
    prev_gray, curr_gray : (H, W) uint8 tracking images of frames i and i + 1.
    corners : (K, 1, 2) float32 corners of ``prev_gray`` (:func:`find_corners`).
    coarse : (4,) coarse motion i -> i+1 (:mod:`pipeline.core.motion` convention).
    confidence : optional callable ``(K, 2) points -> (K,)`` weights in [0, 1] (the learned
        confidence at each corner); uniform when None.
    gate_px : a track farther than this from its predicted position is not scene.
    min_tracks : fewer agreeing tracks than this keeps the coarse motion (``ok=False``).
    """
    coarse = np.asarray(coarse, dtype=np.float64)
    if corners is None or len(corners) < min_tracks:
        return Refinement(coarse, False, 0 if corners is None else len(corners), 0, float("nan"))
    h, w = prev_gray.shape
    pts = corners.reshape(-1, 2).astype(np.float64)

    def landing(params: np.ndarray) -> np.ndarray:  # where ``params`` moves the corners
        return moved_by(pts, params, w, h)

    predicted = landing(coarse)
    start = predicted.astype(np.float32).reshape(-1, 1, 2)
    moved, status, _ = cv2.calcOpticalFlowPyrLK(prev_gray, curr_gray, corners, start.copy(), winSize=LK_WINDOW,
                                                maxLevel=LK_LEVELS, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
    moved = moved.reshape(-1, 2).astype(np.float64)
    tracked = status.ravel() == 1
    tracks = (pts[tracked], moved[tracked])
    near = tracked & (np.hypot(*(moved - predicted).T) < gate_px)
    n_near = int(near.sum())
    if n_near < min_tracks:
        return Refinement(coarse, False, int(tracked.sum()), n_near, float("nan"), tracks)
    prior = np.ones(n_near) if confidence is None else np.clip(np.asarray(confidence(pts[near]), float), 0.0, 1.0)
    if not np.isfinite(prior).all() or prior.sum() <= 1e-6:
        return Refinement(coarse, False, int(tracked.sum()), n_near, float("nan"), tracks)
    src, dst = pts[near], moved[near]
    params, residual = weighted_similarity(src, dst, prior + 1e-3, w, h)
    if confidence is None and n_near < REGATE_BELOW * tracked.sum():
        # Few tracks agreed: gate again around the refined motion. A coarse estimate a few
        # pixels off keeps only the tracks on its side of the truth (measured: 40 % of them
        # on a dark, noisy 480x360 pair, 0.7 px error); the refined one admits the rest.
        near2 = tracked & (np.hypot(*(moved - landing(params)).T) < gate_px)
        if near2.sum() > n_near:
            src, dst = pts[near2], moved[near2]
            prior = np.ones(len(src))
            params, residual = weighted_similarity(src, dst, prior + 1e-3, w, h)
    keep = residual < max(1.0, 3.0 * geometry.median(residual))  # drop what the Huber fit still leans on
    if min_tracks <= keep.sum() < len(keep):
        src, dst, prior = src[keep], dst[keep], prior[keep]
        params, residual = weighted_similarity(src, dst, prior + 1e-3, w, h, steps=0)
    rms = float(np.sqrt(np.sum(prior * residual ** 2) / np.sum(prior)))
    return Refinement(params, True, int(tracked.sum()), len(src), rms, tracks)
