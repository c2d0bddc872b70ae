"""The planner's banded Cholesky: the same numbers as scipy.linalg, errors as numpy's."""

import numpy as np
import pytest
import scipy.linalg

from pipeline.core import banded


def _spd_band(n: int, kd: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A random symmetric positive-definite banded matrix, dense and in lower band storage."""
    rng = np.random.default_rng(seed)
    a = np.zeros((n, n))
    for o in range(kd + 1):
        v = rng.normal(size=n - o)
        a += np.diag(v, -o) + (np.diag(v, o) if o else 0.0)
    a += np.eye(n) * (np.abs(a).sum(1).max() + 1.0)  # diagonally dominant
    ab = np.zeros((kd + 1, n))
    for o in range(kd + 1):
        ab[o, :n - o] = np.diag(a, -o)
    return a, ab


@pytest.mark.parametrize("n, kd", [(1, 0), (7, 2), (300, 12)])
def test_factor_and_solve_match_scipy_and_solve_the_system(n, kd):
    a, ab = _spd_band(n, kd, seed=n)
    factor = banded.cholesky_banded(ab)
    assert factor.shape == ab.shape
    np.testing.assert_array_equal(factor, scipy.linalg.cholesky_banded(ab, lower=True))
    b = np.random.default_rng(0).normal(size=(n, 3))
    for rhs in (b[:, 0], b):
        x = banded.cho_solve_banded(factor, rhs)
        assert x.shape == rhs.shape
        np.testing.assert_array_equal(x, scipy.linalg.cho_solve_banded((factor, True), rhs))
        np.testing.assert_allclose(a @ x, rhs, atol=1e-10)


def test_inputs_are_not_modified():
    _, ab = _spd_band(20, 3, seed=1)
    before = ab.copy()
    factor = banded.cholesky_banded(ab)
    rhs = np.ones(20)
    banded.cho_solve_banded(factor, rhs)
    np.testing.assert_array_equal(ab, before)
    np.testing.assert_array_equal(rhs, np.ones(20))


def test_not_positive_definite_raises_numpy_linalg_error():
    _, ab = _spd_band(10, 2, seed=2)
    ab[0, 4] = -50.0
    with pytest.raises(np.linalg.LinAlgError):
        banded.cholesky_banded(ab)


def test_bad_shapes_are_refused():
    _, ab = _spd_band(10, 2, seed=3)
    with pytest.raises(ValueError, match="band"):
        banded.cholesky_banded(ab[0])
    with pytest.raises(ValueError, match="does not match"):
        banded.cho_solve_banded(banded.cholesky_banded(ab), np.ones(9))


def test_numpy_lapack_is_used_where_numpy_bundles_openblas():
    """The wheels this project pins bundle scipy-openblas; if a NumPy without it is
    installed the fallback is scipy.linalg (the other tests still hold)."""
    libs = list((__import__("pathlib").Path(np.__file__).resolve().parent.parent / "numpy.libs")
                .glob("libscipy_openblas64_*.so*"))
    if not libs:
        pytest.skip("this NumPy does not bundle scipy-openblas64")
    assert banded.lapacke_available()
