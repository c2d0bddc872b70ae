"""Banded Cholesky factorisation and solve (LAPACK ``dpbtrf`` / ``dpbtrs``).

The path planner solves a banded system per interior-point step. ``scipy.linalg`` has these
routines, but importing it costs ~0.2 s of CPU (it pulls in ``numpy.testing`` and
``numpy.f2py``), about 5 % of stabilizing a 5 s clip at 640x360. NumPy's own wheels carry
OpenBLAS with LAPACK's C interface (LAPACKE), already loaded by ``import numpy``; this
module calls the two routines there through :mod:`ctypes` (which releases the GIL during
the call) and falls back to ``scipy.linalg`` when that library or its symbols are not found
(a NumPy built against another BLAS). Both paths give the same numbers: the same LAPACK
routines on the same storage.

Storage is ``scipy.linalg.cholesky_banded``'s with ``lower=True``: ``ab`` of shape
``(kd + 1, n)``, ``ab[i - j, j] = A[i, j]`` for ``j <= i <= j + kd``.
"""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path

import numpy as np

__all__ = ["cholesky_banded", "cho_solve_banded", "lapacke_available"]

_COL_MAJOR = 102  # LAPACK_COL_MAJOR
_LOWER = ctypes.c_char(b"L")


@functools.lru_cache(maxsize=1)
def _lapacke():
    """``(dpbtrf, dpbtrs)`` of NumPy's bundled OpenBLAS (64-bit integers), or None."""
    libs = sorted((Path(np.__file__).resolve().parent.parent / "numpy.libs").glob("libscipy_openblas64_*.so*"))
    for path in libs:
        try:
            lib = ctypes.CDLL(str(path))
            trf, trs = lib.scipy_LAPACKE_dpbtrf64_, lib.scipy_LAPACKE_dpbtrs64_
        except (OSError, AttributeError):
            continue
        i64, dptr = ctypes.c_int64, ctypes.POINTER(ctypes.c_double)
        trf.argtypes = [ctypes.c_int, ctypes.c_char, i64, i64, dptr, i64]
        trf.restype = i64
        trs.argtypes = [ctypes.c_int, ctypes.c_char, i64, i64, i64, dptr, i64, dptr, i64]
        trs.restype = i64
        return trf, trs
    return None


def lapacke_available() -> bool:
    """Whether the routines run from NumPy's own LAPACK (else through ``scipy.linalg``)."""
    return _lapacke() is not None


def _pointer(a: np.ndarray):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def cholesky_banded(ab: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor of a symmetric positive-definite banded matrix.

    Parameters
    ----------
    ab : (kd + 1, n) float64, the lower band (see the module docstring); not modified.

    Returns
    -------
    (kd + 1, n) float64 factor ``L`` in the same storage (``A = L L^T``).

    Raises
    ------
    numpy.linalg.LinAlgError if the matrix is not positive definite.
    """
    ab = np.asarray(ab, dtype=np.float64)
    if ab.ndim != 2:
        raise ValueError(f"expected a (kd + 1, n) band, got shape {ab.shape}")
    routines = _lapacke()
    if routines is None:
        from scipy.linalg import cholesky_banded as scipy_cholesky

        return scipy_cholesky(ab, lower=True, check_finite=False)
    factor = np.array(ab, dtype=np.float64, order="F")  # LAPACK factorises in place
    kd, n = factor.shape[0] - 1, factor.shape[1]
    info = routines[0](_COL_MAJOR, _LOWER, n, kd, _pointer(factor), kd + 1)
    if info > 0:
        raise np.linalg.LinAlgError(f"{info}-th leading minor not positive definite")
    if info < 0:
        raise ValueError(f"dpbtrf: illegal value in argument {-info}")
    return factor


def cho_solve_banded(factor: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``A x = b`` given :func:`cholesky_banded`'s factor of ``A``.

    Parameters
    ----------
    factor : (kd + 1, n) float64 lower factor.
    b : (n,) or (n, k) right-hand side(s); not modified.

    Returns
    -------
    x, float64, the shape of ``b``.
    """
    factor = np.asarray(factor, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    kd, n = factor.shape[0] - 1, factor.shape[1]
    if b.shape[0] != n or b.ndim not in (1, 2):
        raise ValueError(f"right-hand side of shape {b.shape} does not match a factor of order {n}")
    routines = _lapacke()
    if routines is None:
        from scipy.linalg import cho_solve_banded as scipy_solve

        return scipy_solve((factor, True), b, check_finite=False)
    factor = np.asfortranarray(factor)
    x = np.array(b, dtype=np.float64, order="F")  # solved in place
    nrhs = 1 if x.ndim == 1 else x.shape[1]
    info = routines[1](_COL_MAJOR, _LOWER, n, kd, nrhs, _pointer(factor), kd + 1, _pointer(x), n)
    if info != 0:
        raise ValueError(f"dpbtrs: illegal value in argument {-info}")
    return x
