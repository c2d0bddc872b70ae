"""Frame geometry shared by the stabilizer, the metrics and the test beds.

One home for the small ideas that several layers need:

- where two pixel maps send the four frame corners (:func:`corner_distances`): the
  currency of every motion error in pixels (the affine benchmark's mean corner error, the
  camera-path error's RMS, the yardstick's registration check, the learned estimator's
  agreement tests);
- the high-pass that separates shake from intended motion (:func:`high_pass`): minus a
  centred moving average whose window shrinks symmetrically at the ends, so a constant
  velocity has zero residual everywhere;
- the k-th forward difference as a sparse matrix (:func:`difference_matrix`), the
  smoothness terms of the path planner;
- a 2x3 affine map as its 3x3 homogeneous matrix (:func:`homogeneous`), so maps chain
  and invert with ``@`` and ``np.linalg.inv``;
- the centre rows of equal horizontal bands of a frame (:func:`band_centres`), where a
  rolling shutter's row-band motions are measured and rendered;
- the median of residuals and similarities (:func:`median`): ``np.median``'s number
  without its first call's import of ``numpy.ma`` (35 ms, in the middle of a stabilization).

Conventions: pixel maps are affine ``(..., 2, 3)`` or ``(..., 3, 3)`` arrays acting on
column vectors ``(x, y, 1)`` of OpenCV pixel coordinates (pixel centres at integers, origin
top-left), as in :mod:`pipeline.core.motion`. Plain numpy (scipy only for the sparse matrix,
imported when it is asked for).
"""

from __future__ import annotations

from math import comb

import numpy as np


def frame_corners(width: int, height: int) -> np.ndarray:
    """(4, 2) centres of the corner pixels: top-left, top-right, bottom-left, bottom-right."""
    w, h = width - 1.0, height - 1.0
    return np.array([[0.0, 0.0], [w, 0.0], [0.0, h], [w, h]])


def _affine(maps, name: str) -> np.ndarray:
    m = np.asarray(maps, dtype=np.float64)
    if m.ndim < 2 or m.shape[-2:] not in ((2, 3), (3, 3)):
        raise ValueError(f"{name} must be (..., 2, 3) or (..., 3, 3) pixel maps, got shape {m.shape}")
    return m[..., :2, :]


def homogeneous(maps) -> np.ndarray:
    """``(..., 3, 3)`` float64 homogeneous matrices of ``(..., 2, 3)`` or ``(..., 3, 3)`` affine maps.

    A 2x3 map gains the row ``0, 0, 1``; a 3x3 map comes back as it is (as float64).
    """
    m = np.asarray(maps, dtype=np.float64)
    if m.ndim < 2 or m.shape[-2:] not in ((2, 3), (3, 3)):
        raise ValueError(f"maps must be (..., 2, 3) or (..., 3, 3) affine maps, got shape {m.shape}")
    if m.shape[-2] == 3:
        return m
    bottom = np.broadcast_to(np.array([0.0, 0.0, 1.0]), m.shape[:-2] + (1, 3))
    return np.concatenate([m, bottom], axis=-2)


def corner_distances(a, b, width: int, height: int) -> np.ndarray:
    """Distance in pixels between where two pixel maps send each of the four frame corners.

    Parameters
    ----------
    a, b : (..., 2, 3) or (..., 3, 3) array_like
        Affine pixel maps of one frame size (a 3x3 map's last row is taken as ``0, 0, 1``);
        their leading shapes broadcast.
    width, height : int
        Frame size in pixels (the corners of :func:`frame_corners`).

    Returns
    -------
    (..., 4) float64 array: ``|A q_k - B q_k|`` for the corners ``q_k`` in the order of
    :func:`frame_corners`, computed as ``(A - B) q_k`` (no cancellation between two large
    positions). Callers reduce it: the affine benchmark takes the mean over the corners, the
    camera-path error the RMS over frames and corners.
    """
    diff = _affine(a, "a") - _affine(b, "b")
    q = np.column_stack([frame_corners(width, height), np.ones(4)])  # (4, 3) homogeneous
    moved = np.einsum("...ij,kj->...ki", diff, q)
    return np.sqrt(np.sum(moved ** 2, axis=-1))


def high_pass(x, window: int) -> np.ndarray:
    """``x`` minus its centred moving average along axis 0.

    The half-width at index ``i`` is ``min(window // 2, i, n - 1 - i)``: the window shrinks
    symmetrically at the ends, so a constant-velocity sequence has zero residual everywhere
    and the two end samples always have zero residual.

    Parameters
    ----------
    x : (N, ...) array_like
        Samples along axis 0 (a path of N frames, any trailing shape).
    window : int
        Full width of the moving average, a positive odd number of samples.

    Returns
    -------
    float64 array of ``x``'s shape.
    """
    if window < 1 or window % 2 == 0:
        raise ValueError(f"window must be a positive odd integer, got {window}")
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 0:
        raise ValueError("high_pass needs samples along axis 0, got a scalar")
    n = len(x)
    flat = x.reshape(n, -1)
    idx = np.arange(n)
    half = np.minimum(np.minimum(idx, n - 1 - idx), window // 2)
    csum = np.vstack([np.zeros((1, flat.shape[1])), np.cumsum(flat, axis=0)])
    mean = (csum[idx + half + 1] - csum[idx - half]) / (2 * half + 1)[:, None]
    return (flat - mean).reshape(x.shape)


def difference_coefficients(k: int) -> list[float]:
    """The k-th forward difference's weights ``(-1) ** (k - j) * C(k, j)``, ``j = 0 .. k``."""
    if k < 0:
        raise ValueError(f"a difference order is >= 0, got {k}")
    return [float((-1) ** (k - j) * comb(k, j)) for j in range(k + 1)]


def difference_matrix(n: int, k: int):
    """The k-th forward difference of ``n`` samples as a sparse ``(n - k, n)`` CSR matrix.

    Row ``i`` holds :func:`difference_coefficients` ``(k)`` at columns ``i .. i + k``:
    ``D @ x`` is ``np.diff(x, k)``.
    """
    if not 0 <= k < n:
        raise ValueError(f"need 0 <= k < n for a k-th difference of n samples, got k={k}, n={n}")
    from scipy import sparse  # lazy: only the path planner needs sparse matrices

    return sparse.diags_array(difference_coefficients(k), offsets=list(range(k + 1)), shape=(n - k, n),
                              format="csr")


def band_centres(height: int, n_bands: int) -> np.ndarray:
    """(n_bands,) centre rows (px) of ``n_bands`` equal horizontal bands of a frame ``height`` tall."""
    return (np.arange(n_bands) + 0.5) * height / n_bands - 0.5


def median(values) -> float:
    """The median of ``values`` (flattened), bit for bit as ``np.median`` gives it: the
    middle value, or the mean of the middle two of an even count; NaN if any is NaN.

    ``np.median`` checks for NaN through ``numpy.ma``, which it imports on its first call
    (35 ms holding the interpreter lock, mid-stream in a stabilization); the same partition
    and mean here need no import.
    """
    a = np.asarray(values).ravel()
    n = a.size
    if n == 0:
        raise ValueError("median of an empty array")
    half = n // 2
    kth = [half - 1, half] if n % 2 == 0 else [half]
    inexact = np.issubdtype(a.dtype, np.inexact)
    part = np.partition(a, kth + [-1] if inexact else kth)
    if inexact and np.isnan(part[-1]):
        return float("nan")
    return float(np.mean(part[half - 1:half + 1] if n % 2 == 0 else part[half:half + 1]))
