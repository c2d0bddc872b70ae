"""Pair-motion estimators: consecutive frames -> one 4-DoF similarity per pair.

Every estimator follows one protocol, so the stabilizer, the benchmarks and (later) the
learned model are interchangeable:

- ``prepare(frame_bgr) -> state``: per-frame work done once (grayscale, downscale,
  features). Each frame's state is reused for the pair before and the pair after it.
- ``estimate(prev_state, curr_state) -> PairMotion``: the motion from the previous frame to
  the current one in :mod:`pipeline.motion`'s convention, or a failure (``ok=False``).

The classical estimators are the paper's Table 4 baselines: ORB or SIFT features with
RANSAC, MAGSAC or LMEDS. The robust method selects inliers; the reported motion is the
least-squares similarity over those inliers (:func:`pipeline.motion.fit_similarity`), so
all outlier rejectors end in the same 4-DoF fit. OpenCV's ``estimateAffinePartial2D``
has no MAGSAC, so MAGSAC selects inliers with a 6-DoF ``estimateAffine2D``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable

import cv2
import numpy as np

from . import motion
from .prefetch import prefetch

ROBUST_METHODS = {"ransac": cv2.RANSAC, "lmeds": cv2.LMEDS, "magsac": cv2.USAC_MAGSAC}
FEATURES = ("orb", "sift")


@dataclass(frozen=True)
class PairMotion:
    """Result for one pair (i, i+1): ``params`` (4,) in motion convention, or a failure."""

    params: np.ndarray
    ok: bool
    n_matches: int = 0
    n_inliers: int = 0
    reason: str = ""


def _failure(reason: str, n_matches: int = 0) -> PairMotion:
    return PairMotion(params=motion.IDENTITY.copy(), ok=False, n_matches=n_matches, reason=reason)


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
            return _failure("no features")
        knn = self._matcher.knnMatch(prev.descriptors, curr.descriptors, k=2)
        good = [m[0] for m in knn if len(m) == 2 and m[0].distance < self.ratio * m[1].distance]
        if len(good) < self.min_inliers:
            return _failure(f"{len(good)} matches", len(good))
        src = prev.points[[m.queryIdx for m in good]]
        dst = curr.points[[m.trainIdx for m in good]]
        method = ROBUST_METHODS[self.robust]
        if self.robust == "magsac":
            model, mask = cv2.estimateAffine2D(src, dst, method=method, ransacReprojThreshold=self.threshold_px)
        else:
            model, mask = cv2.estimateAffinePartial2D(src, dst, method=method,
                                                      ransacReprojThreshold=self.threshold_px)
        if model is None or mask is None:
            return _failure("robust fit failed", len(good))
        inliers = mask.ravel().astype(bool)
        if inliers.sum() < self.min_inliers:
            return _failure(f"{int(inliers.sum())} inliers", len(good))
        params, _ = motion.fit_similarity(src[inliers], dst[inliers], curr.width, curr.height)
        return PairMotion(params=params, ok=True, n_matches=len(good), n_inliers=int(inliers.sum()))


@dataclass
class _Tracks:
    gray: np.ndarray
    corners: np.ndarray | None  # (K, 1, 2) float32 Shi-Tomasi corners, found once per frame


class FlowTrackEstimator:
    """Shi-Tomasi corners tracked with pyramidal Lucas-Kanade + RANSAC similarity (KLT).

    Not a Table-4 method; the classical tracker most stabilizers (vid.stab included) use,
    and the fastest estimator here.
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
            return _failure("no corners")
        moved, status, _ = cv2.calcOpticalFlowPyrLK(prev.gray, curr.gray, prev.corners, None,
                                                    winSize=self.window, maxLevel=self.levels)
        keep = status.ravel() == 1
        src, dst = prev.corners.reshape(-1, 2)[keep], moved.reshape(-1, 2)[keep]
        if len(src) < self.min_inliers:
            return _failure(f"{len(src)} tracks", len(src))
        model, mask = cv2.estimateAffinePartial2D(src, dst, method=cv2.RANSAC, ransacReprojThreshold=self.threshold_px)
        if model is None or mask is None or mask.sum() < self.min_inliers:
            return _failure("robust fit failed", len(src))
        inliers = mask.ravel().astype(bool)
        h, w = prev.gray.shape
        params, _ = motion.fit_similarity(src[inliers], dst[inliers], w, h)
        return PairMotion(params=params, ok=True, n_matches=len(src), n_inliers=int(inliers.sum()))


SHIPPED_WEIGHTS = Path(__file__).resolve().parents[1] / "assets" / "models"


#: Learned estimators and their checkpoint files (in a weights folder, default ``assets/models``):
#: ``learned`` is FlowFitNet (learned confidences + weighted least-squares fit of the flow,
#: beyond the paper); ``learned-paper`` is the paper's f_tr + f_rs; the rest are the paper's
#: ablations (Table 3): one network for all four outputs, no optical flow, more data (VSAC65).
LEARNED_VARIANTS: dict[str, tuple[str, ...]] = {
    "learned": ("f_fit.pt",),
    "learned-paper": ("f_tr.pt", "f_rs.pt"),
    "learned-single": ("f_single.pt",),
    "learned-noflow": ("f_tr_noflow.pt", "f_rs_noflow.pt"),
    "learned-vsac65": ("f_tr_vsac65.pt", "f_rs_vsac65.pt"),
}


def learned_estimator(*, weights: str | os.PathLike | None = None, variant: str = "learned", **kwargs: Any):
    """A learned estimator of :data:`LEARNED_VARIANTS`; ``weights`` is the folder holding its
    checkpoints (default: the weights shipped in ``assets/models``). Imports torch lazily."""
    from .errors import SynthstabError
    from .learned import LearnedEstimator

    folder = Path(weights) if weights else SHIPPED_WEIGHTS
    files = [folder / name for name in LEARNED_VARIANTS[variant]]
    missing = [f.name for f in files if not f.is_file()]
    if missing:
        raise SynthstabError(f"no weights for '{variant}' in '{folder}' (need {', '.join(missing)}); "
                             "train them with the pipeline or pass --weights")
    kwargs.pop("max_side", None)  # the network has its own input size
    est = LearnedEstimator(*files, **kwargs)
    est.name = variant
    return est


def flowfit_huber_estimator(**kwargs: Any):
    """FlowFitNet without its learned part: a Huber IRLS similarity fit of the derained
    full-frame DIS flow (the baseline that shows what the learned confidences add)."""
    from .learned import LearnedEstimator
    from .model import FlowFitConfig, FlowFitNet

    kwargs.pop("max_side", None)
    est = LearnedEstimator.from_models({"fit": FlowFitNet(FlowFitConfig(iterations=0))}, **kwargs)
    est.name = "flowfit-huber"
    return est


def _registry() -> dict[str, Callable[..., Any]]:
    reg: dict[str, Callable[..., Any]] = {"klt": FlowTrackEstimator, "flowfit-huber": flowfit_huber_estimator}
    for variant in LEARNED_VARIANTS:
        reg[variant] = lambda v=variant, **kw: learned_estimator(variant=v, **kw)
    for feature in FEATURES:
        for robust in ROBUST_METHODS:
            reg[f"{feature}-{robust}"] = lambda f=feature, r=robust, **kw: FeatureEstimator(f, r, **kw)
    return reg


ESTIMATORS = _registry()
CLASSICAL_METHODS = tuple(name for name in ESTIMATORS if name not in LEARNED_VARIANTS)
# KLT: the fastest and, on our known-motion tests, the most accurate classical estimator;
# the learned model replaces it as the default once it beats it (issue 4).
DEFAULT_METHOD = "klt"


def make_estimator(name: str, **kwargs: Any):
    """Estimator by name (``"sift-ransac"``, ``"orb-magsac"``, ``"klt"``, ...)."""
    try:
        factory = ESTIMATORS[name]
    except KeyError:
        raise ValueError(f"unknown motion estimator {name!r}; choose one of {', '.join(ESTIMATORS)}") from None
    return factory(**kwargs)


@dataclass
class MotionTrack:
    """Pair motions of a whole video.

    Attributes
    ----------
    params : (N-1, 4) motions; failed pairs are bridged (see :func:`bridge_failures`).
    ok : (N-1,) bool, which pairs were estimated.
    n_inliers : (N-1,) int.
    width, height : frame size of the video (pixels).
    """

    params: np.ndarray
    ok: np.ndarray
    n_inliers: np.ndarray
    width: int
    height: int

    @property
    def n_frames(self) -> int:
        return len(self.params) + 1

    @property
    def n_failed(self) -> int:
        return int((~self.ok).sum())


def bridge_failures(params: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Replace failed pair motions by linear interpolation of their valid neighbours.

    Camera motion is continuous, so a gap is best filled from both sides; with no valid
    pair at all the motion is the identity. Works in additive coordinates.
    """
    params = np.asarray(params, dtype=np.float64).reshape(-1, 4)
    ok = np.asarray(ok, dtype=bool)
    if ok.all() or len(params) == 0:
        return params.copy()
    if not ok.any():
        return np.tile(motion.IDENTITY, (len(params), 1))
    add = motion.to_additive(np.where(ok[:, None], params, motion.IDENTITY))
    idx = np.arange(len(params))
    for col in range(4):
        add[~ok, col] = np.interp(idx[~ok], idx[ok], add[ok, col])
    return motion.from_additive(add)


def estimate_motion(frames: Iterable[np.ndarray], estimator, *,
                    on_frame: Callable[[int], None] | None = None,
                    frame_size: tuple[int, int] | None = None) -> MotionTrack:
    """Run an estimator over a stream of BGR frames (each frame prepared once).

    Parameters
    ----------
    frames : iterable of (H, W, 3) uint8 BGR frames; consumed once, streaming.
    estimator : object with ``prepare`` / ``estimate`` (see module docstring).
    on_frame : called with the frame index after each frame (progress bars).
    frame_size : (width, height) of the video when ``frames`` are downscaled copies
        (motion parameters are resolution-independent; the track records the video's size).

    Returns
    -------
    MotionTrack with N-1 pairs (N = number of frames; an empty track for N < 2).
    """
    def prepared():
        for frame in frames:
            yield frame.shape[:2], estimator.prepare(frame)

    results: list[PairMotion] = []
    prev_state = None
    width = height = 0
    # prepare() (decode, grayscale, features) runs one frame ahead in a thread; estimate() here.
    for i, ((height, width), state) in enumerate(prefetch(prepared(), depth=4)):
        if prev_state is not None:
            results.append(estimator.estimate(prev_state, state))
        prev_state = state
        if on_frame is not None:
            on_frame(i)
    raw = np.array([r.params for r in results]).reshape(-1, 4)
    ok = np.array([r.ok for r in results], dtype=bool)
    if frame_size is not None:
        width, height = frame_size
    return MotionTrack(params=bridge_failures(raw, ok), ok=ok,
                       n_inliers=np.array([r.n_inliers for r in results], dtype=int),
                       width=width, height=height)
