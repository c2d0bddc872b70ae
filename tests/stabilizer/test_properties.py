"""Property-based tests (hypothesis) of the trajectory, smoothing and warp maths.

What each module promises in its docstrings, checked on random inputs: the motion
convention round-trips and composes as documented, the smoothers keep shapes and are
exact where they say so, and the limited corrections never show a border.
``tests/test_smoothing.py`` already covers finiteness, the L1 bound and translation
equivariance of the smoothers; they are not repeated here.
"""

from __future__ import annotations

import os

import cv2
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pipeline.core import motion
from pipeline.stabilizer import smoothing, warp

# SYNTHSTAB_PROPERTY_SCALE=20 runs 20x more examples (a bug hunt); the default stays < 20 s.
_SCALE = max(1, int(os.environ.get("SYNTHSTAB_PROPERTY_SCALE", "1")))
FAST = settings(max_examples=40 * _SCALE, deadline=None)
SLOW = settings(max_examples=15 * _SCALE, deadline=None)  # LP solves and pixel warps

sizes = st.tuples(st.integers(2, 4000), st.integers(2, 4000))
# A plausible pair motion: up to half a frame of translation, +-170 degrees, scale 1/4..4.
params = st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-2.97, 2.97), st.floats(0.25, 4.0)).map(
    np.array)
param_arrays = st.integers(1, 30).flatmap(lambda n: st.lists(params, min_size=n, max_size=n).map(np.stack))


# ----------------------------------------------------------------------------- motion

@FAST
@given(p=param_arrays, size=sizes)
def test_params_matrix_params_round_trip(p, size):
    w, h = size
    back = motion.matrix_to_params(motion.params_to_matrix(p, w, h), w, h)
    np.testing.assert_allclose(back, p, rtol=0, atol=1e-9)


@FAST
@given(p=params, size=sizes)
def test_matrix_is_the_documented_similarity(p, size):
    w, h = size
    tx, ty, theta, s = p
    m = motion.params_to_matrix(p, w, h)
    c, ref = motion.image_centre(w, h), motion.reference_length(w, h)
    pts = np.array([[0.0, 0.0], [w - 1.0, 0.0], [0.0, h - 1.0], c])
    rot = s * np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    want = (pts - c) @ rot.T + c + ref * np.array([tx, ty])
    np.testing.assert_allclose(pts @ m[:, :2].T + m[:, 2], want, atol=1e-7 * max(w, h))


@FAST
@given(p=param_arrays)
def test_additive_round_trip(p):
    add = motion.to_additive(p)
    np.testing.assert_allclose(add[..., 3], np.log(p[..., 3]))
    np.testing.assert_array_equal(add[..., :3], p[..., :3])
    np.testing.assert_allclose(motion.from_additive(add), p, rtol=1e-12, atol=1e-15)


@FAST
@given(p=param_arrays, bad=st.floats(-10, 0))
def test_non_positive_scale_is_refused(p, bad):
    p = p.copy()
    p[-1, 3] = bad
    with pytest.raises(ValueError, match="positive"):
        motion.to_additive(p)


@FAST
@given(p=param_arrays)
def test_camera_path_is_the_cumulative_sum(p):
    path = motion.camera_path(p)
    assert path.shape == (len(p) + 1, 4)
    np.testing.assert_array_equal(path[0], 0.0)
    np.testing.assert_allclose(np.diff(path, axis=0), motion.to_additive(p), atol=1e-12)
    # Row i is the paper's T_i = sum_{j < i} x_j (log s summed, so scales multiply).
    i = len(p)
    np.testing.assert_allclose(np.exp(path[i, 3]), np.prod(p[:, 3]), rtol=1e-9)


@FAST
@given(p=params, size=sizes, k=st.integers(2, 40), seed=st.integers(0, 2**32 - 1))
def test_fit_similarity_recovers_a_similarity_exactly(p, size, k, seed):
    w, h = size
    rng = np.random.default_rng(seed)
    src = rng.uniform([0, 0], [w - 1, h - 1], (k, 2))
    spread = np.ptp(src, axis=0).max() if k > 1 else 0.0
    assume(spread > 1.0)  # two (nearly) coincident points do not fix a similarity
    m = motion.params_to_matrix(p, w, h)
    dst = src @ m[:, :2].T + m[:, 2]
    fitted, rms = motion.fit_similarity(src, dst, w, h)
    scale = max(w, h)
    assert rms < 1e-7 * scale
    np.testing.assert_allclose(motion.params_to_matrix(fitted, w, h), m, atol=1e-7 * scale)
    np.testing.assert_allclose(fitted[[0, 1, 3]], p[[0, 1, 3]], atol=1e-6)
    assert abs(np.angle(np.exp(1j * (fitted[2] - p[2])))) < 1e-6  # theta modulo 2 pi


# ----------------------------------------------------------------------------- smoothing

_values = st.floats(-100, 100, allow_nan=False, allow_infinity=False)
paths = st.tuples(st.integers(1, 200), st.integers(1, 4)).flatmap(lambda s: arrays(np.float64, s, elements=_values))
windows = st.integers(0, 40).map(lambda k: 2 * k + 1)


@FAST
@given(path=paths, window=windows, order=st.integers(0, 4))
def test_envelope_savgol_preserves_shape(path, window, order):
    assume(window > order)
    out = smoothing.envelope_savgol(path, window=window, polyorder=order)
    assert out.shape == path.shape and out.dtype == np.float64 and np.all(np.isfinite(out))
    out1 = smoothing.envelope_savgol(path[:, 0], window=window, polyorder=order)
    assert out1.shape == (len(path),)
    np.testing.assert_allclose(out1, out[:, 0], atol=1e-9)


@FAST
@given(n=st.integers(1, 300), window=windows, order=st.integers(1, 4),
       a=st.floats(-50, 50), b=st.floats(-2, 2))
def test_envelope_savgol_is_exact_on_a_line(n, window, order, a, b):
    # A line has no interior extrema: both envelopes are the line (linear through the
    # ends), and a Savitzky-Golay fit of order >= 1 reproduces it, ends included.
    assume(window > order)
    line = a + b * np.arange(n, dtype=np.float64)
    out = smoothing.envelope_savgol(line, window=window, polyorder=order)
    np.testing.assert_allclose(out, line, atol=1e-8 * (1 + abs(a) + abs(b) * n))


@FAST
@given(n=st.integers(0, 150), d=st.integers(1, 4), value=_values, window=windows, order=st.integers(0, 3))
def test_constant_path_stays_constant_for_every_smoother(n, d, value, window, order):
    assume(window > order)
    path = np.full((n, d), value)
    for out in (smoothing.envelope_savgol(path, window=window, polyorder=order), smoothing.gaussian(path)):
        assert out.shape == path.shape
        np.testing.assert_allclose(out, path, atol=1e-9 * (1 + abs(value)))


@FAST
@given(data=st.data(), window=windows, order=st.integers(0, 5))
def test_savgol_matches_scipy(data, window, order):
    from scipy.signal import savgol_filter

    assume(window > order)
    n = data.draw(st.integers(window, window + 120))
    x = data.draw(arrays(np.float64, (n, 2), elements=_values))
    np.testing.assert_allclose(smoothing.savgol(x, window, order), savgol_filter(x, window, order, axis=0),
                               atol=1e-8 * (1 + np.abs(x).max()))


# ----------------------------------------------------------------------------- warp

corrections = st.integers(1, 40).flatmap(lambda n: arrays(
    np.float64, (n, 4), elements=st.floats(-1, 1)).map(lambda u: u * np.array([0.2, 0.2, 0.2, 0.15])))
frame_sizes = st.tuples(st.integers(16, 1920), st.integers(16, 1080))


@FAST
@given(delta=corrections, crop=st.floats(0.5, 1.0), size=frame_sizes)
def test_limited_corrections_never_show_a_border(delta, crop, size):
    w, h = size
    limited, alpha = warp.limit_corrections(delta, crop, w, h)
    assert limited.shape == delta.shape and alpha.shape == (len(delta),)
    assert np.all((alpha >= 0) & (alpha <= 1))
    np.testing.assert_allclose(limited, delta * alpha[:, None])
    mats = motion.additive_to_matrix(limited, w, h)
    assert np.all(warp.max_crop_ratio(mats, w, h) >= crop - 1e-6)


@FAST
@given(delta=corrections, size=frame_sizes)
def test_corrections_that_fit_are_left_alone(delta, size):
    w, h = size
    mats = motion.additive_to_matrix(delta, w, h)
    crop = float(warp.max_crop_ratio(mats, w, h).min())
    assume(crop > 0.05)
    limited, alpha = warp.limit_corrections(delta, crop, w, h)
    np.testing.assert_array_equal(alpha, 1.0)
    np.testing.assert_array_equal(limited, delta)


@FAST
@given(delta=corrections, size=frame_sizes)
def test_max_crop_ratio_window_is_inside(delta, size):
    w, h = size
    mats = motion.additive_to_matrix(delta, w, h)
    r = warp.max_crop_ratio(mats, w, h)
    assert np.all((r >= 0) & (r <= 1))
    # The window's corners at ratio r, mapped back into the input, lie inside it.
    c = motion.image_centre(w, h)
    half = np.array([(w - 1) / 2, (h - 1) / 2])
    for m, ratio in zip(mats, r):
        inv = np.linalg.inv(np.vstack([m, [0, 0, 1]]))
        corners = c + ratio * np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]]) * half
        p = corners @ inv[:2, :2].T + inv[:2, 2]
        assert np.all(p >= -1e-6) and np.all(p <= [w - 1 + 1e-6, h - 1 + 1e-6])


@SLOW
@given(delta=corrections, crop=st.floats(0.6, 0.95), size=st.tuples(st.integers(24, 96), st.integers(24, 96)))
def test_warped_frames_have_no_border_pixels(delta, crop, size):
    # The pixel-level promise: warping a white frame with a black constant border shows
    # no black (bilinear sampling at the window's edge may blend a sliver of a pixel).
    w, h = size
    limited, _ = warp.limit_corrections(delta, crop, w, h)
    mats = warp.output_matrices(motion.additive_to_matrix(limited, w, h), crop, w, h)
    white = np.full((h, w), 255, np.uint8)
    for m in mats:
        out = cv2.warpAffine(white, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                             borderValue=0)
        assert out.min() >= 250, out.min()
