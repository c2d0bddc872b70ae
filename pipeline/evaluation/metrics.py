"""Video-stabilization metrics: cropping ratio, distortion, stability, residual shake.

The field's definitions (docs/metrics.md), computed from SIFT homographies:

- ``M_i``: homography input_i -> output_i (original frame to stabilized frame).
- ``H_i``: homography output_i -> output_{i+1} (consecutive stabilized frames).

The homographies come from :mod:`pipeline.evaluation.homographies` (SIFT on derained,
contrast-stretched frames at a longer side of 480, robust fits; its conventions: input
pixels, a failed fit is a NaN matrix, skipped and counted, never replaced).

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

import dataclasses
from collections.abc import Iterable, Iterator, Mapping
from typing import Any

import numpy as np

from pipeline.core.geometry import high_pass
from pipeline.evaluation.homographies import DEFAULT_MAX_SIDE, DEFAULT_N_FEATURES, fit_many_homographies

ZERO_ENERGY_ATOL = 1e-9
N_LOW_BINS = 5
SHAKE_WINDOW = 15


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


def score_many(
    original_frames: Iterable[np.ndarray], stabilized: Mapping[str, Iterable[np.ndarray]], *,
    max_side: int = DEFAULT_MAX_SIDE, progress: Any = None, n_features: int = DEFAULT_N_FEATURES,
    min_valid_fraction: float = 0.8, workers: int | None = None,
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
    progress: Any = None, n_features: int = DEFAULT_N_FEATURES, min_valid_fraction: float = 0.8,
    workers: int | None = None,
) -> VideoScores:
    """Score a stabilized video against its original (same frame count N), streaming.

    Parameters
    ----------
    original_frames, stabilized_frames : iterables of (H, W, 3) uint8 BGR frames
        The stabilized frames may have another size (see module notes).
    max_side, n_features : feature extraction settings
        (:func:`pipeline.evaluation.homographies.extract_features`).
    progress : tqdm-like object or callable, updated once per frame.
    min_valid_fraction : float
        Fraction of each kind of fit that must succeed for a valid video.
    workers : int or None
        Feature-extraction threads (None: one per core, up to 8,
        :func:`pipeline.evaluation.homographies.default_workers`); the scores do not depend on it.
    """
    return score_many(original_frames, {"stabilized": stabilized_frames}, max_side=max_side, progress=progress,
                      n_features=n_features, min_valid_fraction=min_valid_fraction, workers=workers)["stabilized"]
