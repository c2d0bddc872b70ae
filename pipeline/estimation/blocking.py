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

__all__ = ["BLOCKY", "DEBLOCK_SIGMA", "PERIODS", "blockiness", "deblocked"]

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
