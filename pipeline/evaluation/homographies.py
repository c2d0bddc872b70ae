"""The homographies the stabilization metrics are computed from: SIFT features and robust fits.

- ``M_i``: homography input_i -> output_i (original frame to stabilized frame);
- ``H_i``: homography output_i -> output_{i+1} (consecutive stabilized frames).

Both are fitted while the two videos stream (:func:`fit_many_homographies`); the scores
themselves are :mod:`pipeline.evaluation.metrics`' (docs/metrics.md).

Conventions
-----------
- Frames are BGR ``uint8`` arrays of shape ``(H, W, 3)``. Video decoding lives elsewhere.
- A homography maps column vectors ``(x, y, 1)`` of OpenCV pixel coordinates (pixel
  centres at integers, origin top-left, x right, y down) of its first frame to its second,
  normalised so that ``H[2, 2] == 1``.
- All coordinates are *original (input) frame pixels*. Keypoints found on a downscaled
  image are mapped back to full resolution, so the RANSAC threshold (5 px) is in full
  resolution pixels. A stabilized frame of another size has its coordinates scaled per axis
  onto the original frame's extent, so a pure crop-and-resize-back reads as a zoom.
- A failed fit (<= ``min_matches`` ratio-test matches, or RANSAC fails) is a NaN matrix in
  arrays of homographies. It is skipped and counted, never replaced by a previous one.
- Features are found on a *derained*, *contrast-stretched* grayscale image (:func:`derain`:
  a grey opening that removes bright structures a few pixels wide, i.e. rain streaks and
  snow flakes; :func:`stretch_contrast`: the 1st-99th percentiles to 0-255) with a SIFT
  contrast threshold of 0.02: streaks change from frame to frame and spoil the descriptors
  of the scene under them, and a rain veil, fog or night leaves few keypoints at SIFT's
  default threshold (docs/metrics.md, "Rain").
"""

from __future__ import annotations

import dataclasses
import functools
import os
from collections import deque
from collections.abc import Iterable, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import cv2
import numpy as np

from pipeline.core import geometry
from pipeline.core.threads import opencv_threads, single_threaded_blas

# Frames are scored at this longer side: metrics are scale-free (shake is reported in input
# pixels), and 480 keeps a 400-frame clip to seconds of SIFT rather than a minute.
DEFAULT_MAX_SIDE = 480
DEFAULT_N_FEATURES = 2000
#: SIFT's ``contrastThreshold`` (OpenCV's default is 0.04): a rain veil, fog or night leaves
#: too few keypoints at 0.04; frames with enough texture keep their ``n_features`` strongest
#: keypoints either way.
CONTRAST_THRESHOLD = 0.02
#: Width, in pixels of a SIFT image whose longer side is ``DEFAULT_MAX_SIDE``, of the
#: horizontal grey opening of :func:`derain`; scaled with the image (:func:`derain_width`).
DERAIN_PX = 9
#: Most feature-extraction threads a caller gets without asking (:func:`default_workers`):
#: beyond it the one fitting thread and the decoder set the pace.
MAX_DEFAULT_WORKERS = 8
_END = object()


#: Percentiles of the grey levels that :func:`stretch_contrast` maps to 0 and 255.
STRETCH_PERCENTILES = (1.0, 99.0)


def stretch_contrast(gray: np.ndarray) -> np.ndarray:
    """Map the 1st and 99th percentiles of ``gray`` linearly to 0 and 255 (clipped), only ever
    raising the contrast (a frame that already spans the range is returned unchanged)."""
    cdf = np.cumsum(np.bincount(gray.ravel(), minlength=256)) / max(gray.size, 1)
    lo, hi = (int(np.searchsorted(cdf, p / 100.0)) for p in STRETCH_PERCENTILES)
    gain = 255.0 / max(float(hi - lo), 1.0)
    if gain <= 1.0:
        return gray
    lut = np.clip((np.arange(256, dtype=np.float64) - lo) * gain, 0, 255).round().astype(np.uint8)
    return cv2.LUT(gray, lut)


def derain_width(longer_side: int) -> int:
    """The :func:`derain` width for a SIFT image with this longer side: ``DERAIN_PX`` at
    ``DEFAULT_MAX_SIDE``, scaled with the image and made odd (a centred element)."""
    return 2 * int(round(DERAIN_PX * longer_side / DEFAULT_MAX_SIDE / 2.0 - 0.5)) + 1


@dataclasses.dataclass(frozen=True)
class FrameFeatures:
    """SIFT features of one frame.

    Attributes
    ----------
    points : (K, 2) float32 array
        Keypoint positions ``(x, y)`` in pixels of a ``width`` x ``height`` frame.
    descriptors : (K, 128) float32 array
    width, height : int
        Size of the frame the points are expressed in.
    factor : float
        Downscale factor used for detection (``<= 1``); points are already mapped back.
    """

    points: np.ndarray
    descriptors: np.ndarray
    width: int
    height: int
    factor: float = 1.0

    def rescaled(self, width: int, height: int) -> FrameFeatures:
        """The same features with coordinates scaled per axis to a ``width`` x ``height`` frame."""
        if (width, height) == (self.width, self.height):
            return self
        sx, sy = width / self.width, height / self.height
        pts = (self.points + 0.5) * np.array([sx, sy], dtype=np.float32) - 0.5
        return dataclasses.replace(self, points=pts.astype(np.float32), width=width, height=height)


def derain(gray: np.ndarray, width_px: int) -> np.ndarray:
    """Grey opening with a ``1 x width_px`` horizontal element: bright structures narrower than
    ``width_px`` (rain streaks, snow flakes) are flattened to their surroundings; ``width_px <= 1``
    returns ``gray`` unchanged."""
    if width_px <= 1:
        return gray
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (int(width_px), 1))
    return cv2.morphologyEx(gray, cv2.MORPH_OPEN, kernel)


def extract_features(frame_bgr: np.ndarray, *, max_side: int = DEFAULT_MAX_SIDE, n_features: int = DEFAULT_N_FEATURES,
                     contrast: float = CONTRAST_THRESHOLD, derain_px: int | None = None,
                     stretch: bool = True) -> FrameFeatures:
    """Grayscale, downscale so the longer side is <= ``max_side``, derain, stretch, SIFT.

    Parameters
    ----------
    frame_bgr : (H, W, 3) uint8 array
    max_side : int
        Longest side of the image SIFT runs on.
    n_features : int
        ``nfeatures`` of ``cv2.SIFT_create``.
    contrast : float
        ``contrastThreshold`` of ``cv2.SIFT_create``.
    derain_px : int or None
        Width of the :func:`derain` opening on the SIFT image; None: :func:`derain_width` of
        its longer side; 0 turns deraining off.
    stretch : bool
        :func:`stretch_contrast` before SIFT (its contrast threshold is absolute: a night or
        fog frame would otherwise keep a few dozen keypoints).

    Returns
    -------
    FrameFeatures with points in full-resolution ``(W, H)`` pixels.
    """
    frame = np.asarray(frame_bgr)
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise ValueError(f"expected a BGR uint8 frame of shape (H, W, 3), got {frame.dtype} {frame.shape}")
    h, w = frame.shape[:2]
    gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    factor = min(1.0, max_side / max(h, w))
    if factor < 1.0:
        gray = cv2.resize(gray, (max(1, round(w * factor)), max(1, round(h * factor))), interpolation=cv2.INTER_AREA)
    if derain_px is None:
        derain_px = derain_width(max(gray.shape))
    gray = derain(gray, derain_px)
    if stretch:
        gray = stretch_contrast(gray)
    # a SIFT object is not safe to share between threads: one per call (creating it costs ~µs)
    keypoints, desc = cv2.SIFT_create(nfeatures=n_features, contrastThreshold=contrast).detectAndCompute(gray, None)
    small = np.array([kp.pt for kp in keypoints], dtype=np.float32).reshape(-1, 2)
    fx, fy = gray.shape[1] / w, gray.shape[0] / h
    points = ((small + 0.5) / np.array([fx, fy], dtype=np.float32) - 0.5).astype(np.float32)
    desc = np.zeros((0, 128), np.float32) if desc is None else desc.astype(np.float32)
    return FrameFeatures(points, desc, w, h, factor)


def _two_nearest(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Brute-force L2 kNN (k=2) of rows of ``a`` among rows of ``b`` (as BFMatcher NORM_L2).

    Returns the index of the nearest neighbour and the squared distances to the two nearest.
    The product runs in numpy's BLAS, which :func:`fit_many_homographies` holds to one
    thread (its workers would spin against the SIFT threads): ~3x faster than ``cv2.gemm``.
    ``|a_i|^2`` is the same along a row, so it is added to the two selected distances only
    (two fewer passes over the K x K matrix; the ranking is unchanged).
    """
    d2 = a @ b.T
    d2 *= -2.0
    d2 += (b * b).sum(1)[None, :]
    rows = np.arange(len(a))
    nearest = np.argmin(d2, axis=1)
    first = d2[rows, nearest].copy()
    d2[rows, nearest] = np.inf
    second = d2.min(axis=1)
    norms = (a * a).sum(1)
    return nearest, np.maximum(first + norms, 0.0), np.maximum(second + norms, 0.0)


#: Model selection of ``M_i`` and ``H_i``: a similarity fitted to the same matches that keeps
#: at least this share of the homography's RANSAC inliers is the fit (:func:`fit_homography`).
SIMILARITY_SHARE = 0.9


def fit_homography(
    feat_a: FrameFeatures, feat_b: FrameFeatures, *, ratio: float = 0.7, ransac_px: float = 5.0, min_matches: int = 10,
    prefer_similarity: bool = False,
) -> np.ndarray | None:
    """Homography from frame a to frame b: kNN matching, Lowe ratio test, RANSAC.

    Parameters
    ----------
    feat_a, feat_b : FrameFeatures
        Both expressed in the same pixel frame (see ``FrameFeatures.rescaled``).
    ratio : float
        Lowe ratio: keep a match when ``d1 < ratio * d2``.
    ransac_px : float
        RANSAC reprojection threshold in pixels of the features' coordinates.
    min_matches : int
        More than this many ratio-test matches, and RANSAC inliers, are required.
    prefer_similarity : bool
        Model selection (for ``M_i`` and ``H_i``): a 4-DoF similarity fitted by RANSAC to the same
        matches that keeps at least :data:`SIMILARITY_SHARE` of the homography's inliers is
        returned instead. Where matches are few and clustered (a dark road lit in one
        corner) the homography's extra degrees of freedom extrapolate: on a night dashcam
        clip warped by a near-identity similarity, 39 of 149 homographies read a distortion
        below 0.95 (scale 1.25 along one axis) while the similarity kept as many inliers or
        more. The same holds for the pair fits ``H_i`` the shake is measured on: the wild
        homographies of a dark pair were a third of that clip's residual shake (3.74 px
        -> 1.70 px for the input itself). A warp that really shears or bends the frame
        moves matches away from any similarity, keeps the homography, and is measured.

    Returns
    -------
    (3, 3) float64 array with ``H[2, 2] == 1`` mapping points of a to points of b, or None
    when there are too few matches or the fit fails.
    """
    if len(feat_a.descriptors) < 2 or len(feat_b.descriptors) < 2:
        return None
    nearest, first, second = _two_nearest(feat_a.descriptors, feat_b.descriptors)
    good = first < (ratio * ratio) * second
    # One match per target keypoint (the closest): on low-contrast frames many keypoints
    # can pass the ratio test onto one "hub" descriptor, and RANSAC then fits a collapse.
    order = np.flatnonzero(good)[np.argsort(first[good], kind="stable")]
    _, first_of_target = np.unique(nearest[order], return_index=True)
    good = np.zeros_like(good)
    good[order[first_of_target]] = True
    if int(good.sum()) <= min_matches:
        return None
    src = feat_a.points[good].reshape(-1, 1, 2)
    dst = feat_b.points[nearest[good]].reshape(-1, 1, 2)
    hom, mask = cv2.findHomography(src, dst, cv2.RANSAC, ransac_px)
    if hom is None or mask is None or not np.all(np.isfinite(hom)) or abs(hom[2, 2]) < 1e-12:
        return None
    # A fit carried by a handful of inliers out of many matches is a degenerate guess (seen
    # on low-contrast fog frames): it fails like too few matches, it is not a score.
    if int(mask.sum()) <= min_matches:
        return None
    hom = hom / hom[2, 2]
    if np.linalg.det(hom[:2, :2]) <= 1e-12:  # singular or mirrored: not a camera motion
        return None
    if not plausible_homography(hom, feat_a.width, feat_a.height):
        return None
    if prefer_similarity:
        sim, sim_mask = cv2.estimateAffinePartial2D(src, dst, method=cv2.RANSAC, ransacReprojThreshold=ransac_px,
                                                    maxIters=2000, confidence=0.995, refineIters=10)
        if sim is not None and sim_mask is not None and int(sim_mask.sum()) >= SIMILARITY_SHARE * int(mask.sum()):
            sim_h = geometry.homogeneous(sim)
            if np.all(np.isfinite(sim_h)) and plausible_homography(sim_h, feat_a.width, feat_a.height):
                return sim_h
    return hom


# A fit beyond these is a RANSAC accident (seen on rain frames: a 3.4x "zoom" between
# consecutive frames), not a camera motion; it is a failed fit, never a score.
MAX_SCALE_CHANGE = 3.0
MAX_PERSPECTIVE_SHIFT = 0.5


def plausible_homography(hom: np.ndarray, width: int, height: int) -> bool:
    """Both singular values of ``H[:2, :2]`` within [1/3, 3], and the projective row moving
    the image's far corner by less than half its scale (``|h20| W + |h21| H < 0.5``)."""
    sv = np.linalg.svd(hom[:2, :2], compute_uv=False)
    if sv[0] > MAX_SCALE_CHANGE or sv[1] < 1.0 / MAX_SCALE_CHANGE:
        return False
    return abs(hom[2, 0]) * width + abs(hom[2, 1]) * height < MAX_PERSPECTIVE_SHIFT


def default_workers() -> int:
    """Feature-extraction threads when a caller names none: one per core this process may run
    on, at most :data:`MAX_DEFAULT_WORKERS`.

    Scoring is SIFT-bound (~80 % of its CPU time) and SIFT releases the GIL, so the
    extraction scales with the cores; the numbers are the same for any count (features are
    per frame, the fits run in frame order).
    """
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # no affinity API (not Linux)
        cores = os.cpu_count() or 1
    return max(1, min(cores, MAX_DEFAULT_WORKERS))


def fit_video_homographies(
    original_frames: Iterable[np.ndarray], stabilized_frames: Iterable[np.ndarray], *, max_side: int = DEFAULT_MAX_SIDE,
    n_features: int = DEFAULT_N_FEATURES, progress: Any = None, workers: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Stream two videos and fit ``M_i`` (input_i -> output_i) and ``H_i`` (output_i -> output_{i+1}).

    Each frame's features are extracted once (on ``workers`` threads, a few frames ahead;
    None: :func:`default_workers`);
    only features are kept, and only the previous output frame's. Output coordinates are
    scaled onto the original frame's size. ``progress`` is an object with ``update(n)``
    (tqdm) or a callable given the number of frames done.

    Returns
    -------
    io : (N, 3, 3) float64, NaN for failed frames; oo : (N-1, 3, 3) float64, NaN for failed pairs.
    """
    fits = fit_many_homographies(original_frames, {"stabilized": stabilized_frames}, max_side=max_side,
                                 n_features=n_features, progress=progress, workers=workers)
    return fits["stabilized"]


def fit_many_homographies(
    original_frames: Iterable[np.ndarray], stabilized: Mapping[str, Iterable[np.ndarray]], *,
    max_side: int = DEFAULT_MAX_SIDE, n_features: int = DEFAULT_N_FEATURES, progress: Any = None,
    workers: int | None = None,
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """:func:`fit_video_homographies` for several stabilizations of one original, in one pass.

    The original frame's features are extracted once and matched against every output's
    (scoring M methods costs M + 1 feature extractions per frame, not 2 M); each output's
    features serve both its ``M_i`` and its ``H_{i-1}``, ``H_i``. All videos are decoded in
    lockstep (on the calling thread), features are extracted on ``workers`` threads and the
    fits run on one more, in frame order; only the features of frames not yet fitted, and
    the previous output features of each video, are kept.

    Parameters
    ----------
    original_frames : iterable of (H, W, 3) uint8 BGR frames.
    stabilized : name -> iterable of frames, each with as many frames as the original.
    max_side, n_features, progress, workers : as :func:`fit_video_homographies`.

    Returns
    -------
    dict name -> ``(io, oo)``: (N, 3, 3) and (N-1, 3, 3) float64, NaN for failed fits.
    """
    workers = default_workers() if workers is None else int(workers)
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    extract = functools.partial(extract_features, max_side=max_side, n_features=n_features)
    names = list(stabilized)
    io: dict[str, list] = {n: [] for n in names}
    oo: dict[str, list] = {n: [] for n in names}
    prev: dict[str, FrameFeatures | None] = dict.fromkeys(names)
    pending: deque = deque()   # (features future of the input, futures of the outputs)
    fitting: deque = deque()   # futures of fit jobs, in frame order
    nan = np.full((3, 3), np.nan)
    done = 0
    ahead = 2 * workers

    def fit_frame(feat_in: FrameFeatures, feats_out: list[FrameFeatures], feats_prev: list[FrameFeatures | None]):
        out = []
        for feat_out, feat_prev in zip(feats_out, feats_prev):
            # model selection for both (see fit_homography): M_i for distortion, H_i for the path
            m = fit_homography(feat_in, feat_out, prefer_similarity=True)
            h = fit_homography(feat_prev, feat_out, prefer_similarity=True) if feat_prev is not None else None
            out.append((m, h, feat_prev is not None))
        return out

    def collect(fut: Future) -> None:
        nonlocal done
        for name, (m, h, has_prev) in zip(names, fut.result()):
            io[name].append(nan if m is None else m)
            if has_prev:
                oo[name].append(nan if h is None else h)
        done += 1
        if hasattr(progress, "update"):
            progress.update(1)
        elif progress is not None:
            progress(done)

    def schedule(fut_in: Future, futs_out: list[Future]) -> None:
        feat_in = fut_in.result()
        feats_out = [f.result().rescaled(feat_in.width, feat_in.height) for f in futs_out]
        feats_prev = [prev[n] for n in names]
        for name, feat in zip(names, feats_out):
            prev[name] = feat
        fitting.append(fitter.submit(fit_frame, feat_in, feats_out, feats_prev))
        while len(fitting) > ahead:
            collect(fitting.popleft())

    outputs = {n: iter(frames) for n, frames in stabilized.items()}
    # with two extraction threads SIFT's own parallel_for_ only oversubscribes the cores
    # (measured: about 10 % more wall time on 2 cores, the same numbers)
    with opencv_threads(1 if workers > 1 else None), single_threaded_blas(), \
            ThreadPoolExecutor(max_workers=workers) as pool, ThreadPoolExecutor(max_workers=1) as fitter:
        for f_in in original_frames:
            fut_in = pool.submit(extract, f_in)
            futs_out = []
            for name in names:
                f_out = next(outputs[name], _END)
                if f_out is _END:
                    raise ValueError(f"the stabilized video ({name}) has fewer frames than the original")
                # an unchanged frame (e.g. an output identical to its input) reuses the input's features
                same = np.shape(f_in) == np.shape(f_out) and np.array_equal(f_in, f_out)
                futs_out.append(fut_in if same else pool.submit(extract, f_out))
            pending.append((fut_in, futs_out))
            while len(pending) > ahead:
                schedule(*pending.popleft())
        for name in names:
            if next(outputs[name], _END) is not _END:
                raise ValueError(f"the stabilized video ({name}) has more frames than the original")
        while pending:
            schedule(*pending.popleft())
        while fitting:
            collect(fitting.popleft())
    return {n: (np.array(io[n]).reshape(-1, 3, 3), np.array(oo[n]).reshape(-1, 3, 3)) for n in names}
