"""Block-codec artifacts in the tracking image: how blocky a frame is, and the frame deblocked.

A block codec at a low bit rate (MPEG-4 Part 2, MJPEG, MPEG-2: an old phone, a cheap
dashcam) quantises each 8x8 block on its own. At night its flat blocks meet in steps that
sit on the frame's grid whatever the camera does, so their corners are corners that do not
move, and tracks on them pull each pair's motion towards standing still (measured on the
yardstick's ``night-codec``: slopes of 0.85-0.89 of the true translation). Blurring the
tracking image by :data:`DEBLOCK_SIGMA` pixels smooths the steps into gradients that carry
no corner (pair error 0.76-1.11 -> 0.58-0.64 px on three stills), but costs clean footage
some precision (0.05 -> 0.06 px), so it is done only for a clip whose first frame is
clearly blocky (:func:`blockiness` at least :data:`BLOCKY`).

The same codec also freezes: a block it does not code is copied from the previous frame,
so its pixels are identical in the two decoded frames whatever the camera did, and a track
on it reads standing still (on the yardstick's ``night-codec`` 50-90 % of a pair's pixels;
tracks whose window holds such pixels err twice as much). In a blocky clip each track is
weighted by how little of its window the codec froze (:func:`frozen_fraction`,
:func:`live_weights`).

The measure (after Wang, Bovik and Evans 2000, "Blind measurement of blocking artifacts in
images"): the mean absolute difference between neighbouring columns, binned by the column's
position modulo the block period; a blocky frame has one bin (the block edge) far above the
others. The same for rows; the score is the smaller of the two, at the periods a block grid
of 8 source pixels takes once the decoder has scaled the frame (8, 6, 4).
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.core.geometry import median

__all__ = ["BLOCKY", "DEBLOCK_SIGMA", "FROZEN_POWER", "FROZEN_WINDOW", "PERIODS", "blockiness", "deblocked",
           "frozen_fraction", "live_weights"]

#: Block periods (tracking-image pixels) looked for: an 8-pixel grid at full size, at 3/4
#: (a 640-px frame tracked at 480) and at 1/2.
PERIODS = (8, 6, 4)
#: A first frame scoring this or more is blocky. Measured on first frames: the yardstick's
#: ``night-codec`` 4.3-4.6 (MPEG-4 Part 2 at quantiser 10); its other conditions 1.0-1.6
#: (``dense-fog`` the highest); the 15 real clips (H.264 and others, 180p to 1080p) 1.0-1.3.
BLOCKY = 2.5
#: Gaussian sigma (tracking pixels) of the deblocked image: 2 px left 0.63-0.66 px of pair
#: error on the night-codec stills, 3 px 0.58-0.64, 4 px 0.58-0.66.
DEBLOCK_SIGMA = 3.0
#: Side (tracking pixels) of the window around a track whose frozen pixels count, and the
#: power of the weight ``(1 - frozen fraction) ** FROZEN_POWER``: a few frozen pixels in the
#: window already cost much of the weight (ten of 169: 0.69, forty: 0.20). Measured on five
#: night-codec clips of the yardstick's stills (three stills on one shake path, two on
#: their own), mean pair error 0.46 / 0.48 / 0.52 / 0.50 / 0.63 px unweighted (95th
#: percentile 0.93 on average): power 6 0.37 / 0.35 / 0.37 / 0.41 / 0.55 (0.80), 8 0.36 /
#: 0.34 / 0.36 / 0.41 / 0.57 (0.81), 20 0.33 / 0.31 / 0.31 / 0.38 but 0.63 on the darkest
#: clip, whose 95th percentile it raised (1.13 -> 1.26); windows of 11 and 17 px about as
#: 13. Power 6 is the highest that leaves no clip worse.
FROZEN_WINDOW, FROZEN_POWER = 13, 6
#: Fewer tracks than this (a similarity's two points) with half their weight or more: the
#: frame is frozen nearly everywhere (a camera at rest), and every track counts alike. A
#: dark blocky pair keeps few live tracks (a median of 10 of 27 on the night-codec stills);
#: at power 20, falling back to uniform weights below 12 of them lost most of the gain
#: (0.44 / 0.43 / 0.47 px on the three stills), below 6 some (0.36 / 0.33 / 0.40), below 2
#: or 1 none (0.33 / 0.31 / 0.38).
MIN_LIVE_TRACKS = 2


def blockiness(gray: np.ndarray) -> float:
    """How blocky an (H, W) uint8 image is: >= 1, about 1 for a natural image.

    For each period in :data:`PERIODS` and each axis, the largest of the period's phase bins
    of the mean absolute neighbour difference over its median; per period the smaller of the
    two axes (a block grid steps both ways); the largest over the periods.
    """
    g = np.asarray(gray)
    if g.ndim != 2:
        raise ValueError(f"blockiness takes an (H, W) image, got shape {g.shape}")
    if min(g.shape) < 2:
        return 1.0
    g = g.astype(np.float32)
    profiles = [np.abs(np.diff(g, axis=1)).mean(axis=0), np.abs(np.diff(g, axis=0)).mean(axis=1)]
    best = 1.0
    for period in PERIODS:
        scores = []
        for profile in profiles:
            n = len(profile) // period * period
            if n < 4 * period:
                scores.append(1.0)
                continue
            bins = profile[:n].reshape(-1, period).mean(axis=0)
            middle = median(bins)
            scores.append(float(bins.max()) / middle if middle > 1e-6 else 1.0)
        best = max(best, min(scores))
    return best


def deblocked(gray: np.ndarray) -> np.ndarray:
    """``gray`` (H, W) uint8 blurred by :data:`DEBLOCK_SIGMA`: block steps become gradients."""
    return cv2.GaussianBlur(np.asarray(gray), (0, 0), DEBLOCK_SIGMA)


def frozen_fraction(prev: np.ndarray, curr: np.ndarray, *, window: int = FROZEN_WINDOW) -> np.ndarray:
    """(H, W) float32: the fraction of the ``window`` x ``window`` pixels around each pixel
    that are identical in two decoded (H, W) uint8 frames (not deblocked)."""
    a, b = np.asarray(prev), np.asarray(curr)
    if a.shape != b.shape or a.ndim != 2:
        raise ValueError(f"frozen_fraction takes two (H, W) images of one shape, got {a.shape} and {b.shape}")
    return cv2.blur((a == b).astype(np.float32), (window, window), borderType=cv2.BORDER_REPLICATE)


def live_weights(frozen: np.ndarray, points: np.ndarray, *, power: float = FROZEN_POWER,
                 min_live: int = MIN_LIVE_TRACKS) -> np.ndarray:
    """(K,) weights in [0, 1] of tracks starting at ``points`` (K, 2) px: ``(1 - f) ** power``,
    ``f`` the :func:`frozen_fraction` at the point; all ones when fewer than ``min_live``
    weigh half or more (a frame frozen nearly everywhere)."""
    h, w = frozen.shape
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    xs = np.clip(np.rint(pts[:, 0]).astype(int), 0, w - 1)
    ys = np.clip(np.rint(pts[:, 1]).astype(int), 0, h - 1)
    weights = (1.0 - frozen[ys, xs].astype(np.float64)) ** power
    return weights if int((weights >= 0.5).sum()) >= min_live else np.ones(len(pts))
