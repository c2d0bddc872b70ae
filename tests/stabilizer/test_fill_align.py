"""Dense residual alignment of the full-frame fill: a known residual shift recovered and carried on."""

import cv2
import numpy as np
import pytest

from pipeline.stabilizer import fill, fill_align

W, H = 192, 112


@pytest.fixture(scope="module")
def world():
    """A smooth textured grey world larger than the frames (uint8)."""
    rng = np.random.default_rng(3)
    img = cv2.GaussianBlur(rng.normal(0, 1, (H * 2, W * 2)).astype(np.float32), (0, 0), 2.5)
    return ((img - img.min()) / (img.max() - img.min()) * 200 + 20).astype(np.uint8)


def _shifted(image, dx, dy):
    m = np.array([[1.0, 0.0, dx], [0.0, 1.0, dy]])
    return cv2.warpAffine(image, m, image.shape[::-1], flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def test_continue_field_carries_the_nearest_measurement():
    field = np.zeros((2, 20, 30), np.float32)
    field[0, :, 10:] = 3.0
    field[1, :, 10:] = -1.0
    valid = np.zeros((20, 30), bool)
    valid[:, 10:] = True
    out = fill_align.continue_field(field, valid, sigma=1.0)
    assert out.shape == field.shape and out.dtype == np.float32
    assert np.allclose(out[0], 3.0, atol=1e-4) and np.allclose(out[1], -1.0, atol=1e-4)


def test_residual_flow_recovers_a_known_shift_and_continues_it(world):
    current = np.ascontiguousarray(world[:H, :W])
    neighbour = _shifted(current, 2.0, -1.5)  # neighbour(x) = current(x - d): current(x) = neighbour(x + d)
    overlap = np.zeros((H, W), bool)
    overlap[:, 40:] = True  # measured on the right, continued into the left strip
    flow = fill_align.residual_flow(current, neighbour, overlap, feather=4, limit=8)
    assert flow is not None and flow.shape == (2, H, W)
    inner = (slice(20, -20), slice(60, -20))
    assert np.median(flow[0][inner]) == pytest.approx(2.0, abs=0.25)
    assert np.median(flow[1][inner]) == pytest.approx(-1.5, abs=0.25)
    assert np.median(flow[0][:, :30]) == pytest.approx(2.0, abs=0.4)  # carried beyond the overlap


def test_residual_flow_gives_up_on_too_little_overlap_or_a_mismatch(world):
    current = np.ascontiguousarray(world[:H, :W])
    tiny = np.zeros((H, W), bool)
    tiny[:5, :5] = True
    assert fill_align.residual_flow(current, current, tiny, feather=4, limit=8) is None
    far = _shifted(current, 12.0, 0.0)
    assert fill_align.residual_flow(current, far, np.ones((H, W), bool), feather=4, limit=3) is None


def test_a_reduced_flow_reads_back_at_output_pixels():
    r, x0, y0 = 3, 12, 6
    rows, cols = 10, 16
    cx, cy = np.meshgrid(np.arange(cols, dtype=np.float32), np.arange(rows, dtype=np.float32))
    # the field holds its own output position: pixel c of the grid is output x0 + r c + (r - 1) / 2
    field = np.stack([x0 + r * cx + (r - 1) / 2, y0 + r * cy + (r - 1) / 2]).astype(np.float32)
    flow = fill_align.ResidualFlow(field, x0, y0, r)
    xs, ys = np.array([20.0, 31.5, 40.0]), np.array([9.0, 15.25, 30.0])
    # OpenCV's bilinear weights come in 1/32 steps: 3 px per grid pixel, so within 0.1 px
    assert np.allclose(flow.sample(xs, ys), np.stack([xs, ys]), atol=0.1)
    region = flow.over(20, 10, 30, 16)
    assert region.shape == (2, 6, 10)
    assert np.allclose(region[0][0], np.arange(20, 30), atol=0.1) and np.allclose(region[1][:, 0], np.arange(10, 16), atol=0.1)


def test_sampling_through_a_zero_flow_is_the_plain_warp(world):
    plane = np.ascontiguousarray(world[:H, :W])
    m = np.array([[1.0, 0.0, -3.5], [0.0, 1.0, 2.0]])
    zero = np.zeros((2, 40, 50), np.float32)
    plain = cv2.warpAffine(plane, m, (50, 40), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    assert np.abs(fill_align.sample_through(plane, m, zero, (40, 50)).astype(int) - plain.astype(int)).max() <= 1
    one = zero.copy()
    one[0] = 1.0  # one pixel to the right in the region
    moved = fill_align.sample_through(plane, m, one, (40, 50))
    assert np.abs(moved[:, :-1].astype(int) - plain[:, 1:].astype(int)).max() <= 1


def test_the_fill_follows_what_the_global_map_misplaces(world):
    # The neighbour's content sits 3 px right of where its (global) map puts it, as a nearer
    # layer would: aligned, the filled border matches the truth; placed by the map alone, not.
    target, cam, neighbour_cam = (60, 40), (72, 40), (40, 40)
    truth = np.ascontiguousarray(world[target[1]:target[1] + H, target[0]:target[0] + W])
    current = np.ascontiguousarray(world[cam[1]:cam[1] + H, cam[0]:cam[0] + W])
    seen = np.ascontiguousarray(world[neighbour_cam[1]:neighbour_cam[1] + H, neighbour_cam[0] - 3:neighbour_cam[0] - 3 + W])
    planes = {name: cv2.cvtColor(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR), cv2.COLOR_BGR2YUV_I420)
              for name, img in (("current", current), ("seen", seen), ("truth", truth))}
    to_out = lambda c: np.array([[1.0, 0, c[0] - target[0]], [0, 1.0, c[1] - target[1]]])  # noqa: E731
    sources = [fill.Source(planes["seen"], to_out(neighbour_cam))]
    errors = {}
    for align in (False, True):
        out, filled, _ = fill.fill_frame(planes["current"], to_out(cam), sources, align=align)
        strip = filled > 0.99
        errors[align] = float(np.abs(out[:H].astype(float) - planes["truth"][:H].astype(float))[strip].mean())
    assert errors[True] < 1.5 and errors[False] > 5.0
