"""The per-row warp of pipeline.stabilizer.rs_warp."""

import cv2
import numpy as np
import pytest

from pipeline.core import motion
from pipeline.stabilizer import rs_warp, warp

W, H = 160, 96


def _frame(seed=0, h=H, w=W, channels=3):
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.uniform(0, 255, (h, w, channels)).astype(np.float32), (0, 0), 2.0)
    return cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def _shifts(shift_of_row, rows):
    """(K, 2, 3) translations by ``shift_of_row(y)`` px in x at sample ``rows``."""
    m = np.tile(np.array([[1.0, 0, 0], [0, 1.0, 0]]), (len(rows), 1, 1))
    m[:, 0, 2] = shift_of_row(rows)
    return m


def test_identity_returns_the_frame():
    frame = _frame()
    rows = rs_warp.sample_rows(H, 6)
    ident = np.tile(np.array([[1.0, 0, 0], [0, 1.0, 0]]), (len(rows), 1, 1))
    out = rs_warp.warp_frame_rolling(frame, ident, rows)
    assert out.shape == frame.shape and out.dtype == np.uint8
    np.testing.assert_array_equal(out, frame)


def test_a_per_row_shift_is_undone():
    """Rows shifted by a smooth row-dependent amount come back with the opposite correction."""
    frame = _frame(1)
    shift = lambda y: 2.0 * np.sin(np.asarray(y) / H * np.pi) + 1.0  # noqa: E731
    ys, xs = np.mgrid[0:H, 0:W].astype(np.float32)
    sheared = cv2.remap(frame, xs - shift(ys).astype(np.float32), ys, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    rows = rs_warp.sample_rows(H, 24)
    fixed = rs_warp.warp_frame_rolling(sheared, _shifts(lambda y: -shift(y), rows), rows, step=4)
    inner = (slice(4, -4), slice(8, -8))
    err_fixed = np.abs(fixed[inner].astype(float) - frame[inner]).mean()
    err_before = np.abs(sheared[inner].astype(float) - frame[inner]).mean()
    assert err_fixed < 0.15 * err_before
    assert err_fixed < 3.0


def test_backward_points_invert_the_per_row_map():
    rows = rs_warp.sample_rows(H, 5)
    rng = np.random.default_rng(2)
    params = np.column_stack([rng.normal(0, 0.01, 5), rng.normal(0, 0.01, 5), rng.normal(0, 0.005, 5),
                              1 + rng.normal(0, 0.005, 5)])
    mats = motion.params_to_matrix(params, W, H)
    p = np.column_stack([rng.uniform(0, W - 1, 50), rng.uniform(0, H - 1, 50)])
    a = rs_warp.matrices_at_rows(mats, rows, p[:, 1])
    q = np.einsum("nij,nj->ni", a[:, :, :2], p) + a[:, :, 2]
    np.testing.assert_allclose(rs_warp.backward_points(q, mats, rows, steps=6), p, atol=1e-6)


def test_coarse_maps_match_exact_ones():
    rows = rs_warp.sample_rows(H, 7)
    mats = _shifts(lambda y: 2.0 * np.sin(y / H * np.pi) - 1.0, rows)  # a rolling shutter's smooth offsets
    mx, my = rs_warp.plane_maps(mats, rows, W, H, step=8)
    ex, ey = rs_warp.plane_maps(mats, rows, W, H, step=1)
    assert mx.shape == (H, W) and mx.dtype == np.float32
    # exact on the nodes and away from the sample rows; a cell across a sample row's kink is
    # off by a few hundredths (2 px of curvature over 96 rows: more than a real readout's)
    assert np.abs(mx - ex).max() < 0.08 and np.abs(my - ey).max() < 0.08
    assert np.abs(mx - ex).mean() < 0.02


def test_i420_matches_bgr_warp_for_one_similarity():
    """With the same matrix on every row the I420 warp is warp.warp_yuv420's (up to rounding)."""
    bgr = _frame(3)
    i420 = cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV_I420)
    m = motion.params_to_matrix(np.array([0.01, -0.02, 0.01, 1.02]), W, H)
    rows = rs_warp.sample_rows(H, 4)
    out = rs_warp.warp_planes_rolling(i420, np.repeat(m[None], len(rows), 0), rows)
    ref = warp.warp_yuv420(i420, m)
    assert out.shape == i420.shape and out.dtype == np.uint8
    assert np.abs(out.astype(int) - ref).max() <= 2
    planes = np.stack([bgr[..., k] for k in range(3)])
    out444 = rs_warp.warp_planes_rolling(planes, np.repeat(m[None], len(rows), 0), rows)
    assert out444.shape == planes.shape
    assert np.abs(out444.astype(int) - warp.warp_planes(planes, m)).max() <= 2


def test_rectifying_corrections_compose_delta_and_rectification():
    delta = np.array([0.01, 0.0, 0.0, 0.0])
    rows = np.zeros((3, 4))
    rows[:, 0] = [-0.002, 0.0, 0.002]
    ref = np.zeros(4)
    mats = rs_warp.rectifying_corrections(delta, rows, ref, W, H, crop=1.0)
    L = motion.reference_length(W, H)
    np.testing.assert_allclose(mats[:, 0, 2], (0.01 - rows[:, 0]) * L)
    zoomed = rs_warp.rectifying_corrections(delta, rows, ref, W, H, crop=0.8)
    assert zoomed[0, 0, 0] == pytest.approx(1 / 0.8)


def test_rejects_bad_input():
    rows = rs_warp.sample_rows(H, 4)
    with pytest.raises(ValueError):
        rs_warp.warp_planes_rolling(np.zeros((5, H, W), np.uint8), _shifts(lambda y: 0 * y, rows), rows)
    with pytest.raises(ValueError):
        rs_warp.backward_points(np.zeros((1, 2)), _shifts(lambda y: 0 * y, rows), rows[::-1])


def test_rectification_margin_bounds_the_rows_offsets():
    from pipeline.estimation.rolling_shutter import ShutterPath

    times = np.arange(0, 12, 1 / 12)
    values = np.zeros((len(times), 4))
    L = motion.reference_length(W, H)
    values[:, 0] = 3.0 * np.sin(2 * np.pi * times / 3) / L          # 3 px at 10 Hz (30 fps)
    path = ShutterPath(times, values, 0.9, H)
    margin = rs_warp.rectification_margin(path, 10, W, H)
    rows = rs_warp.sample_rows(H)
    worst = max(np.abs(path.at(path.mid_exposure(i))[0, 0] - path.at(path.row_times(i, rows, H))[:, 0]).max() * L
                for i in range(10))
    assert margin == pytest.approx(worst, rel=1e-6)                  # pure translation: the corners move as much
    assert rs_warp.rectification_margin(ShutterPath(times, values, 0.0, H), 10, W, H) == 0.0
