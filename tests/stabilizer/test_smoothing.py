"""Tests of pipeline.stabilizer.smoothing: the paper's envelope + Savitzky-Golay and the Gaussian."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pipeline.stabilizer import smoothing
from pipeline.stabilizer.smoothing import (
    PLANNED,
    SMOOTHERS,
    envelope_savgol,
    envelope_savgol_details,
    gaussian,
    signal_envelopes,
    smooth_path,
)

#: The smoothers that compute a target path (the L1 path is planned in the crop window).
ALL = sorted(m for m, f in SMOOTHERS.items() if f is not None)


def _sine_ramp(n=400):
    t = np.arange(n, dtype=np.float64)
    ramp = 0.02 * t
    return t, ramp, ramp + np.sin(2 * np.pi * t / 40)


# --- envelopes -----------------------------------------------------------------------------


def test_average_envelope_follows_ramp():
    t, ramp, x = _sine_ramp()
    upper, lower = signal_envelopes(x)
    inner = slice(40, -40)
    error = np.abs((upper + lower)[inner] / 2 - ramp[inner])  # sine amplitude is 1
    assert error.max() < 0.1 and error.mean() < 0.02
    assert np.mean(upper >= lower - 1e-12) > 0.95
    # the upper envelope sits about +1 above the ramp, the lower about -1 below; the end
    # anchors (on the ramp, not on an extremum) make the quadratic spline ring near the ends
    assert np.allclose(upper[inner] - ramp[inner], 1.0, atol=0.2)
    assert np.allclose(lower[inner] - ramp[inner], -1.0, atol=0.2)
    middle = slice(100, -100)
    assert np.allclose(upper[middle] - ramp[middle], 1.0, atol=0.05)
    assert np.allclose(lower[middle] - ramp[middle], -1.0, atol=0.05)


def test_envelopes_pass_through_their_extrema_and_ends():
    _, _, x = _sine_ramp()
    maxima, minima = smoothing._extrema(x)
    assert len(maxima) == 10 and len(minima) == 10
    upper, lower = signal_envelopes(x)
    np.testing.assert_allclose(upper[maxima], x[maxima], atol=1e-9)
    np.testing.assert_allclose(lower[minima], x[minima], atol=1e-9)
    for env in (upper, lower):
        np.testing.assert_allclose(env[[0, -1]], x[[0, -1]], atol=1e-9)


def test_plateau_counts_once_at_its_middle():
    x = np.array([1.0, 2, 2, 2, 1, 0, 0, 3])
    maxima, minima = smoothing._extrema(x)
    assert maxima.tolist() == [2]  # run at 1..3
    assert minima.tolist() == [5]  # run at 5..6: middle rounds down
    upper, lower = signal_envelopes(x)
    assert upper[2] == 2.0 and lower[5] == 0.0


def test_envelopes_of_tiny_and_monotone_signals():
    for x in ([], [3.0], [1.0, 2.0]):
        u, lo = signal_envelopes(x)
        np.testing.assert_array_equal(u, x)
        np.testing.assert_array_equal(lo, x)
    # monotone: only the two end anchors -> linear interpolation, the chord
    u, lo = signal_envelopes(np.arange(10.0) ** 2)
    np.testing.assert_allclose(u, np.linspace(0, 81, 10))
    np.testing.assert_allclose(lo, u)
    with pytest.raises(ValueError):
        signal_envelopes(np.zeros((3, 2)))


def test_details_keys_and_shapes():
    _, _, x = _sine_ramp(120)
    path = np.column_stack([x, -x, 2 * x])
    det = envelope_savgol_details(path)
    assert set(det) == {"upper", "lower", "average", "smooth"}
    assert all(v.shape == path.shape and v.dtype == np.float64 for v in det.values())
    np.testing.assert_array_equal(envelope_savgol(path), det["smooth"])
    assert envelope_savgol_details(x)["upper"].shape == x.shape
    with pytest.raises(ValueError):
        envelope_savgol(path, window=50)


# --- smoothing quality -----------------------------------------------------------------------


@pytest.mark.parametrize("method", ALL)
def test_removes_jitter(method):
    rng = np.random.default_rng(1)
    n = 600
    walk = np.cumsum(rng.normal(0, 0.05, (n, 2)), axis=0)
    trend = np.asarray(gaussian(walk, sigma=30))  # a smooth underlying camera motion
    noise = rng.normal(0, 0.2, (n, 2))
    smooth = smooth_path(trend + noise, method)
    residual = np.sqrt(np.mean((smooth - trend) ** 2))
    assert residual < 0.2 * 0.5
    # high-frequency energy (second differences) drops by far
    assert np.sum(np.diff(smooth, 2, axis=0) ** 2) < 0.05 * np.sum(np.diff(trend + noise, 2, axis=0) ** 2)


def test_linear_path_preserved():
    t = np.arange(300.0)
    line = np.column_stack([0.01 * t, -0.3 * t + 2, np.full_like(t, 0.5)])
    np.testing.assert_allclose(envelope_savgol(line), line, atol=1e-9)


@pytest.mark.parametrize("method", ALL)
def test_constant_path_stays_constant(method):
    path = np.tile([1.5, -2.0, 0.0, 0.1], (80, 1))
    np.testing.assert_allclose(smooth_path(path, method), path, atol=1e-12)


@pytest.mark.parametrize("method", ALL)
@pytest.mark.parametrize("n", [0, 1, 2, 3, 4, 5, 50])
def test_short_clips(method, n):
    rng = np.random.default_rng(n)
    path = np.cumsum(rng.normal(size=(n, 4)), axis=0)
    out = smooth_path(path, method)
    assert out.shape == path.shape and out.dtype == np.float64 and np.all(np.isfinite(out))
    out1 = smooth_path(path[:, 0], method)
    assert out1.shape == (n,)
    np.testing.assert_allclose(out1, out[:, 0], atol=1e-9)
    if n <= 2 and method == "envelope_savgol":
        np.testing.assert_array_equal(out, path)


def test_argument_checks():
    with pytest.raises(ValueError):
        gaussian(np.array([0.0, np.nan]))


def test_unknown_method():
    with pytest.raises(ValueError, match="envelope_savgol.*gaussian.*l1"):
        smooth_path(np.zeros(10), "kalman")
    # the L1 path has no target to compute: the planner solves it in the crop window
    with pytest.raises(ValueError, match="planner"):
        smooth_path(np.zeros(10), PLANNED)


# --- properties --------------------------------------------------------------------------------

# Multiples of 1/64 in [-100, 100]: adding a shift of the same kind is exact, so the
# equivariance property is not broken by rounding (1e-300 + 1 == 1 would merge a plateau).
_values = st.integers(-6400, 6400).map(lambda k: k / 64.0)
paths = st.tuples(st.integers(1, 300), st.integers(1, 4)).flatmap(
    lambda shape: arrays(np.float64, shape, elements=_values)
)


@settings(max_examples=40, deadline=None)
@given(path=paths)
def test_property_finite_same_shape(path):
    for method in ALL:
        out = smooth_path(path, method)
        assert out.shape == path.shape and np.all(np.isfinite(out)), method


@settings(max_examples=40, deadline=None)
@given(path=paths, shift=_values)
def test_property_translation_equivariant(path, shift):
    for f in (envelope_savgol, gaussian):
        np.testing.assert_allclose(f(path + shift), f(path) + shift, atol=1e-6, err_msg=f.__name__)


@pytest.mark.parametrize("n, window, polyorder", [(51, 51, 1), (200, 51, 1), (60, 11, 2), (9, 9, 3), (5, 3, 0)])
def test_own_savgol_matches_scipy(n, window, polyorder):
    from scipy.signal import savgol_filter

    from pipeline.stabilizer.smoothing import savgol

    x = np.random.default_rng(n).normal(size=(n, 3)).cumsum(axis=0)
    np.testing.assert_allclose(savgol(x, window, polyorder), savgol_filter(x, window, polyorder, axis=0),
                               atol=1e-9)


def test_quadratic_spline_is_scipys():
    # the envelopes' interpolation, written in numpy (importing scipy.interpolate costs ~0.45 s a run)
    from scipy.interpolate import interp1d

    from pipeline.stabilizer.smoothing import quadratic_spline

    rng = np.random.default_rng(0)
    for _ in range(100):
        inner = np.sort(rng.choice(np.arange(1, 300), int(rng.integers(1, 40)), replace=False))
        x = np.r_[0, inner, 300].astype(float)
        y = rng.standard_normal(len(x))
        at = np.arange(301, dtype=float)
        np.testing.assert_allclose(quadratic_spline(x, y, at), interp1d(x, y, kind="quadratic")(at),
                                   rtol=1e-12, atol=1e-12)
