"""Rolling-shutter motion: per-row-band pair motions, a continuous camera path, and the readout.

A rolling shutter exposes row ``y`` of frame ``i`` at time ``i + r * y / H`` (in frames),
``r`` the readout as a fraction of the frame interval. A 4-DoF similarity per pair cannot
describe such a pair under fast shake or vibration: each row band of it moved by a
different amount ("jello"). This module measures that and explains it by one continuous
camera path, following the idea of Grundmann et al. 2012 ("Calibration-free rolling
shutter removal": a mixture of per-band motions with soft weights over the rows) with the
readout found per clip.

1. :func:`track_corners`: the corners of frame i tracked into frame i + 1 by Lucas-Kanade,
   started where the pair's global motion (the default estimator's) puts them, so the
   tracks inherit its robustness (a track far from that prediction is not scene).
2. :func:`band_motions`: per pair, ``K`` similarities, one per horizontal row band, each a
   weighted Huber fit of all tracks with Gaussian weights over the row distance to the
   band's centre (neighbouring bands share tracks: a smooth, never empty, mixture).
3. :func:`fit_path`: the camera path ``c(t)`` in additive coordinates
   (:func:`pipeline.core.motion.to_additive`) on a fine time grid. A band of pair i whose
   tracks sit on rows ``y0`` (frame i) and ``y1`` (frame i + 1) observes the lag-1
   difference ``c(i + 1 + r y1 / H) - c(i + r y0 / H)``; the K bands of every pair sample
   the path at interleaved phases. Weighted least squares on those differences plus a
   second-difference smoothness penalty (the lag-1 differences alone leave any period-1
   component of the path free; the penalty resolves it to the smoothest path) gives the
   path at sub-frame times. A banded Cholesky solve: linear in the clip's length.
4. :func:`estimate_readout`: the readout ``r`` minimising the held-out prediction error of
   the band motions (even bands fitted, odd bands predicted, and the reverse), or 0 when
   the global-shutter model predicts within :data:`PARSIMONY` of the best: a
   global-shutter clip, whose bands move alike, gives ``r = 0``.

Pure numpy / OpenCV. Coordinates are OpenCV pixel coordinates of the tracking image; the
motions are in :mod:`pipeline.core.motion`'s convention (resolution-independent), so a path
found at the tracking resolution serves the video's.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.core import geometry, motion
from pipeline.core.banded import cho_solve_banded, cholesky_banded
from pipeline.estimation.protocol import MotionTrack
from pipeline.estimation.refine import (
    LK_LEVELS,
    LK_WINDOW,
    corner_distance_px,
    moved_by,
    weighted_similarities,
    weighted_similarity,
)

#: Row bands per pair: enough to resolve a 13 Hz vibration within a 30 ms readout, few
#: enough that each band still holds a dozen tracks at 300 corners a frame.
BAND_COUNT = 10
#: Gaussian width of a band's track weights over rows, in band heights.
BAND_SOFTNESS = 0.6
#: A band whose effective track count is below this is not observed.
MIN_SUPPORT = 6.0
#: Path samples per frame interval (the fine time grid).
SAMPLES_PER_FRAME = 12
#: Second-difference penalty of the path, relative to the mean observation weight.
SMOOTHNESS = 20.0
#: Readouts tried, as fractions of the frame interval (coarse grid; refined around the best).
READOUT_GRID = np.linspace(0.0, 1.0, 11)
#: A readout of 0 wins unless its held-out error exceeds the best's by more than this
#: fraction: a readout is found only where it explains the band motions at least twice as
#: well as a global shutter. Parallax, moving objects and noise also make bands move apart,
#: and some readout always fits them a little better. Measured with the streaming pass (first
#: 150 frames, err(0) / err(best)): 1.03-1.34 on 9 real clips where a readout of 13-45 ms
#: fitted best (correcting such readouts left 6 of 9 real clips shakier in an earlier run);
#: 3.6 and 7.9 on two phone clips (01, 05); 3.4-112 on the yardstick's 15 and 30 ms
#: readouts in every weather; 1.0-1.008 with a global shutter.
PARSIMONY = 1.0
#: A pair with fewer tracks than this has no band motions.
MIN_TRACKS = 12
#: The frame's tracks are kept unless the decluttered frame's similarity is this much closer
#: to the global motion (tracking px at the corners).
AGREE_PX = 0.5
#: Fewer decluttered corners than this fraction landing near the global motion's prediction
#: mean the global motion lost the scene (a wide search is tried).
LOST_FRACTION = 0.3
#: A track farther than this from where the global motion puts it is not scene (tracking
#: px): larger than the refinement's gate, since a rolling shutter moves rows apart.
GATE_PX = 4.0


def track_corners(prev_gray: np.ndarray, curr_gray: np.ndarray, corners: np.ndarray | None,
                  global_params: np.ndarray, *, gate_px: float = GATE_PX) -> tuple[np.ndarray, np.ndarray]:
    """Corners of ``prev_gray`` tracked into ``curr_gray``, started at the global prediction.

    Parameters
    ----------
    prev_gray, curr_gray : (H, W) uint8 tracking images of frames i and i + 1.
    corners : (K, 1, 2) float32 corners of ``prev_gray``
        (:func:`pipeline.estimation.refine.find_corners`), or None.
    global_params : (4,) the pair's global motion (:mod:`pipeline.core.motion`).
    gate_px : tracks landing farther than this from the prediction are dropped.

    Returns
    -------
    p0, p1 : (M, 2) float64 matching positions in frames i and i + 1 (M may be 0).
    """
    if corners is None or len(corners) == 0:
        return np.zeros((0, 2)), np.zeros((0, 2))
    h, w = prev_gray.shape
    pts = corners.reshape(-1, 2).astype(np.float64)
    predicted = moved_by(pts, global_params, w, h)
    start = predicted.astype(np.float32).reshape(-1, 1, 2)
    moved, status, _ = cv2.calcOpticalFlowPyrLK(prev_gray, curr_gray, corners.astype(np.float32), start.copy(),
                                                winSize=LK_WINDOW, maxLevel=LK_LEVELS,
                                                flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
    moved = moved.reshape(-1, 2).astype(np.float64)
    keep = (status.ravel() == 1) & (np.hypot(*(moved - predicted).T) < gate_px)
    return pts[keep], moved[keep]


def tracked_band_motions(p0: np.ndarray, p1: np.ndarray, width: int, height: int, global_params: np.ndarray, *,
                         n_bands: int = BAND_COUNT, gate_px: float = GATE_PX) -> BandMotions | None:
    """:func:`band_motions` of tracks already made: those landing within ``gate_px`` of the
    global motion's prediction (unobserved bands: the global motion).

    The streaming pass reuses the default estimator's refinement tracks
    (:attr:`pipeline.estimation.refine.Refinement.tracks`: Lucas-Kanade started at its
    coarse motion, which lands where :func:`track_corners` would to a few hundredths of a
    pixel) instead of tracking the pair again.

    Parameters
    ----------
    p0, p1 : (M, 2) corners of frame i and where they were tracked in frame i + 1 (px of the
        ``width`` x ``height`` tracking image).
    global_params : (4,) the pair's global motion.

    Returns
    -------
    BandMotions, or None when fewer than :data:`MIN_TRACKS` tracks agree.
    """
    p0 = np.asarray(p0, dtype=np.float64).reshape(-1, 2)
    p1 = np.asarray(p1, dtype=np.float64).reshape(-1, 2)
    keep = np.hypot(*(p1 - moved_by(p0, global_params, width, height)).T) < gate_px
    if keep.sum() < MIN_TRACKS:
        return None
    return band_motions(p0[keep], p1[keep], width, height, n_bands=n_bands, fallback=global_params)


@dataclass(frozen=True)
class BandMotions:
    """The row-band motions of one pair (i, i + 1).

    Attributes
    ----------
    params : (K, 4) similarity per band (:mod:`pipeline.core.motion`), frame i -> i + 1.
    rows0, rows1 : (K,) weighted mean row of each band's tracks in frames i and i + 1 (px),
        the rows whose exposure times the band's motion spans.
    support : (K,) effective track count of each band (0: not observed).
    width, height : the tracking image's size.
    """

    params: np.ndarray
    rows0: np.ndarray
    rows1: np.ndarray
    support: np.ndarray
    width: int
    height: int

    @property
    def n_bands(self) -> int:
        return len(self.params)


def band_centres(height: int, n_bands: int = BAND_COUNT) -> np.ndarray:
    """(K,) centre rows (px) of the bands (:func:`pipeline.core.geometry.band_centres`)."""
    return geometry.band_centres(height, n_bands)


def band_motions(p0: np.ndarray, p1: np.ndarray, width: int, height: int, *, weights: np.ndarray | None = None,
                 n_bands: int = BAND_COUNT, softness: float = BAND_SOFTNESS, min_support: float = MIN_SUPPORT,
                 fallback: np.ndarray | None = None) -> BandMotions:
    """Per-band similarities of one pair from its tracks (a soft mixture over the rows).

    Parameters
    ----------
    p0, p1 : (M, 2) matching positions in frames i and i + 1 (tracking px).
    width, height : the tracking image's size.
    weights : (M,) prior confidences of the tracks (uniform when None).
    n_bands : bands K.
    softness : Gaussian width of a band's weights over rows, in band heights.
    min_support : bands with a smaller effective track count are reported unobserved.
    fallback : (4,) motion given to unobserved bands (identity when None).

    Returns
    -------
    BandMotions with K bands.
    """
    p0 = np.asarray(p0, dtype=np.float64).reshape(-1, 2)
    p1 = np.asarray(p1, dtype=np.float64).reshape(-1, 2)
    prior = np.ones(len(p0)) if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
    centres = band_centres(height, n_bands)
    sigma = softness * height / n_bands
    params = np.tile(motion.IDENTITY if fallback is None else np.asarray(fallback, float), (n_bands, 1))
    rows0, rows1 = centres.copy(), centres.copy()
    support = np.zeros(n_bands)
    # effective count: (sum w)^2 / sum w^2 would reward spread; the plain sum in units of a
    # track at the band centre is what bounds the fit's noise
    w = prior[None, :] * np.exp(-0.5 * ((p0[None, :, 1] - centres[:, None]) / sigma) ** 2)   # (K, M)
    totals = w.sum(axis=1)
    fitted = totals >= min_support if len(p0) >= 3 else np.zeros(n_bands, dtype=bool)
    if fitted.any():
        wk = w[fitted]
        params[fitted], _ = weighted_similarities(p0, p1, wk + 1e-9, width, height)
        support[fitted] = totals[fitted]
        rows0[fitted] = wk @ p0[:, 1] / totals[fitted]
        rows1[fitted] = wk @ p1[:, 1] / totals[fitted]
    return BandMotions(params, rows0, rows1, support, int(width), int(height))


def wide_search(prev_gray: np.ndarray, curr_gray: np.ndarray, corners: np.ndarray | None) -> np.ndarray | None:
    """A pair's similarity with no prediction: pyramidal Lucas-Kanade from zero motion and a
    RANSAC similarity (None when too few corners track)."""
    if corners is None or len(corners) < MIN_TRACKS:
        return None
    h, w = prev_gray.shape
    moved, status, _ = cv2.calcOpticalFlowPyrLK(prev_gray, curr_gray, corners.astype(np.float32), None,
                                                winSize=(15, 15), maxLevel=3)
    ok = status.ravel() == 1
    if ok.sum() < MIN_TRACKS:
        return None
    m, inliers = cv2.estimateAffinePartial2D(corners.reshape(-1, 2)[ok], moved.reshape(-1, 2)[ok],
                                             method=cv2.RANSAC, ransacReprojThreshold=GATE_PX)
    if m is None or inliers is None or inliers.sum() < MIN_TRACKS:
        return None
    return motion.matrix_to_params(m, w, h)


def pair_band_motions(prev_gray: np.ndarray, curr_gray: np.ndarray, corners: np.ndarray | None,
                      global_params: np.ndarray, *, n_bands: int = BAND_COUNT,
                      decluttered: tuple | None = None) -> BandMotions | None:
    """:func:`track_corners` then :func:`band_motions` of one pair (unobserved bands: the global motion).

    Parameters
    ----------
    prev_gray, curr_gray, corners : the pair's tracking images and the first one's corners.
    global_params : (4,) the pair's global motion (the default estimator's).
    n_bands : bands K.
    decluttered : optional ``(prev_clear, curr_clear, clear_corners)``: the pair decluttered
        (:func:`pipeline.estimation.network_input.declutter`: rain and snow opened away) and
        its own corners. Both are then tracked and the frame's tracks kept unless the
        decluttered ones' similarity is :data:`AGREE_PX` closer to the global motion (the
        frame is the more precise; in falling snow its tracks follow the flakes). When
        fewer than :data:`LOST_FRACTION` of the decluttered corners land near the global
        motion's prediction, the global motion is not the scene's (under a long readout
        the default estimator can lose it to the flakes): the decluttered pair is searched
        without a prediction (:func:`wide_search`) and tracked from there if more of its
        corners agree.

    Returns
    -------
    BandMotions, or None when fewer than :data:`MIN_TRACKS` tracks held.
    """
    h, w = prev_gray.shape
    found = []
    candidates = [(prev_gray, curr_gray, corners)] + ([tuple(decluttered)] if decluttered is not None else [])
    for k, (a, b, c) in enumerate(candidates):
        p0, p1 = track_corners(a, b, c, global_params)
        if k and c is not None and len(p0) < LOST_FRACTION * len(c):
            start = wide_search(a, b, c)
            if start is not None:
                q0, q1 = track_corners(a, b, c, start)
                if len(q0) > len(p0):
                    found = []  # the frame's tracks followed the global motion, which is lost
                    p0, p1 = q0, q1
        if len(p0) < MIN_TRACKS:
            continue
        fit, _ = weighted_similarity(p0, p1, np.ones(len(p0)), w, h)
        found.append((corner_distance_px(fit, global_params, w, h) + (AGREE_PX if k else 0.0), p0, p1))
    if not found:
        return None
    _, p0, p1 = min(found, key=lambda f: f[0])
    return band_motions(p0, p1, w, h, n_bands=n_bands, fallback=global_params)


@dataclass(frozen=True)
class ShutterPath:
    """A camera path at sub-frame times and the readout it was fitted with.

    Attributes
    ----------
    times : (T,) sample times in frames (uniform grid, ``1 / samples_per_frame`` apart).
    values : (T, 4) additive coordinates ``(tx, ty, theta, log s)`` of the path there
        (:func:`pipeline.core.motion.to_additive`); a pair's motion is a difference of it.
    readout : the readout as a fraction of the frame interval (row y of frame i is exposed
        at ``i + readout * y / height``).
    height : rows of the frame the readout refers to (the path is resolution-independent;
        ``row_times`` takes rows of this height).
    """

    times: np.ndarray
    values: np.ndarray
    readout: float
    height: int

    def at(self, t) -> np.ndarray:
        """(n, 4) path at times ``t`` (frames; linear between samples, held beyond the ends)."""
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        return np.column_stack([np.interp(t, self.times, self.values[:, c]) for c in range(4)])

    def row_times(self, frame: int | np.ndarray, rows, height: int | None = None) -> np.ndarray:
        """Exposure times (frames) of ``rows`` (px) of ``frame``, rows of a frame ``height`` tall
        (default: the tracking image's :attr:`height`; the video's when it is larger)."""
        h = self.height if height is None else int(height)
        return np.asarray(frame, dtype=np.float64) + self.readout * np.asarray(rows, dtype=np.float64) / h

    def mid_exposure(self, frame) -> np.ndarray:
        """The frame's mid-exposure instant(s): when its middle row was read."""
        return np.asarray(frame, dtype=np.float64) + self.readout * 0.5

    def readout_seconds(self, fps: float) -> float:
        return self.readout / float(fps)


@dataclass(frozen=True)
class _Observed:
    """Every observed band of a clip, stacked once (:func:`_stack`): the readout changes only
    the times, so the readout search re-times these arrays rather than re-stacking the bands."""

    pair: np.ndarray      # (n,) pair index of each observed band (relative to the first pair)
    band: np.ndarray      # (n,) its band index
    rows0: np.ndarray     # (n,) its mean rows in frames i and i + 1 (px)
    rows1: np.ndarray
    height: np.ndarray    # (n,) its tracking image's height
    d: np.ndarray         # (n, 4) its additive motion
    support: np.ndarray   # (n,) its effective track count


def _stack(bands: Sequence[BandMotions | None]) -> _Observed:
    valid = [(i, b) for i, b in enumerate(bands) if b is not None]
    if not valid or len({b.n_bands for _, b in valid}) != 1:
        if valid:
            raise ValueError("every pair needs the same number of bands")
        empty = np.zeros(0)
        return _Observed(empty, empty.astype(int), empty, empty, empty, np.zeros((0, 4)), empty)
    support = np.stack([b.support for _, b in valid])                     # (P, K)
    pi, ki = np.nonzero(support > 0)
    height = np.array([b.height for _, b in valid], dtype=np.float64)[pi]
    rows0 = np.stack([b.rows0 for _, b in valid])[pi, ki]
    rows1 = np.stack([b.rows1 for _, b in valid])[pi, ki]
    d = motion.to_additive(np.stack([b.params for _, b in valid])[pi, ki])
    pair = np.array([i for i, _ in valid], dtype=np.float64)[pi]
    return _Observed(pair, ki, rows0, rows1, height, d, support[pi, ki])


def _observations(bands: Sequence[BandMotions | None], readout: float, first_pair: int = 0, keep=None,
                  observed: _Observed | None = None):
    """Flattened band observations: times t0, t1 (frames), additive motions d (n, 4), weights
    (pair by pair, bands in order; one vectorised pass over the clip). ``observed``: the
    bands already stacked (:func:`_stack`)."""
    o = _stack(bands) if observed is None else observed
    sel = slice(None) if keep is None else np.asarray(keep(o.band), dtype=bool)
    pair = first_pair + o.pair[sel]
    height = o.height[sel]
    return pair + readout * o.rows0[sel] / height, pair + 1 + readout * o.rows1[sel] / height, o.d[sel], o.support[sel]


def _interp_weights(t: np.ndarray, start: float, step: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Grid indices (n_obs, 2) and linear-interpolation weights (n_obs, 2) of times ``t``."""
    u = np.clip((t - start) / step, 0.0, n - 1 - 1e-9)
    j = np.floor(u).astype(int)
    f = u - j
    return np.column_stack([j, j + 1]), np.column_stack([1.0 - f, f])


def _banded_solve(band: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve ``A x = rhs`` for a symmetric positive definite banded ``A``.

    ``band[j, d] = A[j + d, j]`` (lower band, (n, b + 1)); ``rhs`` (n, m). LAPACK's banded
    Cholesky (:mod:`pipeline.core.banded`, whose storage is this band transposed): O(n b^2).
    """
    return cho_solve_banded(cholesky_banded(np.ascontiguousarray(band.T)), rhs)


def fit_path(bands: Sequence[BandMotions | None], readout: float, *, samples_per_frame: int = SAMPLES_PER_FRAME,
             smoothness: float = SMOOTHNESS, first_pair: int = 0, keep=None,
             observed: _Observed | None = None) -> ShutterPath:
    """The camera path whose lag-1 differences at the bands' exposure times best match them.

    Parameters
    ----------
    bands : one :class:`BandMotions` per pair (0, 1), (1, 2), ... (None: pair not observed).
    readout : readout as a fraction of the frame interval.
    samples_per_frame : path samples per frame interval.
    smoothness : weight of the squared second differences of the path (per sample),
        relative to the mean observation weight; resolves what lag-1 differences leave free.
    first_pair : index of the first pair of ``bands`` in the clip (a window of a stream):
        the path's times are the clip's frame indices.
    keep : optional ``band indices -> bool mask`` choosing the bands used (cross-validation).
    observed : ``bands`` already stacked (the readout search fits the same bands many times).

    Returns
    -------
    ShutterPath on the grid ``first_pair .. first_pair + N - 1 + readout`` (N = pairs + 1
    frames), zero at its first sample (a path is known up to a constant).
    """
    n_pairs = len(bands)
    height = next((b.height for b in bands if b is not None), 1)
    step = 1.0 / samples_per_frame
    n = int(np.ceil((n_pairs + max(readout, 0.0)) / step)) + 2
    times = first_pair + np.arange(n) * step
    t0, t1, d, w = _observations(bands, readout, first_pair, keep=keep, observed=observed)
    band = np.zeros((n, samples_per_frame + 4))
    rhs = np.zeros((n, 4))
    if len(w):
        w = w / w.mean()
        j1, f1 = _interp_weights(t1, float(first_pair), step, n)
        j0, f0 = _interp_weights(t0, float(first_pair), step, n)
        idx = np.hstack([j1, j0])                         # (n_obs, 4) grid samples of each difference
        coef = np.hstack([f1, -f0])
        if (idx.max(axis=1) - idx.min(axis=1)).max() >= band.shape[1]:
            band = np.zeros((n, int((idx.max(axis=1) - idx.min(axis=1)).max()) + 1))
        for a in range(4):
            np.add.at(rhs, idx[:, a], (w * coef[:, a])[:, None] * d)
            for c in range(4):
                lo = np.minimum(idx[:, a], idx[:, c])
                off = np.abs(idx[:, a] - idx[:, c])
                # each unordered off-diagonal pair is met twice (a, c) and (c, a): halve them
                np.add.at(band, (lo, off), np.where(off == 0, 1.0, 0.5) * w * coef[:, a] * coef[:, c])
    lam = float(smoothness)
    # second differences: D^T D has the stencil (1, -4, 6, -4, 1) inside, fewer terms at the ends
    diag = np.full(n, 6.0)
    diag[[0, -1]], diag[[1, -2]] = 1.0, 5.0
    off1 = np.full(n - 1, -4.0)
    off1[[0, -1]] = -2.0
    band[:, 0] += lam * diag
    band[:-1, 1] += lam * off1
    band[:-2, 2] += lam * 1.0
    # the path is defined up to a constant: pin its start softly at zero
    band[0, 0] += 1.0
    values = _banded_solve(band, rhs)
    return ShutterPath(times, values, float(readout), int(height))


def _held_out_error(bands: Sequence[BandMotions | None], readout: float, **options) -> float:
    """Weighted mean squared error (px^2 at the band centre) predicting odd bands from even ones and back."""
    total, weight = 0.0, 0.0
    options.setdefault("observed", _stack(bands))
    for parity in (0, 1):
        path = fit_path(bands, readout, keep=lambda k, p=parity: k % 2 == p, **options)
        t0, t1, d, w = _observations(bands, readout, options.get("first_pair", 0),
                                     keep=lambda k, p=parity: k % 2 != p, observed=options["observed"])
        if not len(w):
            continue
        err = _pixel_error(path.at(t1) - path.at(t0) - d, bands)
        total += float(np.sum(w * err))
        weight += float(np.sum(w))
    return total / weight if weight else float("inf")


def _pixel_error(diff: np.ndarray, bands: Sequence[BandMotions | None]) -> np.ndarray:
    """Squared size (px^2) of additive motion differences: translation plus roll and zoom at a
    quarter of the frame's short side from the centre (where a band's motion is measured)."""
    b = next(b for b in bands if b is not None)
    length = motion.reference_length(b.width, b.height)
    lever = 0.25 * length
    return (diff[:, 0] ** 2 + diff[:, 1] ** 2) * length ** 2 + (diff[:, 2] ** 2 + diff[:, 3] ** 2) * lever ** 2


#: Rows per frame at which :func:`predicted_wobble_px` samples the path.
WOBBLE_ROWS = 12


def predicted_wobble_px(path: ShutterPath, bands: Sequence[BandMotions | None]) -> float:
    """The within-frame wobble (RMS, tracking px) that rectifying every row to its frame's
    mid-exposure would undo: the path at each row's exposure time less its mean over the
    frame's rows, over the frames ``bands`` cover (translation, and roll and zoom at a
    quarter of the short side from the centre). 0 for a global shutter."""
    first = next((b for b in bands if b is not None), None)
    if first is None or path.readout <= 0.0:
        return 0.0
    rows = np.linspace(0.0, 1.0, WOBBLE_ROWS)
    times = np.arange(len(bands) + 1)[:, None] + path.readout * rows[None, :]
    values = path.at(times.ravel()).reshape(times.shape + (4,))
    values -= values.mean(axis=1, keepdims=True)
    return float(np.sqrt(np.mean(_pixel_error(values.reshape(-1, 4), [first]))))


@dataclass(frozen=True)
class ReadoutEstimate:
    """Outcome of :func:`estimate_readout`.

    Attributes
    ----------
    path : the camera path fitted with all bands at the chosen readout.
    readout : the chosen readout (fraction of the frame interval).
    candidates, errors : the readouts tried and their held-out errors (px^2).
    """

    path: ShutterPath
    readout: float
    candidates: np.ndarray
    errors: np.ndarray


def estimate_readout(bands: Sequence[BandMotions | None], *, grid: np.ndarray = READOUT_GRID,
                     parsimony: float = PARSIMONY, refine_steps: int = 4, **options) -> ReadoutEstimate:
    """The clip's readout by held-out prediction of its band motions, and the path there.

    Parameters
    ----------
    bands : one :class:`BandMotions` per pair (None: not observed).
    grid : readouts tried first (fractions of the frame interval), ascending, 0 included.
    parsimony : 0 wins when its error is within this fraction of the grid's best; otherwise
        the best, refined by a parabola through it and its neighbours (and 0 still wins if
        it is within this fraction of the refined best).
    refine_steps : candidates added on each side of the best grid point (a finer grid).
    **options : :func:`fit_path`'s options (``samples_per_frame``, ``smoothness``, ``first_pair``).

    Returns
    -------
    ReadoutEstimate.
    """
    grid = np.asarray(grid, dtype=np.float64)
    options.setdefault("observed", _stack(bands))
    errors = {float(r): _held_out_error(bands, float(r), **options) for r in grid}
    best = min(errors, key=errors.get)
    if 0.0 in errors and errors[0.0] <= errors[best] * (1.0 + parsimony):
        # no readout of the grid explains the bands clearly better than a global shutter: it
        # is one, and refining a readout that will not be used costs as much again
        tried = np.array(sorted(errors))
        return ReadoutEstimate(fit_path(bands, 0.0, **options), 0.0, tried, np.array([errors[r] for r in tried]))
    spacing = float(np.min(np.diff(grid))) if len(grid) > 1 else 0.1
    for r in best + spacing * np.arange(-refine_steps, refine_steps + 1) / (refine_steps + 1):
        if r >= 0 and float(r) not in errors:
            errors[float(r)] = _held_out_error(bands, float(r), **options)
    tried = np.array(sorted(errors))
    errs = np.array([errors[r] for r in tried])
    k = int(np.argmin(errs))
    readout = float(tried[k])
    if 0 < k < len(tried) - 1:  # the vertex of the parabola through the best and its neighbours
        x, y = tried[k - 1:k + 2], errs[k - 1:k + 2]
        a, b, _ = np.polyfit(x, y, 2)
        if a > 0:
            readout = float(np.clip(-b / (2 * a), x[0], x[2]))
    if errs[0] <= errs[k] * (1.0 + parsimony) and tried[0] == 0.0:
        readout = 0.0  # noise must not buy a readout the global-shutter model explains as well
    return ReadoutEstimate(fit_path(bands, readout, **options), readout, tried, errs)


def mid_exposure_track(path: ShutterPath, track: MotionTrack, bands: Sequence[BandMotions | None]) -> MotionTrack:
    """The pair motions between the frames' mid-exposure instants, for the planner.

    A global similarity fitted to a rolling-shutter pair is biased (the skew of a sideways
    shake is half a rotation; the default estimator's refinement also drops the rows a long
    readout moves apart, and can lose the scene), so the plan should follow the path's
    ``c(i + 1 + r/2) - c(i + r/2)`` instead. Pairs without band motions keep the track's
    motion. With a global shutter (readout 0) the bands say nothing the global estimator did
    not, and the track is returned as is. (Measured: falling back to the track where the two
    disagree by more than 3 px at the corners left 1.1 px of shake instead of 0.38 px on the
    30 ms yardstick clip of a real still: there the track was the one that strayed.)

    Parameters
    ----------
    path : the clip's :class:`ShutterPath`.
    track : the global pair motions (:class:`pipeline.estimation.protocol.MotionTrack`).
    bands : one :class:`BandMotions` (or None) per pair of ``track``.
    """
    n = len(track.params)
    if path.readout <= 0.0:
        return track
    mids = path.at(path.mid_exposure(np.arange(n + 1)))
    params = motion.from_additive(mids[1:] - mids[:-1])
    observed = np.array([b is not None and b.support.sum() > 0 for b in bands], dtype=bool)
    params = np.where(observed[:, None], params, track.params)
    return MotionTrack(params=params, ok=track.ok.copy(), n_inliers=track.n_inliers.copy(), width=track.width,
                       height=track.height)


class RollingShutterState:
    """The rolling-shutter side of a streaming pass: band motions as the pairs arrive, the
    readout once enough are known, and the path over any window.

    Parameters
    ----------
    warmup : pairs after which the readout is estimated (once; it is the camera's and does
        not change within a clip). Before that :attr:`readout` is None.
    n_bands : bands per pair.
    readout : a known readout (fraction of the frame interval): no estimate is made.
    """

    def __init__(self, *, warmup: int = 60, n_bands: int = BAND_COUNT, readout: float | None = None):
        self.warmup, self.n_bands = int(warmup), int(n_bands)
        self.bands: list[BandMotions | None] = []
        self.estimate: ReadoutEstimate | None = None
        self._readout = readout

    @property
    def readout(self) -> float | None:
        """The clip's readout, once known (a fraction of the frame interval)."""
        if self._readout is None and len(self.bands) >= self.warmup:
            self.estimate = estimate_readout(self.bands)
            self._readout = self.estimate.readout
        return self._readout

    def add_tracks(self, p0: np.ndarray, p1: np.ndarray, width: int, height: int, global_params: np.ndarray, *,
                   ok: bool = True) -> None:
        """Band motions of the next pair from tracks already made (:func:`tracked_band_motions`)."""
        self.bands.append(tracked_band_motions(p0, p1, width, height, global_params, n_bands=self.n_bands)
                          if ok else None)

    def path(self, start: int = 0, stop: int | None = None) -> ShutterPath | None:
        """The path over pairs ``start .. stop`` (frames ``start .. stop``) at the clip's
        readout (None while it is unknown; with a readout of 0 the path is still fitted)."""
        readout = self.readout
        if readout is None:
            return None
        stop = len(self.bands) if stop is None else stop
        return fit_path(self.bands[start:stop], readout, first_pair=start)
