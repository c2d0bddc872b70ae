"""Shared frame geometry: corner distances, the centred moving-average high-pass, difference matrices."""

import numpy as np
import pytest

from pipeline.core import geometry, motion

W, H = 320, 180


def test_frame_corners_are_the_corner_pixel_centres():
    assert geometry.frame_corners(W, H).tolist() == [[0, 0], [W - 1, 0], [0, H - 1], [W - 1, H - 1]]


def test_corner_distances_of_a_shift_and_a_zoom_about_the_centre():
    eye = np.eye(3)
    shift = np.eye(3)
    shift[:2, 2] = (3.0, 4.0)
    np.testing.assert_allclose(geometry.corner_distances(shift, eye, W, H), [5.0] * 4)
    # A zoom s about the centre moves every corner by (s - 1) times its distance from the centre.
    zoom = motion.params_to_matrix(np.array([0.0, 0.0, 0.0, 1.1]), W, H)
    radius = np.hypot((W - 1) / 2, (H - 1) / 2)
    np.testing.assert_allclose(geometry.corner_distances(zoom, eye[:2], W, H), [0.1 * radius] * 4, rtol=1e-12)


def test_corner_distances_broadcast_and_accept_both_map_shapes():
    rng = np.random.default_rng(0)
    a = np.tile(np.eye(3), (5, 1, 1))
    a[:, :2] += rng.normal(0, 0.01, (5, 2, 3))
    b = np.eye(3)
    got = geometry.corner_distances(a, b, W, H)
    assert got.shape == (5, 4)
    # the same as moving the corners by each map and measuring, one frame at a time
    q = np.column_stack([geometry.frame_corners(W, H), np.ones(4)])
    for i in range(5):
        np.testing.assert_allclose(got[i], np.linalg.norm((a[i, :2] @ q.T - b[:2] @ q.T).T, axis=1), rtol=1e-9)
    np.testing.assert_array_equal(got, geometry.corner_distances(a[:, :2], b[:2], W, H))
    with pytest.raises(ValueError, match="pixel maps"):
        geometry.corner_distances(np.zeros((5, 4)), b, W, H)


def test_homogeneous_adds_the_bottom_row_so_maps_chain_and_invert():
    rng = np.random.default_rng(1)
    a = rng.normal(0, 1, (4, 2, 3)).astype(np.float32)
    full = geometry.homogeneous(a)
    assert full.shape == (4, 3, 3) and full.dtype == np.float64
    np.testing.assert_array_equal(full[:, :2], a)
    np.testing.assert_array_equal(full[:, 2], np.tile([0.0, 0.0, 1.0], (4, 1)))
    np.testing.assert_array_equal(geometry.homogeneous(full), full)  # a 3x3 map comes back as it is
    one = geometry.homogeneous(a[0])
    assert one.shape == (3, 3)
    # the chain of two maps is their product: x -> A (B x)
    x = np.array([5.0, 7.0, 1.0])
    np.testing.assert_allclose((full[0] @ full[1] @ x)[:2], a[0] @ np.append(a[1] @ x, 1.0), rtol=1e-5)
    with pytest.raises(ValueError, match="affine maps"):
        geometry.homogeneous(np.zeros((3, 4)))


def test_high_pass_removes_constant_velocity_everywhere_and_keeps_the_shape():
    t = np.arange(40.0)
    line = np.stack([3.0 + 0.7 * t, -2.0 * t], axis=1)
    np.testing.assert_allclose(geometry.high_pass(line, 15), 0.0, atol=1e-9)
    x = np.random.default_rng(1).normal(size=(40, 4, 2))
    out = geometry.high_pass(x, 15)
    assert out.shape == x.shape
    # the end samples have a zero-width window; inside, the full centred window
    np.testing.assert_array_equal(out[0], 0.0)
    np.testing.assert_allclose(out[-1], 0.0, atol=1e-12)
    np.testing.assert_allclose(out[20], x[20] - x[13:28].mean(axis=0), atol=1e-12)
    np.testing.assert_allclose(out[2], x[2] - x[0:5].mean(axis=0), atol=1e-12)  # shrunk to half-width 2


@pytest.mark.parametrize("window", [0, -3, 4])
def test_high_pass_refuses_a_window_that_is_not_positive_and_odd(window):
    with pytest.raises(ValueError, match="odd"):
        geometry.high_pass(np.zeros((5, 2)), window)


def test_difference_matrix_is_numpys_diff():
    x = np.random.default_rng(2).normal(size=12)
    for k in range(4):
        d = geometry.difference_matrix(12, k)
        assert d.shape == (12 - k, 12)
        np.testing.assert_allclose(d @ x, np.diff(x, k), atol=1e-12)
    assert geometry.difference_coefficients(3) == [-1.0, 3.0, -3.0, 1.0]
    with pytest.raises(ValueError, match="k < n"):
        geometry.difference_matrix(3, 3)


@pytest.mark.parametrize("dtype", [np.float64, np.float32, np.int64, np.uint8])
def test_median_is_numpys_bit_for_bit(dtype):
    rng = np.random.default_rng(3)
    for n in [*range(1, 24), 299, 300]:
        values = (rng.standard_normal(n) * 100).astype(dtype) if dtype != np.uint8 else rng.integers(0, 256, n, dtype)
        assert geometry.median(values) == float(np.median(values)), n
        assert geometry.median(values.reshape(1, -1)) == float(np.median(values))


def test_median_is_nan_when_any_value_is_and_refuses_an_empty_array():
    values = np.array([3.0, 1.0, np.nan, 2.0])
    assert np.isnan(geometry.median(values)) and np.isnan(np.median(values))
    with pytest.raises(ValueError, match="empty"):
        geometry.median(np.array([]))


def test_median_imports_nothing():
    import subprocess
    import sys

    code = ("import sys, numpy as np; from pipeline.core.geometry import median; median(np.arange(5.0)); "
            "print('numpy.ma' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
