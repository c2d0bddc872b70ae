"""Planning a whole clip: pair motions -> camera path -> planned path -> corrections.

:func:`plan_stabilization` turns a :class:`~pipeline.estimation.protocol.MotionTrack` (and the
shot cuts found from appearance as the frames are read, :mod:`pipeline.stabilizer.cuts`) into a
:class:`StabilizationPlan`: the raw camera path, the smoother's target path and the path
planned inside the crop window (:mod:`pipeline.stabilizer.planner`; each shot alone), the
crop ratio (``auto``: the knee of the shake-vs-crop curve) and the per-frame input -> output
pixel maps. The plan describes
itself: it records the smoother, its options and its intermediate signals (the paper's
envelopes), so recordings and reports read them instead of recomputing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pipeline.core import catalogue, motion
from pipeline.core.errors import SynthstabError
from pipeline.estimation.protocol import MotionTrack, bridge_failures
from pipeline.stabilizer import planner, warp
from pipeline.stabilizer.cuts import find_cuts
from pipeline.stabilizer.options import DEFAULT_MIN_CROP, MIN_CROP_RATIO
from pipeline.stabilizer.smoothing import SMOOTHERS, smooth_path_details

DEFAULT_SMOOTHING = catalogue.DEFAULT_SMOOTHER
#: Whether the target path smooths the log scale too: ``"auto"`` (default), ``True`` or
#: ``False``. Hand shake is mostly rotation and translation; the zoom jitter a hand adds
#: (the camera bobbing along its axis) is a small share of it. A pair's scale on real footage
#: can instead be the parallax of the depth mix the tracks sit on (a forward walk or drive:
#: near road and far hills expand at different rates), and "correcting" that adds jitter.
#: ``"auto"`` stabilizes the zoom unless its jitter at the frame corners exceeds
#: :data:`ZOOM_SHARE` of the translation and roll jitter there (:func:`zoom_is_shake`).
#: Measured on the real clips (first 150 frames; residual shake px, zoom corrected ->
#: kept): a street walk 0.65 -> 0.96 and a hazy plaza 0.38 -> 0.48 (zoom share 0.06 and
#: 0.09: corrected); a misty forward walk 2.05 -> 1.57 (input 1.54) and a night dashcam
#: 5.94 -> 5.36 (share 1.3 each: kept).
STABILIZE_ZOOM = "auto"
#: See :data:`STABILIZE_ZOOM`. On the 15 real clips the share is 0.01-0.19 for hand-held
#: walks and pans (and the hail clip) and 0.47-11.5 for forward walks and drives, night
#: clips and the fast camera past a car park; 0.3 sits in the gap.
ZOOM_SHARE = 0.3

__all__ = ["DEFAULT_MIN_CROP", "DEFAULT_SMOOTHING", "MIN_CROP_RATIO", "STABILIZE_ZOOM", "ZOOM_SHARE",
           "StabilizationPlan", "check_crop_ratio", "check_zoom_option", "find_cuts", "parse_crop",
           "plan_stabilization", "shots", "smooth_segments_details", "zoom_is_shake"]


def shots(cuts: np.ndarray, n_frames: int) -> list[tuple[int, int]]:
    """``(start, stop)`` frame ranges of the shots: a cut after pair i starts a shot at i + 1."""
    bounds = [0, *(np.flatnonzero(np.asarray(cuts, dtype=bool)) + 1), n_frames]
    return [(a, b) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]


def smooth_segments_details(path: np.ndarray, cuts: np.ndarray, *, method: str, **options) -> dict[str, np.ndarray]:
    """:func:`pipeline.stabilizer.smoothing.smooth_path_details` shot by shot.

    Returns
    -------
    dict of ``(N, 4)`` arrays: ``"smooth"`` and the smoother's intermediate signals
    (``upper``, ``lower``, ``average`` for the paper's envelopes), cut into the same shots.
    """
    path = np.asarray(path, dtype=np.float64)
    out: dict[str, np.ndarray] = {}
    for start, stop in shots(cuts, len(path)):
        for key, value in smooth_path_details(path[start:stop], method=method, **options).items():
            out.setdefault(key, np.empty_like(path))[start:stop] = value
    return out or {"smooth": path.copy()}


@dataclass
class StabilizationPlan:
    """Everything decided for the whole clip.

    Attributes
    ----------
    raw_path : (N, 4) additive camera path (``tx, ty, theta, log s``), held across cuts.
    smooth_path : (N, 4) the path the output follows: the smoother's path where the crop
        window allows it, the closest smooth path inside the window elsewhere
        (:mod:`pipeline.stabilizer.planner`).
    delta : (N, 4) applied additive corrections (``smooth_path - raw_path``).
    alpha : (N,) factors of the final safety net (1: the planned correction was applied
        as planned; below 1 only where the linearised window let a frame slip by a fraction
        of a pixel).
    cuts : (N-1,) pairs where the shot changes (appearance); each shot is planned alone.
    crop : float, crop ratio used.
    matrices : (N, 2, 3) input -> output pixel maps (correction and crop composed).
    smoothing, smoothing_options : the smoother that made the target path and its options.
    layers : the smoother's ``(N, 4)`` signals: ``target`` (its path) and, for the paper's
        envelopes, ``upper``, ``lower``, ``average``. Grundmann's ``l1`` has no target.
    crop_curve : ``(crop, predicted residual shake px)`` rows of the ``--crop auto`` scan
        (empty for a fixed crop).
    similarity : (N-1,) appearance similarity of consecutive frames the cuts came from
        (empty when the caller gave none).
    repaired_frames : frames whose inequalities the exact window check had to tighten.
    zoom_stabilized : whether the target smoothed the log scale (:data:`STABILIZE_ZOOM`).
    crops : (N,) crop ratio per frame when it changed during the clip (the rolling planner's
        adapting crop; ``crop`` is then the tightest), else None (one ratio for every frame).
    """

    raw_path: np.ndarray
    smooth_path: np.ndarray
    delta: np.ndarray
    alpha: np.ndarray
    crop: float
    matrices: np.ndarray
    cuts: np.ndarray  # (N-1,) bool, pairs treated as shot cuts
    smoothing: str = DEFAULT_SMOOTHING
    smoothing_options: dict = field(default_factory=dict)
    layers: dict[str, np.ndarray] = field(default_factory=dict)
    crop_curve: list[tuple[float, float]] = field(default_factory=list)
    similarity: np.ndarray = field(default_factory=lambda: np.zeros(0))
    repaired_frames: int = 0
    zoom_stabilized: bool = True
    crops: np.ndarray | None = None


def check_crop_ratio(value: float, name: str = "min_crop") -> float:
    """``value`` as a float if it is a crop ratio in [:data:`MIN_CROP_RATIO`, 1], else one
    :class:`SynthstabError` line naming ``name`` (NaN, infinities and non-numbers included)."""
    try:
        ratio = float(value)
    except (TypeError, ValueError, OverflowError):
        ratio = math.nan
    if not (math.isfinite(ratio) and MIN_CROP_RATIO <= ratio <= 1.0):
        raise SynthstabError(f"{name} must be a ratio in [{MIN_CROP_RATIO}, 1], got {value!r}")
    return ratio


def parse_crop(value: str | float, name: str = "crop") -> str | float:
    """``"auto"`` or a ratio in [:data:`MIN_CROP_RATIO`, 1] (:func:`check_crop_ratio`); the
    CLI enforces the same bound through this function, so library calls get it too."""
    if isinstance(value, str) and value.strip().lower() == "auto":
        return "auto"
    try:
        return check_crop_ratio(value, name)
    except SynthstabError:
        raise SynthstabError(f"{name} must be 'auto' or a ratio in [{MIN_CROP_RATIO}, 1], got {value!r}") from None


def check_zoom_option(value) -> bool | str:
    """``"auto"``, True or False (also ``"on"`` / ``"off"``); anything else is a one-line error."""
    if isinstance(value, str):
        key = value.strip().lower()
        if key in ("auto", "on", "off"):
            return "auto" if key == "auto" else key == "on"
    elif isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise SynthstabError(f"stabilize_zoom must be 'auto', 'on' or 'off', got {value!r}")


def zoom_is_shake(raw: np.ndarray, width: int, height: int) -> bool:
    """Whether the zoom jitter of ``raw`` looks like hand shake (:data:`STABILIZE_ZOOM`).

    The high-frequency residual of the path (:func:`pipeline.stabilizer.planner.high_frequency_residual`)
    in pixels at the frame corners: the zoom's RMS is at most :data:`ZOOM_SHARE` of the
    translation and roll's. A path with no jitter at all counts as shake (nothing to lose).
    """
    path = np.asarray(raw, dtype=np.float64).reshape(-1, 4)
    if len(path) < 3:
        return True
    jitter = planner.high_frequency_residual(path) * planner.column_scale(width, height)
    zoom_px = float(np.sqrt(np.mean(jitter[:, 3] ** 2)))
    motion_px = float(np.sqrt(np.mean(np.sum(jitter[:, :3] ** 2, axis=1))))
    return zoom_px <= ZOOM_SHARE * motion_px


def _shot_params(track: MotionTrack, cuts: np.ndarray) -> np.ndarray:
    """Pair motions with failed pairs bridged within their own shot only (never across a
    cut) and the cut pairs themselves the identity (the path is held across a cut)."""
    params = np.asarray(track.params, dtype=np.float64).reshape(-1, 4).copy()
    ok = np.asarray(track.ok, dtype=bool).reshape(-1)
    if len(ok) != len(params):
        ok = np.ones(len(params), dtype=bool)
    if cuts.any() and not ok.all():
        # pair j links frames j, j+1; the pairs of a shot of frames [a, b) are [a, b - 1)
        for start, stop in shots(cuts, len(params) + 1):
            sl = slice(start, max(start, stop - 1))
            params[sl] = bridge_failures(params[sl], ok[sl])
    params[cuts] = motion.IDENTITY
    return params


#: Frames of the Savitzky-Golay (order 2) trend the log-scale column is smoothed about.
SCALE_TREND_WINDOW = 31


def scale_trend(log_scale: np.ndarray, window: int = SCALE_TREND_WINDOW) -> np.ndarray:
    """The slow part of a shot's log-scale path: Savitzky-Golay of order 2 over ``window`` frames
    (a line for shots too short for it)."""
    from pipeline.stabilizer.smoothing import savgol

    x = np.asarray(log_scale, dtype=np.float64).reshape(-1, 1)
    n = len(x)
    w = min(window, n if n % 2 else n - 1)
    if w <= 2:
        return x[:, 0].copy()
    return savgol(x, w, min(2, w - 1))[:, 0]


def _target_layers(raw: np.ndarray, cuts: np.ndarray, smoothing: str, options: dict) -> dict[str, np.ndarray]:
    """The smoother's target path and signals, shot by shot, the log-scale column about its trend.

    A forward walk or a zoom makes the log-scale path a ramp with hardly an extremum, whose
    envelopes (or any wide smoother) are a straight chord from the shot's first frame to its
    last: following it would zoom the output further and further from the camera (drift).
    The zoom the output should lose is only its jitter, so that column is smoothed as
    ``trend + smoother(log s - trend)`` (:func:`scale_trend`); the others as they are.
    """
    trend = np.zeros(len(raw))
    for start, stop in shots(cuts, len(raw)):
        trend[start:stop] = scale_trend(raw[start:stop, 3])
    detrended = raw.copy()
    detrended[:, 3] -= trend
    layers = smooth_segments_details(detrended, cuts, method=smoothing, **options)
    for value in layers.values():
        value[:, 3] += trend
    return layers


def plan_stabilization(track: MotionTrack, *, smoothing: str = DEFAULT_SMOOTHING, crop: str | float = "auto",
                       min_crop: float = DEFAULT_MIN_CROP, smoothing_options: dict | None = None,
                       cuts: np.ndarray | None = None, similarity: np.ndarray | None = None,
                       stabilize_zoom: bool | str = STABILIZE_ZOOM) -> StabilizationPlan:
    """Plan the output camera path of ``track`` inside the crop window, shot by shot.

    The smoother (``smoothing``, with ``smoothing_options``) makes the target path of each
    shot; :func:`pipeline.stabilizer.planner.plan_path` follows it as closely as the crop
    window allows (Grundmann's L1 path with the same constraints for ``"l1"``), so no frame
    shows a border by construction. ``crop="auto"`` chooses the ratio at the knee of the
    clip's residual-shake curve, not below ``min_crop``
    (:func:`pipeline.stabilizer.planner.choose_crop`).

    Parameters
    ----------
    cuts : (N-1,) bool, shot cuts (e.g. :func:`find_cuts` of ``similarity``); None: from
        ``similarity`` when given, else none (a motion track alone cannot tell a cut from shake).
    similarity : (N-1,) appearance similarity of consecutive frames
        (:class:`pipeline.stabilizer.cuts.AppearanceMeter`), recorded in the plan.
    stabilize_zoom : smooth the log-scale path too: ``"auto"`` (:func:`zoom_is_shake`,
        the default :data:`STABILIZE_ZOOM`), True or False (the output keeps the camera's
        zoom; only translation and roll are stabilized). The L1 planner always optimises
        all four.
    """
    if smoothing not in SMOOTHERS:
        raise SynthstabError(f"unknown smoothing {smoothing!r}; choose one of {', '.join(SMOOTHERS)}")
    crop = parse_crop(crop)  # library callers get the CLI's bounds (a 1e-300 crop is a grey video)
    min_crop = check_crop_ratio(min_crop, "min_crop")
    w, h = track.width, track.height
    n_pairs = len(track.params)
    sim = np.zeros(0) if similarity is None else np.asarray(similarity, dtype=np.float64).reshape(-1)
    if cuts is None:
        cuts = find_cuts(sim) if len(sim) == n_pairs else np.zeros(n_pairs, dtype=bool)
    cuts = np.asarray(cuts, dtype=bool).reshape(-1)
    if len(cuts) != n_pairs:
        raise ValueError(f"need {n_pairs} cut flags (one per pair), got {len(cuts)}")
    raw = motion.camera_path(_shot_params(track, cuts))
    zoom = check_zoom_option(stabilize_zoom)
    options = dict(smoothing_options or {})
    if smoothing == "l1":
        # Grundmann's path needs no target; its weights come from the options (the box bound
        # of the unconstrained smoother is replaced by the crop window itself).
        l1_weights = options.get("weights", (10.0, 1.0, 100.0))
        weights, layers, target = (planner.L1_WEIGHTS[0], *l1_weights), {}, None
        zoom = True  # its LP optimises all four columns
    else:
        if zoom == "auto":
            zoom = zoom_is_shake(raw, w, h)
        layers = _target_layers(raw, cuts, smoothing, options)
        target = layers.pop("smooth")
        if not zoom:
            target[:, 3] = raw[:, 3]  # see STABILIZE_ZOOM
        layers = {"target": target, **layers}
        weights = None
    segments = shots(cuts, len(raw))
    curve: list[tuple[float, float]] = []
    if crop == "auto":
        ratio, curve = planner.choose_crop(raw, target, segments, w, h, min_crop=min_crop)
    else:
        ratio = float(crop)
    path = np.empty_like(raw)
    alpha = np.ones(len(raw))
    repaired = 0
    for start, stop in segments:
        sol = planner.plan_path(raw[start:stop], None if target is None else target[start:stop], ratio, w, h,
                                weights=weights)
        path[start:stop], alpha[start:stop] = sol.path, sol.alpha
        repaired += sol.repaired
    delta = path - raw
    corrections = motion.additive_to_matrix(delta, w, h)
    return StabilizationPlan(raw_path=raw, smooth_path=path, delta=delta, alpha=alpha, crop=ratio,
                             matrices=warp.output_matrices(corrections, ratio, w, h), cuts=cuts,
                             smoothing=smoothing, smoothing_options=options, layers=layers, crop_curve=curve,
                             similarity=sim, repaired_frames=repaired, zoom_stabilized=bool(zoom))
