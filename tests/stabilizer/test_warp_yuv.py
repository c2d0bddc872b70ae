"""Pass 2 on YUV planes: same warp as the BGR path, chosen only for BT.709 yuv420p input."""

import av
import cv2
import numpy as np
import pytest

from pipeline import stabilizer as stabilize
from pipeline.core import motion, video_io
from pipeline.evaluation.sample import make_shaky_frames, write_shaky_clip
from pipeline.stabilizer import warp


def _smooth_image(h, w):
    clip = make_shaky_frames(width=w, height=h, n_frames=1, seed=2)
    return cv2.GaussianBlur(clip.frames[0], (0, 0), 1.5)


def test_chroma_matrix_of_a_translation_is_half_of_it():
    m = np.array([[1.0, 0.0, 6.0], [0.0, 1.0, -4.0]])
    np.testing.assert_allclose(warp.chroma_matrix(m), [[1, 0, 3], [0, 1, -2]])


@pytest.mark.parametrize("size", [(96, 160), (270, 480)])  # 270: chroma planes do not fill whole rows
def test_warping_planes_matches_warping_bgr(size):
    h, w = size
    bgr = _smooth_image(h, w)
    m = motion.params_to_matrix(np.array([0.01, -0.02, np.deg2rad(1.5), 1.03]), w, h)
    via_planes = warp.warp_yuv420(cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV_I420), m)
    via_bgr = cv2.cvtColor(warp.warp_frame(bgr, m), cv2.COLOR_BGR2YUV_I420)
    diff = np.abs(via_planes.astype(int) - via_bgr.astype(int))
    assert diff[:h].mean() < 0.6 and diff[h:].mean() < 1.0  # rounding + chroma filtering only
    identity = np.array([[1.0, 0, 0], [0, 1.0, 0]])
    frame = cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV_I420)
    assert np.array_equal(warp.warp_yuv420(frame, identity), frame)


def _untagged_clip(path, frames):
    """H.264 with no colour tags (most SD clips): must take the BGR path."""
    with av.open(str(path), "w") as out:
        stream = out.add_stream("libx264", rate=24)
        stream.width, stream.height, stream.pix_fmt = frames[0].shape[1], frames[0].shape[0], "yuv420p"
        # the same bytes on every run (x264's frame threads and macroblock tree are not
        # repeatable; see video_io.trim_video), so the comparison below is too
        stream.options = {"x264-params": "mbtree=0"}
        stream.codec_context.thread_count = 1
        for i, f in enumerate(frames):
            vf = av.VideoFrame.from_ndarray(f, format="bgr24").reformat(format="yuv420p")
            vf.pts = i
            out.mux(stream.encode(vf))
        out.mux(stream.encode(None))


def test_planes_keep_the_input_colour_tags(tmp_path):
    # Every input is warped as its decoded planes; the output carries the input's own colour
    # tags (an untagged clip stays untagged, so players show it as they showed the input).
    tagged = tmp_path / "bt709.mp4"
    clip = write_shaky_clip(tagged, width=320, height=180, n_frames=30, seed=4)
    untagged = tmp_path / "untagged.mp4"
    _untagged_clip(untagged, clip.frames)
    assert video_io.yuv420_passthrough(tagged) and not video_io.yuv420_passthrough(untagged)
    fast = stabilize.stabilize_video(tagged, tmp_path / "fast.mp4")
    slow = stabilize.stabilize_video(untagged, tmp_path / "slow.mp4")
    assert (fast.warp_path, slow.warp_path) == ("yuv420p", "yuv420p")
    assert video_io.probe_video(tmp_path / "fast.mp4").colour.colorspace == 1  # BT.709
    assert video_io.probe_video(tmp_path / "slow.mp4").colour.colorspace == 2  # unspecified, as the input
    a = np.stack(list(video_io.iter_frames(tmp_path / "fast.mp4"))).astype(float)
    b = np.stack(list(video_io.iter_frames(tmp_path / "slow.mp4"))).astype(float)
    assert a.shape == b.shape == (30, 180, 320, 3)
    # Two encodes of the same frames: motion (hence corrections) agree to a fraction of a pixel
    # (where the crop window binds, the planned path follows the estimated raw path, so an
    # estimate's difference between the encodes passes through one to one).
    assert fast.plan.crop == slow.plan.crop
    np.testing.assert_allclose(fast.plan.matrices, slow.plan.matrices, atol=0.5)
    assert 10 * np.log10(255 ** 2 / ((a - b) ** 2).mean()) > 30


def test_yuv_writer_checks_the_layout(tmp_path):
    with video_io.VideoWriter(tmp_path / "y.mp4", fps=24, width=64, height=48) as writer:
        with pytest.raises(ValueError, match="I420"):
            writer.write_yuv420(np.zeros((48, 64), np.uint8))
        writer.write_yuv420(np.full((72, 64), 128, np.uint8))
    assert video_io.count_frames(tmp_path / "y.mp4") == 1
    assert next(video_io.iter_yuv420_frames(tmp_path / "y.mp4")).shape == (72, 64)
