"""Video-stabilization metrics: cropping ratio, distortion, stability, residual shake.

The field's definitions (docs/metrics.md), computed from SIFT homographies:

- ``M_i``: homography input_i -> output_i (original frame to stabilized frame).
- ``H_i``: homography output_i -> output_{i+1} (consecutive stabilized frames).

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

Stability and residual shake (reported) come from the **per-pair motion** of the output:
each ``H_k`` is reduced to the similarity it applies at the frame centre (translation of
the centre, rotation, log scale; :func:`pair_motions`), and the output's camera path is the
running sum of those over the successful pairs (:func:`motion_path`). Every step is bounded
(a fit is only accepted within the plausibility limits), so the path cannot diverge
however long the clip or however much the camera zooms. The field's definition chains the
homographies instead (``P_{k+1} = H_k P_k``, :func:`chain_path`); on forward walks its
scale compounds and its translations (those of the top-left pixel) blow up. It is kept as
``stability_chained`` and ``residual_shake_chained_px`` for comparison with published
numbers, and takes no part in validity.

- Stability: a sequence whose peak-to-peak is <= ``ZERO_ENERGY_ATOL`` (px or rad) has no
  energy outside DC (nothing moves; 1.0 when nothing moves at all). The score is
  amplitude-blind, which is why ``residual_shake`` exists.
- Residual shake: the path's deviation from its centred moving average (the half-width at
  index i is ``min(window // 2, i, n - 1 - i)``, so a constant-velocity path has zero
  residual everywhere; the two end samples always have zero residual), measured as the
  displacement it causes at the four frame corners, so rotation and zoom jitter count in
  pixels too.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
from collections import deque
from collections.abc import Iterable, Iterator, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import cv2
import numpy as np

from pipeline.core.geometry import high_pass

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

ZERO_ENERGY_ATOL = 1e-9
N_LOW_BINS = 5
SHAKE_WINDOW = 15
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
    ``cv2.gemm`` rather than ``@``: OpenBLAS threads spin against the SIFT threads (3x the CPU).
    ``|a_i|^2`` is the same along a row, so it is added to the two selected distances only
    (two fewer passes over the K x K matrix; the ranking is unchanged).
    """
    d2 = cv2.gemm(a, b, -2.0, None, 0.0, flags=cv2.GEMM_2_T)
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
            sim_h = np.vstack([sim, [0.0, 0.0, 1.0]])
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


def _as_homographies(homographies) -> np.ndarray:
    """(N, 3, 3) float64, normalised to ``H[2, 2] == 1``; failed (NaN) matrices stay NaN."""
    h = np.asarray(homographies, dtype=np.float64).reshape(-1, 3, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        return h / h[:, 2:3, 2:3]


def _scored(homographies) -> np.ndarray:
    h = _as_homographies(homographies)
    return h[np.all(np.isfinite(h), axis=(1, 2))]


def _finite(value: float) -> float:
    """``value`` as a float, NaN when it is not finite (an overflowed chain is no score)."""
    value = float(value)
    return value if np.isfinite(value) else float("nan")


def rotation_deg(hom: np.ndarray) -> np.ndarray | float:
    """Rotation angle ``atan2(H10, H00)`` in degrees of (..., 3, 3) or (..., 2, 3) matrices.

    Positive turns +x towards +y: clockwise on screen, as in ``pipeline.core.motion``.
    """
    h = np.asarray(hom, dtype=np.float64)
    out = np.degrees(np.arctan2(h[..., 1, 0], h[..., 0, 0]))
    return float(out) if np.ndim(out) == 0 else out


def cropping_ratio(homographies) -> float:
    """Mean over scored frames of ``min(1 / sqrt(M00^2 + M01^2), 1)``; NaN if none scored.

    ``homographies``: (N, 3, 3) input_i -> output_i; NaN matrices are failed frames.
    """
    h = _scored(homographies)
    if len(h) == 0:
        return float("nan")
    scale = np.hypot(h[:, 0, 0], h[:, 0, 1])
    return float(np.mean(np.minimum(1.0 / scale, 1.0)))


def distortion_svd(homographies) -> float:
    """Min over scored frames of ``sigma_min / sigma_max`` of ``M[:2, :2]`` (the reported one)."""
    h = _scored(homographies)
    if len(h) == 0:
        return float("nan")
    sv = np.linalg.svd(h[:, :2, :2], compute_uv=False)
    return float(np.min(sv[:, 1] / sv[:, 0]))


def distortion_eig(homographies) -> float:
    """Min over scored frames of ``|lambda_min| / |lambda_max|`` of ``M[:2, :2]``.

    The widely copied variant; it misses shear and anisotropic scale under rotation.
    """
    h = _scored(homographies)
    if len(h) == 0:
        return float("nan")
    ev = np.sort(np.abs(np.linalg.eigvals(h[:, :2, :2])), axis=1)
    return float(np.min(ev[:, 0] / ev[:, 1]))


# --- the output's path from per-pair motion (reported) --------------------------------------


def frame_centre(width: int, height: int) -> np.ndarray:
    """``((W - 1) / 2, (H - 1) / 2)``: the centre of a frame in pixel coordinates."""
    return np.array([(width - 1) / 2.0, (height - 1) / 2.0])


def frame_corner_offsets(width: int, height: int) -> np.ndarray:
    """(4, 2) offsets of the corner pixels' centres from the frame centre."""
    hx, hy = (width - 1) / 2.0, (height - 1) / 2.0
    return np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])


def pair_motions(pair_homographies, width: int, height: int) -> np.ndarray:
    """The similarity each pair homography applies at the frame centre.

    For ``H`` mapping output_k to output_{k+1}: ``d = H(c) - c`` is the motion of the frame
    centre ``c`` (pixels), and the rotation and log scale are those of the closest
    similarity (least squares) to the Jacobian ``J`` of ``H`` at ``c`` (``a = (J00 + J11) / 2``,
    ``b = (J10 - J01) / 2``, ``theta = atan2(b, a)``, ``log_s = log hypot(a, b)``), so a
    zoom or a roll about the centre moves nothing else.

    Parameters
    ----------
    pair_homographies : (N, 3, 3); NaN matrices (failed fits) give NaN rows.
    width, height : the frame size the homographies are expressed in.

    Returns
    -------
    (N, 4) float64: ``dx, dy`` (px), ``dtheta`` (rad, positive turns +x towards +y), ``dlog_s``.
    """
    h = _as_homographies(pair_homographies)
    out = np.full((len(h), 4), np.nan)
    ok = np.all(np.isfinite(h), axis=(1, 2))
    if not ok.any():
        return out
    h = h[ok]
    c = frame_centre(width, height)
    a, t, g = h[:, :2, :2], h[:, :2, 2], h[:, 2, :2]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        w = g @ c + 1.0
        mapped = (a @ c + t) / w[:, None]
        jac = (a - mapped[:, :, None] * g[:, None, :]) / w[:, None, None]
        ca = (jac[:, 0, 0] + jac[:, 1, 1]) / 2.0
        sb = (jac[:, 1, 0] - jac[:, 0, 1]) / 2.0
        out[ok] = np.column_stack([mapped - c, np.arctan2(sb, ca), np.log(np.hypot(ca, sb))])
    out[~np.all(np.isfinite(out), axis=1)] = np.nan
    return out


def motion_path(pair_homographies, width: int, height: int) -> np.ndarray:
    """The output's camera path: the running sum of :func:`pair_motions` over the successful pairs.

    Returns
    -------
    (K + 1, 4) array ``x, y, theta, log_s`` starting at 0, K = number of successful pairs. A
    failed pair is left out (it does not freeze the path for a step).
    """
    steps = pair_motions(pair_homographies, width, height)
    steps = steps[np.all(np.isfinite(steps), axis=1)]
    return np.vstack([np.zeros((1, 4)), np.cumsum(steps, axis=0)])


def _band_energies(sequence: np.ndarray, n_low: int) -> tuple[float, float] | None:
    """(energy of bins 1..n_low, energy of bins 1..n//2) of ``|FFT|^2``; None for a constant."""
    x = np.asarray(sequence, dtype=np.float64).ravel()
    if np.ptp(x) <= ZERO_ENERGY_ATOL:
        return None
    power = np.abs(np.fft.fft(x)) ** 2
    half = power[1 : len(x) // 2 + 1]
    return float(half[:n_low].sum()), float(half.sum())


def low_frequency_ratio(*sequences: np.ndarray, n_low: int = N_LOW_BINS) -> float:
    """Energy of the ``n_low`` lowest non-DC bins over all bins 1 .. n//2 of ``|FFT|^2``.

    Several sequences (the x and y of one path) pool their energies. A sequence whose
    peak-to-peak is <= ``ZERO_ENERGY_ATOL`` adds none; 1.0 when none has any (nothing
    moves). NaN if a sequence has fewer than 2 samples or a non-finite value. Sequences
    with n // 2 <= ``n_low`` (under 12 samples for 5 bins) trivially score 1.0.
    """
    low = total = 0.0
    for seq in sequences:
        x = np.asarray(seq, dtype=np.float64).ravel()
        if len(x) < 2 or not np.all(np.isfinite(x)):
            return float("nan")
        bands = _band_energies(x, n_low)
        if bands is not None:
            low, total = low + bands[0], total + bands[1]
    if total <= 0.0:
        return 1.0
    return _finite(low / total)


def stability_scores(pair_homographies, width: int, height: int) -> tuple[float, float, float]:
    """Stability ``(mean, translation, rotation)`` of the output's :func:`motion_path` (reported).

    Translation: the pooled low-frequency ratio of the path's x and y (pixels of the frame
    centre); rotation: that of its angle.
    """
    path = motion_path(pair_homographies, width, height)
    trans = low_frequency_ratio(path[:, 0], path[:, 1])
    rot = low_frequency_ratio(path[:, 2])
    return (trans + rot) / 2.0, trans, rot


def residual_shake(pair_homographies, width: int, height: int, *, window: int = SHAKE_WINDOW) -> float:
    """RMS over frames and the 4 frame corners of the displacement caused by the residual of
    the :func:`motion_path` about its centred moving average (reported).

    With the residual ``(rx, ry, r_theta, r_log_s)`` of frame k, corner offset ``q`` (from
    the centre) moves by ``(exp(r_log_s) R(r_theta) - I) q + (rx, ry)``.

    Returns
    -------
    float, in input pixels; NaN when fewer than two path samples.
    """
    path = motion_path(pair_homographies, width, height)
    if len(path) < 2:
        high_pass(np.zeros((1, 4)), window)  # still validate the window
        return float("nan")
    r = high_pass(path, window)
    q = frame_corner_offsets(width, height)
    s, th = np.exp(r[:, 3]), r[:, 2]
    lin = np.empty((len(r), 2, 2))
    lin[:, 0, 0], lin[:, 0, 1] = s * np.cos(th) - 1.0, -s * np.sin(th)
    lin[:, 1, 0], lin[:, 1, 1] = s * np.sin(th), s * np.cos(th) - 1.0
    disp = np.einsum("nij,kj->nki", lin, q) + r[:, None, :2]
    return _finite(np.sqrt(np.mean(np.sum(disp ** 2, axis=-1))))


# --- the field's chained path (kept for comparison with published numbers) -----------------


def chain_path(pair_homographies) -> np.ndarray:
    """Camera path ``P_0 = I``, ``P_{k+1} = H @ P_k`` over the successful pairs (the field's).

    Parameters
    ----------
    pair_homographies : (N-1, 3, 3) output_i -> output_{i+1}; NaN matrices are skipped.

    Returns
    -------
    (K + 1, 3, 3) array, K = number of successful pairs.
    """
    h = _scored(pair_homographies)
    path = np.empty((len(h) + 1, 3, 3))
    path[0] = np.eye(3)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        for k, step in enumerate(h):
            path[k + 1] = step @ path[k]
            path[k + 1] /= path[k + 1, 2, 2]
    return path


def stability_scores_chained(pair_homographies) -> tuple[float, float, float]:
    """The field's stability ``(mean, translation, rotation)`` of the :func:`chain_path`.

    Translation sequence ``sqrt(P02^2 + P12^2)`` (pixels of the top-left pixel), rotation
    ``atan2(P10, P00)``. Meaningless once the chain diverges (forward walks).
    """
    path = chain_path(pair_homographies)
    with np.errstate(over="ignore", invalid="ignore"):
        trans = low_frequency_ratio(np.hypot(path[:, 0, 2], path[:, 1, 2]))
    rot = low_frequency_ratio(np.arctan2(path[:, 1, 0], path[:, 0, 0]))
    return (trans + rot) / 2.0, trans, rot


def residual_shake_chained(pair_homographies, *, window: int = SHAKE_WINDOW, px_scale: float = 1.0) -> float:
    """RMS of the residual of the chained path's translation ``(P02, P12)`` about its centred
    moving average (the previous definition; it diverges with the chain).

    Returns
    -------
    float, in input pixels times ``px_scale``; NaN when fewer than two path samples or the
    chain overflowed.
    """
    t = chain_path(pair_homographies)[:, :2, 2]
    if len(t) < 2:
        high_pass(np.zeros((1, 2)), window)
        return float("nan")
    with np.errstate(over="ignore", invalid="ignore"):
        r = high_pass(t, window)
        return _finite(np.sqrt(np.mean(np.sum(r ** 2, axis=1))) * px_scale)


@dataclasses.dataclass
class VideoScores:
    """Scores of one stabilized video against its original.

    ``stability*`` and ``residual_shake_px`` come from the per-pair motion path (reported);
    ``stability_chained`` and ``residual_shake_chained_px`` from the field's chained path
    (comparison only: not part of ``valid``, NaN when the chain overflowed).
    ``n_failed_io`` counts failed input_i -> output_i fits (of ``n_frames``);
    ``n_failed_oo`` failed output_i -> output_{i+1} fits (of ``n_frames - 1``).
    """

    cropping: float
    distortion: float
    distortion_eig: float
    stability: float
    stability_translation: float
    stability_rotation: float
    residual_shake_px: float
    stability_chained: float
    residual_shake_chained_px: float
    n_frames: int
    n_failed_io: int
    n_failed_oo: int
    valid: bool

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


#: The scores that must be finite for a video to be valid (the chained variants are not).
VALIDITY_SCORES = ("cropping", "distortion", "distortion_eig", "stability", "stability_translation",
                   "stability_rotation", "residual_shake_px")


def _n_failed(homographies) -> int:
    h = _as_homographies(homographies)
    return int(np.sum(~np.all(np.isfinite(h), axis=(1, 2))))


def scores_from_homographies(io_homographies, oo_homographies, *, width: int, height: int,
                             min_valid_fraction: float = 0.8) -> VideoScores:
    """All scores from (N, 3, 3) input->output and (N-1, 3, 3) output->output homographies.

    ``width``, ``height``: the (input) frame size the homographies are expressed in.

    Valid (a *success*): N >= 2, every score of :data:`VALIDITY_SCORES` finite, at least
    ``min_valid_fraction`` of each kind of fit succeeded, and distortion <= 1 (the paper's
    wording; always true of the SVD distortion, see docs/metrics.md).
    """
    io = np.asarray(io_homographies, dtype=np.float64).reshape(-1, 3, 3)
    oo = np.asarray(oo_homographies, dtype=np.float64).reshape(-1, 3, 3)
    n = len(io)
    if len(oo) != max(n - 1, 0):
        raise ValueError(f"need N-1 = {max(n - 1, 0)} pair homographies for N = {n} frames, got {len(oo)}")
    stab, st_t, st_r = stability_scores(oo, width, height)
    fail_io, fail_oo = _n_failed(io), _n_failed(oo)
    values = dict(
        cropping=cropping_ratio(io), distortion=distortion_svd(io), distortion_eig=distortion_eig(io),
        stability=stab, stability_translation=st_t, stability_rotation=st_r,
        residual_shake_px=residual_shake(oo, width, height),
    )
    valid = (
        n >= 2
        and all(np.isfinite(values[k]) for k in VALIDITY_SCORES)
        and (n - fail_io) >= min_valid_fraction * n
        and (n - 1 - fail_oo) >= min_valid_fraction * (n - 1)
        and values["distortion"] <= 1.0
    )
    return VideoScores(**values, stability_chained=_finite(stability_scores_chained(oo)[0]),
                       residual_shake_chained_px=residual_shake_chained(oo),
                       n_frames=n, n_failed_io=fail_io, n_failed_oo=fail_oo, valid=bool(valid))


def fit_video_homographies(
    original_frames: Iterable[np.ndarray], stabilized_frames: Iterable[np.ndarray], *, max_side: int = DEFAULT_MAX_SIDE,
    n_features: int = DEFAULT_N_FEATURES, progress: Any = None, workers: int = 2,
) -> tuple[np.ndarray, np.ndarray]:
    """Stream two videos and fit ``M_i`` (input_i -> output_i) and ``H_i`` (output_i -> output_{i+1}).

    Each frame's features are extracted once (on ``workers`` threads, a few frames ahead);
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


@contextlib.contextmanager
def _opencv_threads(n: int | None):
    """OpenCV's own thread count set to ``n`` for the block (None: unchanged), then restored.

    With two extraction threads, SIFT's internal ``parallel_for_`` only oversubscribes the
    cores (measured: about 10 % more wall time on 2 cores, the same numbers).
    """
    if n is None:
        yield
        return
    before = cv2.getNumThreads()
    cv2.setNumThreads(n)
    try:
        yield
    finally:
        cv2.setNumThreads(before)


class _SizeOf:
    """An iterator over frames that remembers the first frame's ``(width, height)``."""

    def __init__(self, frames: Iterable[np.ndarray]):
        self._it = iter(frames)
        self.size: tuple[int, int] | None = None

    def __iter__(self) -> Iterator[np.ndarray]:
        return self

    def __next__(self) -> np.ndarray:
        frame = next(self._it)
        if self.size is None:
            shape = np.shape(frame)
            self.size = (int(shape[1]), int(shape[0])) if len(shape) >= 2 else (0, 0)
        return frame


def fit_many_homographies(
    original_frames: Iterable[np.ndarray], stabilized: Mapping[str, Iterable[np.ndarray]], *,
    max_side: int = DEFAULT_MAX_SIDE, n_features: int = DEFAULT_N_FEATURES, progress: Any = None, workers: int = 2,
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
    extract = functools.partial(extract_features, max_side=max_side, n_features=n_features)
    names = list(stabilized)
    io: dict[str, list] = {n: [] for n in names}
    oo: dict[str, list] = {n: [] for n in names}
    prev: dict[str, FrameFeatures | None] = dict.fromkeys(names)
    pending: deque = deque()   # (features future of the input, futures of the outputs)
    fitting: deque = deque()   # futures of fit jobs, in frame order
    nan = np.full((3, 3), np.nan)
    done = 0
    ahead = 2 * max(1, workers)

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
    with _opencv_threads(1 if workers > 1 else None), ThreadPoolExecutor(max_workers=max(1, workers)) as pool, \
            ThreadPoolExecutor(max_workers=1) as fitter:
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


def score_many(
    original_frames: Iterable[np.ndarray], stabilized: Mapping[str, Iterable[np.ndarray]], *,
    max_side: int = DEFAULT_MAX_SIDE, progress: Any = None, n_features: int = DEFAULT_N_FEATURES,
    min_valid_fraction: float = 0.8, workers: int = 2,
) -> dict[str, VideoScores]:
    """:func:`score_videos` for several stabilizations of one original (one decoding pass,
    the original's features extracted once; see :func:`fit_many_homographies`)."""
    frames = _SizeOf(original_frames)
    fits = fit_many_homographies(frames, stabilized, max_side=max_side, n_features=n_features,
                                 progress=progress, workers=workers)
    width, height = frames.size or (0, 0)
    return {n: scores_from_homographies(io, oo, width=width, height=height, min_valid_fraction=min_valid_fraction)
            for n, (io, oo) in fits.items()}


def score_videos(
    original_frames: Iterable[np.ndarray], stabilized_frames: Iterable[np.ndarray], *, max_side: int = DEFAULT_MAX_SIDE,
    progress: Any = None, n_features: int = DEFAULT_N_FEATURES, min_valid_fraction: float = 0.8, workers: int = 2,
) -> VideoScores:
    """Score a stabilized video against its original (same frame count N), streaming.

    Parameters
    ----------
    original_frames, stabilized_frames : iterables of (H, W, 3) uint8 BGR frames
        The stabilized frames may have another size (see module notes).
    max_side, n_features : feature extraction settings (``extract_features``).
    progress : tqdm-like object or callable, updated once per frame.
    min_valid_fraction : float
        Fraction of each kind of fit that must succeed for a valid video.
    workers : int
        Feature-extraction threads.
    """
    return score_many(original_frames, {"stabilized": stabilized_frames}, max_side=max_side, progress=progress,
                      n_features=n_features, min_valid_fraction=min_valid_fraction, workers=workers)["stabilized"]

