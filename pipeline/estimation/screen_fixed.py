"""Structure fixed to the screen: drops on the lens, a dashcam's bonnet, a burnt-in logo.

Such structure does not move when the camera does. Where it holds most of a frame's
contrast (drops on the lens of a camera driving through fog: the haze leaves the scene a
few grey levels, the drops' rims and highlights keep theirs), every tracker locks onto it
and reports a camera standing still. Measured on the exact yardstick under fog plus lens
drops: the default's pair motions had a slope of 0.01-0.14 against the true ones.

:class:`ScreenFixedMap` finds it from the frames themselves, in screen space: a pixel whose
brightness barely changes over the last frames although it sits on an edge is fixed to the
screen. The test is physical: the temporal standard deviation of the brightness over the
spatial gradient of the mean image is the RMS motion of that structure, in pixels; a
hand-held camera moves every scene point by tenths of a pixel or more, drops move by none.

:func:`track_past` then estimates the pair's motion from corners found outside that mask
only (pyramidal Lucas-Kanade with no prediction, RANSAC similarity): the scene behind the
drops. The estimator uses it only where the mask is small (a few drops, not a tripod's
whole still scene), the usual estimate stands still, and the scene's tracks agree with
each other over most of the frame (a person walking past a still camera does not span it).

While the mask holds, the estimator's refinement also tracks corners found off it
(:meth:`ScreenFixedMap.scene_corners`, the mask widened by a Lucas-Kanade window) and keeps
that fit where it is clearly tighter, and the pairs of the map's warm-up are estimated
again once it holds: a drop's rim among the corners pulls a fit towards standing still
even when most tracks follow the scene (pair motions 4-8 % short on the yardstick under
drops; 0.25-0.43 px pair error on clear scenes, 0.07-0.20 px with the corners off them).
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.estimation.classical import robust_similarity
from pipeline.estimation.protocol import PairMotion, failed_pair
from pipeline.estimation.refine import corners_on_half

__all__ = ["ScreenFixedMap", "track_past", "MEMORY_FRAMES", "STILL_PX", "OFF_SCREEN_MARGIN_PX"]

#: Frames the statistics remember (an exponential average; the first ones are a plain mean).
MEMORY_FRAMES = 16
#: Frames before the map says anything, and how often it is redrawn after.
WARMUP_FRAMES, REDRAW_EVERY = 8, 4
#: RMS motion (px) below which an edge counts as fixed to the screen.
FIXED_RMS_PX = 0.15
#: Edge contrast (grey levels per pixel of the mean image) below which nothing is judged.
MIN_GRADIENT = 6.0
#: The mask counts only while it covers this fraction of the frame: at least MIN_AREA
#: (measured: drops on the lens cover 0.16-0.20 of the yardstick's frames; a timestamp or
#: a speck, 0.001-0.003 of two real clips', cannot hold the tracks and is left alone), at
#: most MAX_AREA (more is a still camera, whose whole scene is "fixed").
MIN_AREA, MAX_AREA = 0.02, 0.3
#: The scene's motion replaces a pair's estimate only when the two differ by more than this
#: (px at the frame corners) and the estimate is nearer standing still than the scene.
STILL_PX = 0.3
#: The tracks past the mask must agree (RANSAC inliers: at least this many, and this
#: fraction of the tracks) and span this fraction of the frame's width and height.
MIN_INLIERS, MIN_INLIER_FRACTION, MIN_SPAN = 20, 0.5, 0.5
#: Corners looked for outside the mask (a low quality level: behind fog the scene is faint),
#: and the Lucas-Kanade window and pyramid levels that track them with no prediction.
N_CORNERS, QUALITY = 200, 0.001
LK_WINDOW, LK_LEVELS = (11, 11), 3
#: While the mask holds, the refinement's corners are found off it widened by this margin
#: (px: a Lucas-Kanade window beside a drop's rim sees the rim), at this quality level
#: relative to the strongest corner off the mask (the drops no longer set the bar), as many
#: as :func:`pipeline.estimation.refine.find_corners` finds.
OFF_SCREEN_MARGIN_PX, OFF_SCREEN_QUALITY, OFF_SCREEN_CORNERS = 8, 0.002, 300


def _gradient(image: np.ndarray) -> np.ndarray:
    gx = cv2.Sobel(image, cv2.CV_32F, 1, 0, ksize=3) / 8.0  # grey levels per pixel
    gy = cv2.Sobel(image, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    return cv2.magnitude(gx, gy)


class ScreenFixedMap:
    """Running screen-space statistics of a clip's tracking images and the mask of the
    structure fixed to the screen.

    Feed every frame in order to :meth:`update`; :attr:`mask` is then ``None`` (nothing
    fixed, too early, or too much of the frame fixed) or an (H, W) uint8 mask of the
    tracking image's size, 255 on the fixed structure (dilated by a few pixels), 0
    elsewhere. The statistics run on the image halved and the mask is redrawn every
    :data:`REDRAW_EVERY` frames (~0.1 ms a frame at 480x270).
    """

    def __init__(self, *, memory: int = MEMORY_FRAMES) -> None:
        self.memory = int(memory)
        self.n_frames = 0
        self._mean: np.ndarray | None = None
        self._mean_sq: np.ndarray | None = None
        self._size: tuple[int, int] | None = None
        self.mask: np.ndarray | None = None
        self.area = 0.0
        self._scene: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the clip (a new sequence: its screen may hold other things)."""
        self.__init__(memory=self.memory)

    def update(self, gray: np.ndarray) -> None:
        """Add one (H, W) uint8 tracking image (frames of one size, in order)."""
        gray = np.asarray(gray)
        h, w = gray.shape
        if self._size is not None and self._size != (w, h):
            self.reset()
        self._size = (w, h)
        half = cv2.resize(gray, (max(1, w // 2), max(1, h // 2)), interpolation=cv2.INTER_AREA)
        square = cv2.multiply(half, half, dtype=cv2.CV_32F)
        self.n_frames += 1
        if self._mean is None:
            self._mean, self._mean_sq = half.astype(np.float32), square
        else:  # running means in place (OpenCV's accumulateWeighted: 2x faster than numpy here)
            rate = 1.0 / min(self.n_frames, self.memory)
            cv2.accumulateWeighted(half, self._mean, rate)
            cv2.accumulateWeighted(square, self._mean_sq, rate)
        if self.n_frames >= WARMUP_FRAMES and (self.n_frames - WARMUP_FRAMES) % REDRAW_EVERY == 0:
            self._redraw()

    def _redraw(self) -> None:
        self.mask, self.area, self._scene = None, 0.0, None
        std = np.sqrt(np.maximum(self._mean_sq - self._mean * self._mean, 0.0))
        grad = _gradient(self._mean)
        # at half size a full-size edge is as contrasted per pixel, its motion half as many pixels
        fixed = (grad > MIN_GRADIENT) & (std < 0.5 * FIXED_RMS_PX * grad)
        if not fixed.any():
            return
        mask = cv2.dilate(fixed.astype(np.uint8) * 255, np.ones((5, 5), np.uint8))
        area = float(np.count_nonzero(mask)) / mask.size
        if MIN_AREA <= area <= MAX_AREA:
            self.mask = cv2.resize(mask, self._size, interpolation=cv2.INTER_NEAREST)
            self.area = area

    def scene_corners(self, gray: np.ndarray) -> np.ndarray | None:
        """Corners ``(K, 1, 2)`` float32 of a tracking image of this clip found off the
        structure fixed to the screen (widened by :data:`OFF_SCREEN_MARGIN_PX`), for the
        refinement while the mask holds; None when there is no mask or no corner."""
        if self.mask is None:
            return None
        if self._scene is None:  # the widened complement, once per redraw
            side = 2 * OFF_SCREEN_MARGIN_PX + 1
            self._scene = cv2.bitwise_not(cv2.dilate(self.mask, np.ones((side, side), np.uint8)))
        return corners_on_half(gray, max_corners=OFF_SCREEN_CORNERS, quality=OFF_SCREEN_QUALITY, spacing=80,
                               mask=self._scene)


def track_past(prev_gray: np.ndarray, curr_gray: np.ndarray, mask: np.ndarray) -> PairMotion:
    """The pair's motion from corners of ``prev_gray`` outside ``mask`` (255: fixed to the
    screen), tracked with pyramidal Lucas-Kanade and no prediction, fitted by a RANSAC
    similarity; a failed pair unless the agreeing tracks are many, most, and spread over
    the frame (:data:`MIN_INLIERS`, :data:`MIN_INLIER_FRACTION`, :data:`MIN_SPAN`)."""
    h, w = prev_gray.shape
    corners = corners_on_half(prev_gray, max_corners=N_CORNERS, quality=QUALITY, spacing=60,
                              mask=cv2.bitwise_not(mask))
    if corners is None or len(corners) < MIN_INLIERS:
        return failed_pair("too few corners past the screen-fixed structure")
    moved, status, _ = cv2.calcOpticalFlowPyrLK(prev_gray, curr_gray, corners, None, winSize=LK_WINDOW,
                                                maxLevel=LK_LEVELS)
    keep = status.ravel() == 1
    src, dst = corners.reshape(-1, 2)[keep], moved.reshape(-1, 2)[keep]
    if len(src) < MIN_INLIERS:
        return failed_pair(f"{len(src)} tracks past the screen-fixed structure", len(src))
    params, agree = robust_similarity(src, dst, w, h, threshold_px=1.0, min_inliers=MIN_INLIERS)
    if agree is None:
        return failed_pair("no agreeing tracks past the screen-fixed structure", len(src))
    n = int(agree.sum())
    span = np.ptp(src[agree], axis=0) / np.array([w, h]) if n else np.zeros(2)
    if params is None or n < MIN_INLIER_FRACTION * len(src) or span.min() < MIN_SPAN:
        return failed_pair(f"{n} of {len(src)} tracks agree past the screen-fixed structure", len(src))
    return PairMotion(params=params, ok=True, n_matches=len(src), n_inliers=n)
