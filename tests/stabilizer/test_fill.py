"""Full-frame fill: a known world seen through moving windows, filled back exactly."""

import cv2
import numpy as np
import pytest

from pipeline.core import video_io
from pipeline.stabilizer import fill

W, H = 160, 96


@pytest.fixture(scope="module")
def world():
    """A smooth textured world larger than the frames (uint8 BGR)."""
    rng = np.random.default_rng(0)
    noise = rng.normal(0, 1, (H * 2, W * 2, 3)).astype(np.float32)
    img = cv2.GaussianBlur(noise, (0, 0), 3)
    img = (img - img.min()) / (img.max() - img.min()) * 200 + 20
    return img.astype(np.uint8)


def _view(world, x, y):
    return np.ascontiguousarray(world[y:y + H, x:x + W])


def _i420(bgr):
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV_I420)


def _shift(dx, dy):
    return np.array([[1.0, 0, dx], [0, 1.0, dy]])


@pytest.mark.parametrize("layout", ["i420", "444"])
def test_the_border_is_filled_with_the_true_world(world, layout):
    # the camera sits at (40, 30); the output wants the view from (52, 38): frame i leaves
    # a 12 px column and an 8 px band uncovered, which its neighbours saw
    cams = {0: (40, 30), -1: (60, 44), 1: (58, 30), -2: (36, 46)}
    target = (52, 38)

    def planes(bgr):
        return _i420(bgr) if layout == "i420" else np.ascontiguousarray(bgr.transpose(2, 0, 1))

    frames = {k: planes(_view(world, *c)) for k, c in cams.items()}
    sources = [fill.Source(frames[k], _shift(cams[k][0] - target[0], cams[k][1] - target[1])) for k in (-1, 1, -2)]
    current = _shift(cams[0][0] - target[0], cams[0][1] - target[1])
    out, filled, stats = fill.fill_frame(frames[0], current, sources)
    truth = planes(_view(world, *target))
    assert out.shape == truth.shape and out.dtype == truth.dtype
    assert np.abs(out.astype(int) - truth.astype(int)).max() <= 1  # integer shifts: exact up to rounding
    assert stats.interpolated == 0 and 2 <= stats.sources <= 4
    uncovered = np.zeros((H, W), bool)
    uncovered[:, W - 12:] = True
    uncovered[H - 8:] = True
    assert np.all(filled[uncovered] == 1) and np.all(filled[:H - 8 - 10, :W - 12 - 10] == 0)
    assert stats.filled == pytest.approx(filled.mean())


def test_what_no_neighbour_saw_is_interpolated_never_black(world):
    frame = _i420(_view(world, 40, 30))
    out, filled, stats = fill.fill_frame(frame, _shift(14, -10))  # no neighbours at all
    y = out[:H]
    assert stats.interpolated > 0.05 and stats.sources == 1
    band = y[:, :10].astype(float)
    assert band.min() > 15  # the world's darkest is 20: no black
    # the interpolated band continues the frame's edge colours, smoothly
    assert np.abs(np.diff(band, axis=1)).mean() < 3


def test_a_frame_that_covers_everything_is_the_plain_warp(world):
    from pipeline.stabilizer import warp

    frame = _i420(_view(world, 40, 30))
    out, filled, stats = fill.fill_frame(frame, np.eye(3)[:2])
    assert np.array_equal(out[:H, 20:-20], warp.warp_planes(frame, np.eye(3)[:2])[:H, 20:-20])
    assert filled[20:-20, 20:-20].max() == 0 and stats.interpolated == 0


def test_the_seam_is_a_cross_fade_not_a_step():
    m = _shift(10, 0)  # the frame starts at x = 10 in the output
    w = fill.edge_weight(m, W, H, (0, 40, 40, 41), feather=8)[0]
    assert w[:10].max() == 0 and w[-1] == 1
    assert np.all(np.diff(w) >= 0) and 0 < w[12] < 1


def test_neighbour_order_and_chains():
    assert fill.neighbour_order((1, 2))[:4] == [-1, 1, -2, 2]
    pairs = [np.array([[1.0, 0, 2], [0, 1, 0], [0, 0, 1]]) for _ in range(5)]  # +2 px per frame
    assert fill.chain_matrix(pairs, 3, 1)[0, 2] == pytest.approx(4)
    assert fill.chain_matrix(pairs, 1, 3)[0, 2] == pytest.approx(-4)


def test_push_pull_keeps_known_values_and_fills_the_rest():
    values = np.full((32, 32), 100, np.float32)
    weight = np.ones((32, 32), np.float32)
    weight[:, :8] = 0
    values[:, :8] = 0
    out = fill.push_pull(values, weight)
    assert np.allclose(out[:, 8:], 100) and np.allclose(out[:, :8], 100, atol=1)


def test_stabilize_full_frame_end_to_end(shaky_video, tmp_path):
    from pipeline.stabilizer import stabilize_video

    path, _ = shaky_video
    out = tmp_path / "full.mp4"
    result = stabilize_video(path, out, fill_mode="neighbours", lookahead=1.0)
    summary = result.summary()
    assert summary["crop"] == 1.0 and summary["fill"] == "neighbours"
    assert 0 < summary["filled_fraction"] < 0.25 and len(result.fill_stats) == result.n_frames
    frames = list(video_io.iter_frames(out))
    assert len(frames) == result.n_frames
    edges = np.concatenate([f[:, :3].reshape(-1, 3) for f in frames] + [f[:3].reshape(-1, 3) for f in frames])
    assert np.percentile(edges.max(axis=1), 1) > 8  # no black border
    # the recording draws the filled pixels over the output frames
    from pipeline.reporting.recording import read_recording, record_stabilization

    rrd = tmp_path / "full.rrd"
    record_stabilization(rrd, result, path, out)
    counts = read_recording(rrd)
    assert counts["video/output/filled"] == counts["video/output"] == result.n_frames


def test_the_fast_fill_places_neighbours_by_the_global_motion_alone(shaky_video, tmp_path, monkeypatch):
    from pipeline.stabilizer import fill_align, stabilize_video

    def no_flow(*args, **kwargs):
        raise AssertionError("the fast fill measured a residual flow")

    monkeypatch.setattr(fill_align, "residual_flow", no_flow)
    result = stabilize_video(shaky_video[0], tmp_path / "fast.mp4", fill_mode="neighbours-fast", lookahead=1.0)
    assert result.summary()["crop"] == 1.0 and result.summary()["fill"] == "neighbours-fast"
    assert 0 < result.summary()["filled_fraction"] < 0.25


def test_an_unknown_fill_is_one_clear_error(shaky_video, tmp_path):
    from pipeline.core.errors import SynthstabError
    from pipeline.stabilizer import stabilize_video

    with pytest.raises(SynthstabError, match="unknown fill 'mirror'"):
        stabilize_video(shaky_video[0], tmp_path / "o.mp4", fill_mode="mirror")
    assert not (tmp_path / "o.mp4").exists()


def test_the_catalogue_method_ours_full_runs_full_frame(shaky_video, tmp_path):
    from pipeline.core import catalogue
    from pipeline.evaluation import runner

    run = runner.run_method("ours-full", catalogue.METHODS["ours-full"], shaky_video[0], tmp_path)
    assert not run.error and run.result.fill == "neighbours" and run.result.summary()["crop"] == 1.0


def test_ten_bit_planes_are_filled_like_eight_bit(world):
    # 10-bit video rides in uint16 planes: the same fill, at four times the scale
    cams = {0: (40, 30), -1: (60, 44), 1: (58, 30)}
    target = (52, 38)
    frames = {k: _i420(_view(world, *c)) for k, c in cams.items()}
    maps = {k: _shift(c[0] - target[0], c[1] - target[1]) for k, c in cams.items()}
    out8, filled8, stats8 = fill.fill_frame(frames[0], maps[0], [fill.Source(frames[k], maps[k]) for k in (-1, 1)])
    deep = {k: f.astype(np.uint16) * 4 for k, f in frames.items()}
    out16, filled16, stats16 = fill.fill_frame(deep[0], maps[0], [fill.Source(deep[k], maps[k]) for k in (-1, 1)])
    assert out16.dtype == np.uint16 and np.array_equal(filled16, filled8)
    assert np.abs(out16.astype(int) - out8.astype(int) * 4).max() <= 4  # 8-bit rounding, scaled
    assert stats16.sources == stats8.sources and stats16.filled == stats8.filled
