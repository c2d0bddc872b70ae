"""Camera-trajectory smoothers.

A *path* is an array of shape ``(N, D)`` (row ``i`` = frame ``i``), typically the additive
trajectory ``(tx, ty, theta, log s)`` of :func:`pipeline.core.motion.camera_path`. A 1-D path of
shape ``(N,)`` is treated as ``(N, 1)`` and returned with shape ``(N,)``. Every smoother
returns a float64 array of the input's shape and smooths each column independently; the
stabilizer then uses ``smooth - raw`` as the per-frame correction (the paper's
``-delta_T``).

- :func:`envelope_savgol` -- the paper's method ("Trajectory Smoothing"): average of the
  upper and lower signal envelopes, then a Savitzky-Golay filter (window 51, order 1).
- :func:`gaussian` -- a Gaussian low-pass baseline.
- ``l1`` -- the L1-optimal camera path of Grundmann, Kwatra and Essa (CVPR 2011), the
  paper's ablation, has no function here: it is not a target the output follows but a
  linear programme solved inside the crop window itself
  (:func:`pipeline.stabilizer.planner.plan_path` without a target).

Pure numpy/scipy; no pipeline dependencies.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from pipeline.core import catalogue

#: The paper's Savitzky-Golay window (frames) of the envelope smoother.
SAVGOL_WINDOW = 51


def _as_columns(path) -> tuple[np.ndarray, bool]:
    """``(N, D)`` float64 copy of ``path`` and whether the input was 1-D."""
    arr = np.array(path, dtype=np.float64)
    if arr.ndim not in (1, 2):
        raise ValueError(f"a path must have shape (N,) or (N, D), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("a path must be finite (no NaN or inf)")
    return (arr[:, None], True) if arr.ndim == 1 else (arr, False)


def _restore(cols: np.ndarray, was_1d: bool) -> np.ndarray:
    return cols[:, 0] if was_1d else cols


# --- the paper's method -------------------------------------------------------------------


def _extrema(signal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the interior local maxima and minima of a 1-D signal.

    Runs of equal values are collapsed first, so that the first difference has no zeros
    and an extremum is exactly a sign change of it; a plateau extremum is reported once,
    at the middle of its run (``start + (length - 1) // 2``).
    """
    starts = np.flatnonzero(np.r_[True, np.diff(signal) != 0])
    lengths = np.diff(np.r_[starts, len(signal)])
    values = signal[starts]
    mids = starts + (lengths - 1) // 2
    slope = np.sign(np.diff(values))  # no zeros: adjacent runs differ
    turn = np.flatnonzero(slope[:-1] != slope[1:]) + 1  # interior runs where the sign flips
    is_max = slope[turn - 1] > 0
    return mids[turn[is_max]], mids[turn[~is_max]]


def _interpolate(anchors: np.ndarray, signal: np.ndarray) -> np.ndarray:
    at = np.arange(len(signal), dtype=np.float64)
    x, y = np.asarray(anchors, dtype=np.float64), signal[anchors]
    if len(anchors) >= 3:
        out = quadratic_spline(x, y, at)
        out[anchors] = y  # through its anchors exactly, not to the last bit of the solve
        return out
    return np.interp(at, x, y)


def quadratic_spline(x: np.ndarray, y: np.ndarray, at: np.ndarray) -> np.ndarray:
    """The interpolating quadratic B-spline through ``(x, y)``, evaluated at ``at``.

    The spline of ``scipy.interpolate.interp1d(x, y, kind="quadratic")`` (scipy's
    ``make_interp_spline(x, y, k=2)``: knots at the data's midpoints but the first and the
    last, tripled at the ends), written in numpy because importing ``scipy.interpolate``
    costs ~0.45 s of every run; ``tests/stabilizer/test_smoothing.py`` checks it against scipy.

    Parameters
    ----------
    x : (m,) strictly increasing, m >= 3; y : (m,); at : (p,) points within ``[x[0], x[-1]]``.
    """
    x, y, at = (np.asarray(v, dtype=np.float64) for v in (x, y, at))
    m = len(x)
    mid = (x[1:] + x[:-1]) / 2.0
    knots = np.r_[[x[0]] * 3, mid[1:-1], [x[-1]] * 3]           # m + 3 knots, m coefficients
    collocation = np.zeros((m, m))
    span, basis = _quadratic_basis(knots, x, m)
    for j in range(3):
        collocation[np.arange(m), span - 2 + j] = basis[:, j]
    coeffs = np.linalg.solve(collocation, y)
    span, basis = _quadratic_basis(knots, at, m)
    return np.sum(basis * coeffs[span[:, None] - 2 + np.arange(3)], axis=1)


def _quadratic_basis(knots: np.ndarray, at: np.ndarray, n_coeffs: int) -> tuple[np.ndarray, np.ndarray]:
    """For each point, its knot span ``i`` (t[i] <= u < t[i+1], the last span closed) and the
    three non-zero degree-2 B-splines there, ``B_{i-2}, B_{i-1}, B_i`` (Cox-de Boor)."""
    span = np.clip(np.searchsorted(knots, at, side="right") - 1, 2, n_coeffs - 1)
    t = knots
    left1, right1 = at - t[span], t[span + 1] - at
    left2, right2 = at - t[span - 1], t[span + 2] - at
    # degree 1: N_{i-1,1}, N_{i,1}
    d = right1 + left1
    n_a = np.divide(right1, d, out=np.zeros_like(d), where=d > 0)
    n_b = np.divide(left1, d, out=np.zeros_like(d), where=d > 0)
    # degree 2: N_{i-2,2}, N_{i-1,2}, N_{i,2}
    d_a = right1 + left2  # t[i+1] - t[i-1]
    d_b = right2 + left1  # t[i+2] - t[i]
    term_a = np.divide(n_a, d_a, out=np.zeros_like(d_a), where=d_a > 0)
    term_b = np.divide(n_b, d_b, out=np.zeros_like(d_b), where=d_b > 0)
    return span, np.column_stack([right1 * term_a, left2 * term_a + right2 * term_b, left1 * term_b])


def signal_envelopes(signal_1d) -> tuple[np.ndarray, np.ndarray]:
    """Upper and lower envelopes of a 1-D signal (the paper's "Signal Envelop Calculation").

    Extrema are the sign changes of the first difference (a plateau counts once, at the
    middle of its run). The upper envelope is the quadratic interpolation through the
    maxima, the lower through the minima; both end points anchor both envelopes. With fewer
    than 3 anchors the interpolation is linear; for ``N < 3`` both envelopes are the signal.

    Parameters
    ----------
    signal_1d : (N,) array_like
        Finite samples.

    Returns
    -------
    upper, lower : (N,) float64 arrays
    """
    signal = np.array(signal_1d, dtype=np.float64)
    if signal.ndim != 1:
        raise ValueError(f"signal_envelopes takes a 1-D signal, got shape {signal.shape}")
    n = len(signal)
    if n < 3:
        return signal.copy(), signal.copy()
    maxima, minima = _extrema(signal)
    ends = np.array([0, n - 1])
    upper = _interpolate(np.sort(np.r_[ends, maxima]), signal)
    lower = _interpolate(np.sort(np.r_[ends, minima]), signal)
    return upper, lower


def savgol(signal: np.ndarray, window: int, polyorder: int) -> np.ndarray:
    """Savitzky-Golay filter along axis 0, the ends fitted as scipy's ``mode="interp"``.

    Interior samples: the value at the centre of a least-squares polynomial of degree
    ``polyorder`` fitted to the ``window`` samples around it (one FIR kernel). The first and
    last ``window // 2`` samples: evaluated on the polynomial fitted to the first / last
    window. Written here because importing ``scipy.signal`` costs ~0.5 s per CLI run;
    ``tests/test_smoothing.py`` checks it against ``scipy.signal.savgol_filter``.

    Parameters
    ----------
    signal : (N, D) array with N >= window.
    window : odd int > polyorder.
    polyorder : int >= 0.
    """
    x = np.asarray(signal, dtype=np.float64)
    n, half = len(x), window // 2
    offsets = np.arange(-half, half + 1, dtype=np.float64)
    vander = offsets[:, None] ** np.arange(polyorder + 1)          # (window, p+1)
    kernel = np.linalg.pinv(vander)[0]                             # value at offset 0
    out = np.empty_like(x)
    for d in range(x.shape[1]):
        out[half:n - half, d] = np.correlate(x[:, d], kernel, mode="valid")
    edge = np.linalg.pinv(vander)                                  # (p+1, window) fit coefficients
    powers = np.arange(polyorder + 1)
    out[:half] = (offsets[:half, None] ** powers) @ (edge @ x[:window])             # first window's fit
    out[n - half:] = (offsets[half + 1:, None] ** powers) @ (edge @ x[n - window:])  # last window's fit
    return out


def envelope_savgol_details(path, *, window: int = SAVGOL_WINDOW, polyorder: int = 1) -> dict[str, np.ndarray]:
    """The paper's smoother with its intermediate signals, for plots and recordings.

    Per column: envelopes (:func:`signal_envelopes`), average envelope
    ``(upper + lower) / 2``, then ``savgol_filter(average, window, polyorder)`` (scipy's
    default ``mode="interp"``: the last window's polynomial fit covers the ends). A clip
    shorter than ``window`` uses the largest odd window ``<= N``; if no odd window larger
    than ``polyorder`` fits (or ``N < 3``), "smooth" is the average envelope unchanged
    (which, for ``N < 3``, is the input).

    Parameters
    ----------
    path : (N,) or (N, D) array_like
    window : int, odd, > polyorder
    polyorder : int, >= 0

    Returns
    -------
    dict with keys "upper", "lower", "average", "smooth": float64 arrays of ``path``'s shape.
    """
    cols, was_1d = _as_columns(path)
    if window < 1 or window % 2 == 0 or polyorder < 0 or window <= polyorder:
        raise ValueError(f"need an odd window > polyorder >= 0, got window={window}, polyorder={polyorder}")
    n = len(cols)
    upper, lower = np.empty_like(cols), np.empty_like(cols)
    for j in range(cols.shape[1]):
        upper[:, j], lower[:, j] = signal_envelopes(cols[:, j])
    average = (upper + lower) / 2.0
    w = min(window, n if n % 2 else n - 1)
    if n < 3 or w <= polyorder:
        smooth = average.copy()
    else:
        smooth = savgol(average, w, polyorder)
    out = {"upper": upper, "lower": lower, "average": average, "smooth": smooth}
    return {k: _restore(v, was_1d) for k, v in out.items()}


def envelope_savgol(path, *, window: int = SAVGOL_WINDOW, polyorder: int = 1) -> np.ndarray:
    """Smooth trajectory ``T~`` of the paper: Savitzky-Golay of the average envelope.

    See :func:`envelope_savgol_details` for parameters and short clips.

    Returns
    -------
    (N,) or (N, D) float64 array, ``path``'s shape.
    """
    return envelope_savgol_details(path, window=window, polyorder=polyorder)["smooth"]


# --- Gaussian baseline --------------------------------------------------------------------


def gaussian(path, *, sigma: float = 15.0) -> np.ndarray:
    """Gaussian low-pass of each column, ``gaussian_filter1d(mode="nearest")``.

    ``"nearest"`` extends the path with its end value (the camera holds still beyond the
    clip); for a pan it biases the ends about half as much as ``"reflect"``, whose mirrored
    samples lie on the wrong side of the end point. For short clips sigma is capped at
    ``(N - 1) / 4``, so ``N = 1`` returns the input.

    Parameters
    ----------
    path : (N,) or (N, D) array_like
    sigma : float, >= 0, in frames

    Returns
    -------
    float64 array of ``path``'s shape.
    """
    cols, was_1d = _as_columns(path)
    if sigma < 0:
        raise ValueError(f"sigma must be >= 0, got {sigma}")
    sigma = min(float(sigma), (len(cols) - 1) / 4.0)
    if sigma <= 0:
        return _restore(cols, was_1d)
    from scipy.ndimage import gaussian_filter1d  # lazy: slow to import

    return _restore(gaussian_filter1d(cols, sigma, axis=0, mode="nearest"), was_1d)


# --- registry -----------------------------------------------------------------------------

_FUNCTIONS: dict[str, Callable[..., np.ndarray]] = {"envelope_savgol": envelope_savgol, "gaussian": gaussian}
#: The catalogue's smoother that the path planner solves itself, with no target path.
PLANNED = "l1"
if set(_FUNCTIONS) | {PLANNED} != set(catalogue.SMOOTHERS):  # the catalogue declares them; this module implements them
    raise ImportError(f"smoothers {sorted(_FUNCTIONS)} + {PLANNED!r} do not match the catalogue's "
                      f"{sorted(catalogue.SMOOTHERS)}")
#: Smoother functions by catalogue name (:data:`pipeline.core.catalogue.SMOOTHERS`), in its order;
#: :data:`PLANNED` maps to None (its path is planned inside the crop window, module doc).
SMOOTHERS: dict[str, Callable[..., np.ndarray] | None] = {name: _FUNCTIONS.get(name) for name in catalogue.SMOOTHERS}


def smooth_path_details(path, method: str = "envelope_savgol", **kwargs) -> dict[str, np.ndarray]:
    """:func:`smooth_path` with the smoother's intermediate signals: always ``"smooth"``, and
    ``"upper"``, ``"lower"``, ``"average"`` for the paper's ``envelope_savgol``."""
    if method == "envelope_savgol":
        return envelope_savgol_details(path, **kwargs)
    return {"smooth": smooth_path(path, method, **kwargs)}


def smooth_path(path, method: str = "envelope_savgol", **kwargs) -> np.ndarray:
    """Smooth ``path`` with the smoother registered as ``method`` in :data:`SMOOTHERS`.

    Keyword arguments go to that smoother. Raises ValueError for an unknown name and for
    :data:`PLANNED` (no target path to compute).
    """
    try:
        smoother = SMOOTHERS[method]
    except KeyError:
        raise ValueError(f"unknown smoothing method {method!r}; valid: {', '.join(sorted(SMOOTHERS))}") from None
    if smoother is None:
        raise ValueError(f"smoothing {method!r} has no target path: the planner solves it inside the crop window "
                         "(pipeline.stabilizer.planner.plan_path)")
    return smoother(path, **kwargs)
