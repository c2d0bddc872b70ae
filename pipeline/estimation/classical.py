"""The classical pair-motion estimators: KLT, and the paper's affine-accuracy baselines (its Table 5).

ORB or SIFT features with RANSAC, MAGSAC or LMEDS: the robust method selects inliers; the
reported motion is the least-squares similarity over those inliers
(:func:`pipeline.core.motion.fit_similarity`), so all outlier rejectors end in the same
4-DoF fit. OpenCV's ``estimateAffinePartial2D`` has no MAGSAC, so MAGSAC selects inliers
with a 6-DoF ``estimateAffine2D``. Both follow :mod:`pipeline.estimation.protocol`.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.core import motion
from pipeline.estimation.protocol import PairMotion, failed_pair

ROBUST_METHODS = {"ransac": cv2.RANSAC, "lmeds": cv2.LMEDS, "magsac": cv2.USAC_MAGSAC}
FEATURES = ("orb", "sift")


def to_gray_small(frame_bgr: np.ndarray, max_side: int) -> np.ndarray:
    """Grayscale uint8 frame whose longer side is at most ``max_side`` (area resampling)."""
    gray = frame_bgr if frame_bgr.ndim == 2 else cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2GRAY)
    h, w = gray.shape
    scale = max_side / max(h, w)
    if scale < 1.0:
        gray = cv2.resize(gray, (max(2, round(w * scale)), max(2, round(h * scale))), interpolation=cv2.INTER_AREA)
    return gray


@dataclass
class _Features:
    points: np.ndarray  # (K, 2) float32 pixel coords in the small image
    descriptors: np.ndarray | None
    width: int
    height: int


class FeatureEstimator:
    """Feature matching + robust similarity fit (ORB/SIFT x RANSAC/MAGSAC/LMEDS).

    Parameters
    ----------
    feature : {"orb", "sift"}
    robust : {"ransac", "magsac", "lmeds"}
    max_side : int
        Frames are downscaled so the longer side is at most this (motion parameters are
        resolution-independent, so this changes accuracy and speed, not units).
    n_features : int
        Feature budget per frame.
    ratio : float
        Lowe ratio-test threshold.
    threshold_px : float
        Inlier reprojection threshold in pixels of the downscaled frame.
    min_inliers : int
        Fewer inliers than this is a failed pair.
    """

    def __init__(self, feature: str = "sift", robust: str = "ransac", *, max_side: int = 640,
                 n_features: int = 1500, ratio: float = 0.75, threshold_px: float = 2.0,
                 min_inliers: int = 8):
        if feature not in FEATURES:
            raise ValueError(f"unknown feature {feature!r}; choose one of {', '.join(FEATURES)}")
        if robust not in ROBUST_METHODS:
            raise ValueError(f"unknown robust method {robust!r}; choose one of {', '.join(ROBUST_METHODS)}")
        self.accepts_gray = True
        self.feature, self.robust = feature, robust
        self.name = f"{feature}-{robust}"
        self.max_side, self.ratio = max_side, ratio
        self.threshold_px, self.min_inliers = threshold_px, min_inliers
        if feature == "orb":
            self._detector = cv2.ORB_create(nfeatures=n_features, fastThreshold=10)
            self._matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
        else:
            self._detector = cv2.SIFT_create(nfeatures=n_features)
            self._matcher = cv2.BFMatcher(cv2.NORM_L2)

    def prepare(self, frame_bgr: np.ndarray) -> _Features:
        gray = to_gray_small(frame_bgr, self.max_side)
        keypoints, descriptors = self._detector.detectAndCompute(gray, None)
        points = np.array([k.pt for k in keypoints], dtype=np.float32).reshape(-1, 2)
        return _Features(points, descriptors, gray.shape[1], gray.shape[0])

    def estimate(self, prev: _Features, curr: _Features) -> PairMotion:
        if prev.descriptors is None or curr.descriptors is None or len(prev.points) < 2 or len(curr.points) < 2:
            return failed_pair("no features")
        knn = self._matcher.knnMatch(prev.descriptors, curr.descriptors, k=2)
        good = [m[0] for m in knn if len(m) == 2 and m[0].distance < self.ratio * m[1].distance]
        if len(good) < self.min_inliers:
            return failed_pair(f"{len(good)} matches", len(good))
        src = prev.points[[m.queryIdx for m in good]]
        dst = curr.points[[m.trainIdx for m in good]]
        params, inliers = robust_similarity(src, dst, curr.width, curr.height, threshold_px=self.threshold_px,
                                            method=self.robust, min_inliers=self.min_inliers)
        if inliers is None:
            return failed_pair("robust fit failed", len(good))
        if params is None:
            return failed_pair(f"{int(inliers.sum())} inliers", len(good))
        return PairMotion(params=params, ok=True, n_matches=len(good), n_inliers=int(inliers.sum()))


def robust_similarity(src: np.ndarray, dst: np.ndarray, width: int, height: int, *, threshold_px: float,
                      method: str = "ransac", min_inliers: int = 2) -> tuple[np.ndarray | None, np.ndarray | None]:
    """A robust method selects the inliers of a similarity ``dst ~ x(src)``; least squares
    over them is the fit.

    Parameters
    ----------
    src, dst : (M, 2) float32 matching points (px of a ``width`` x ``height`` image).
    threshold_px : the robust method's reprojection threshold.
    method : a name of :data:`ROBUST_METHODS`. OpenCV's ``estimateAffinePartial2D`` has no
        MAGSAC, so MAGSAC selects inliers of a full affine.
    min_inliers : fewer inliers than this is no fit.

    Returns
    -------
    params : (4,) motion (:mod:`pipeline.core.motion`), or None when there is no fit.
    inliers : (M,) bool, or None when the robust method found no model.
    """
    if method == "magsac":
        model, mask = cv2.estimateAffine2D(src, dst, method=ROBUST_METHODS[method], ransacReprojThreshold=threshold_px)
    else:
        model, mask = cv2.estimateAffinePartial2D(src, dst, method=ROBUST_METHODS[method],
                                                  ransacReprojThreshold=threshold_px)
    if model is None or mask is None:
        return None, None
    inliers = mask.ravel().astype(bool)
    if inliers.sum() < min_inliers:
        return None, inliers
    params, _ = motion.fit_similarity(src[inliers], dst[inliers], width, height)
    return params, inliers


@dataclass
class _Tracks:
    gray: np.ndarray
    corners: np.ndarray | None  # (K, 1, 2) float32 Shi-Tomasi corners, found once per frame


class FlowTrackEstimator:
    """Shi-Tomasi corners tracked with pyramidal Lucas-Kanade + RANSAC similarity (KLT).

    Not a method of the paper's affine-accuracy table (its Table 5); the classical tracker
    most stabilizers (vid.stab included) use, and the fastest estimator here.
    """

    name = "klt"
    accepts_gray = True  # prepare() takes a small grayscale frame (fast decode path)

    def __init__(self, *, max_side: int = 480, n_corners: int = 300, threshold_px: float = 2.0,
                 min_inliers: int = 8):
        self.max_side, self.n_corners = max_side, n_corners
        self.threshold_px, self.min_inliers = threshold_px, min_inliers
        self.window, self.levels = (15, 15), 3  # measured: 1.5x faster than 21 px, as accurate

    def prepare(self, frame_bgr: np.ndarray) -> _Tracks:
        gray = to_gray_small(frame_bgr, self.max_side)
        corners = cv2.goodFeaturesToTrack(gray, maxCorners=self.n_corners, qualityLevel=0.01,
                                          minDistance=max(4, gray.shape[1] // 80), blockSize=5)
        return _Tracks(gray, corners)

    def estimate(self, prev: _Tracks, curr: _Tracks) -> PairMotion:
        if prev.corners is None or len(prev.corners) < self.min_inliers:
            return failed_pair("no corners")
        moved, status, _ = cv2.calcOpticalFlowPyrLK(prev.gray, curr.gray, prev.corners, None,
                                                    winSize=self.window, maxLevel=self.levels)
        keep = status.ravel() == 1
        src, dst = prev.corners.reshape(-1, 2)[keep], moved.reshape(-1, 2)[keep]
        if len(src) < self.min_inliers:
            return failed_pair(f"{len(src)} tracks", len(src))
        h, w = prev.gray.shape
        params, inliers = robust_similarity(src, dst, w, h, threshold_px=self.threshold_px,
                                            min_inliers=self.min_inliers)
        if params is None:
            return failed_pair("robust fit failed", len(src))
        return PairMotion(params=params, ok=True, n_matches=len(src), n_inliers=int(inliers.sum()))


