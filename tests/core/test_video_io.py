"""Tests of pipeline.core.video_io: probe, streaming decode, rotation, atomic H.264 writer, audio."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np
import pytest

from pipeline.core.errors import VideoError
from pipeline.core.video_io import VideoWriter, count_frames, frame_size_even, iter_frames, probe_video, same_file


def ffmpeg(*args: str) -> None:
    if shutil.which("ffmpeg") is None:
        pytest.skip("the ffmpeg CLI is needed to make this test's clip")
    subprocess.run(["ffmpeg", "-hide_banner", "-loglevel", "error", "-y", *args], check=True)


def pattern(i: int, width: int = 160, height: int = 90) -> np.ndarray:
    """A smooth moving pattern (gradients + a moving square) that H.264 codes well."""
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    image = np.empty((height, width, 3), np.uint8)
    image[..., 0] = 128 + 100 * np.sin((x + 3 * i) / 17.0)
    image[..., 1] = 128 + 100 * np.cos((y - 2 * i) / 13.0)
    image[..., 2] = (x + y + 4 * i) % 256 * 0.5
    image[20:40, 10 + 4 * i:30 + 4 * i] = (250, 250, 250)
    return image


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float(10 * np.log10(255.0**2 / max(mse, 1e-12)))


def write_clip(path: Path, n: int = 20, fps=24, width: int = 160, height: int = 90, **kw) -> Path:
    with VideoWriter(path, fps=fps, width=width, height=height, **kw) as writer:
        for i in range(n):
            writer.write(pattern(i, width, height))
    return path


# -- round trip ------------------------------------------------------------------------------

@pytest.mark.parametrize("fps", [24, Fraction(30000, 1001)])
@pytest.mark.parametrize("ext", [".mp4", ".mkv"])
def test_round_trip(tmp_path, fps, ext):
    path = write_clip(tmp_path / f"clip{ext}", n=20, fps=fps)
    assert os.listdir(tmp_path) == [path.name]  # no temporary file left behind
    info = probe_video(path)
    assert (info.width, info.height) == (160, 90)
    assert info.fps_fraction == Fraction(fps)
    assert info.fps == pytest.approx(float(fps))
    assert info.codec == "h264" and info.pix_fmt == "yuv420p"
    assert info.rotation == 0 and not info.has_audio
    assert info.duration_s == pytest.approx(20 / float(fps), abs=0.05)
    frames = list(iter_frames(path))
    assert len(frames) == 20 == count_frames(path)
    for i, frame in enumerate(frames):
        assert frame.dtype == np.uint8 and frame.shape == (90, 160, 3)
        assert frame.flags["C_CONTIGUOUS"]
        assert psnr(frame, pattern(i)) > 30


def test_max_frames_and_float_fps(tmp_path):
    path = write_clip(tmp_path / "clip.mp4", n=10, fps=12.5)
    assert probe_video(path).fps_fraction == Fraction(25, 2)
    assert len(list(iter_frames(path, max_frames=3))) == 3
    assert list(iter_frames(path, max_frames=0)) == []
    with pytest.raises(ValueError):
        iter_frames(path, max_frames=-1)


@pytest.mark.parametrize("ext", [".mov", ".avi"])
def test_other_containers(tmp_path, ext):
    path = write_clip(tmp_path / f"clip{ext}", n=8, fps=25)
    assert probe_video(path).fps_fraction == 25
    assert count_frames(path) == 8


def test_odd_size_is_kept_exactly(tmp_path):
    # Was padded to 322x182 (yuv420p needs even sizes); the README promises "same size".
    assert frame_size_even(321, 181) == (322, 182)
    assert frame_size_even(320, 180) == (320, 180)
    path = write_clip(tmp_path / "odd.mp4", n=5, width=321, height=181)
    info = probe_video(path)
    assert (info.width, info.height) == (321, 181) and info.pix_fmt == "yuv444p"
    for i, frame in enumerate(iter_frames(path)):
        assert frame.shape == (181, 321, 3)
        assert psnr(frame, pattern(i, 321, 181)) > 30
    even = write_clip(tmp_path / "even.mp4", n=2, width=320, height=180)
    assert probe_video(even).pix_fmt == "yuv420p"  # even sizes stay 4:2:0, the playable default


def test_write_checks_shape_and_dtype(tmp_path):
    out = tmp_path / "out.mp4"
    with pytest.raises(ValueError, match="shape"):
        with VideoWriter(out, fps=10, width=32, height=16) as writer:
            writer.write(np.zeros((16, 32, 3), np.float32))
    with pytest.raises(ValueError, match="shape"):
        with VideoWriter(out, fps=10, width=32, height=16) as writer:
            writer.write(np.zeros((32, 16, 3), np.uint8))
    assert os.listdir(tmp_path) == []


def test_close_without_frames_leaves_nothing(tmp_path):
    writer = VideoWriter(tmp_path / "empty.mp4", fps=10, width=32, height=16)
    with pytest.raises(ValueError, match="no frames"):
        writer.close()
    assert os.listdir(tmp_path) == []


# -- atomic output ---------------------------------------------------------------------------

def test_exception_inside_with_leaves_no_output_and_no_temp(tmp_path):
    out = tmp_path / "out.mp4"
    with pytest.raises(RuntimeError, match="boom"):
        with VideoWriter(out, fps=10, width=32, height=16) as writer:
            writer.write(np.zeros((16, 32, 3), np.uint8))
            assert any(".out.partial-" in name for name in os.listdir(tmp_path))
            raise RuntimeError("boom")
    assert os.listdir(tmp_path) == []


def test_exception_keeps_existing_output_untouched(tmp_path):
    out = tmp_path / "out.mp4"
    out.write_bytes(b"previous result")
    with pytest.raises(RuntimeError):
        with VideoWriter(out, fps=10, width=32, height=16) as writer:
            writer.write(np.zeros((16, 32, 3), np.uint8))
            raise RuntimeError("boom")
    assert out.read_bytes() == b"previous result"
    assert os.listdir(tmp_path) == ["out.mp4"]
    write_clip(out, n=3)  # a clean close replaces it
    assert count_frames(out) == 3


def test_same_file(tmp_path):
    a = write_clip(tmp_path / "a.mp4", n=2)
    os.link(a, tmp_path / "hard.mp4")
    assert same_file(a, tmp_path / "hard.mp4")
    assert same_file(a, tmp_path / "." / "a.mp4")
    assert not same_file(a, tmp_path / "b.mp4")


# -- audio -----------------------------------------------------------------------------------

def audio_seconds(path: Path) -> tuple[str, float]:
    with av.open(str(path)) as container:
        stream = container.streams.audio[0]
        samples = sum(frame.samples for frame in container.decode(stream))
        return stream.codec_context.name, samples / stream.codec_context.sample_rate


@pytest.mark.parametrize(("audio_codec", "src_ext", "out_ext", "expected_codec"), [
    ("aac", ".mp4", ".mp4", "aac"),  # remuxed as is
    ("aac", ".mp4", ".mkv", "aac"),  # remuxed into another container
    ("pcm_alaw", ".mkv", ".mp4", "aac"),  # mp4 cannot hold A-law: transcoded to AAC
])
def test_audio_is_copied(tmp_path, audio_codec, src_ext, out_ext, expected_codec):
    src = tmp_path / f"src{src_ext}"
    ffmpeg("-f", "lavfi", "-i", "testsrc=size=160x90:rate=25:duration=2",
           "-f", "lavfi", "-i", "sine=frequency=440:sample_rate=44100:duration=2",
           "-c:v", "libx264", "-pix_fmt", "yuv420p", "-c:a", audio_codec, str(src))
    assert probe_video(src).has_audio
    out = tmp_path / f"out{out_ext}"
    with VideoWriter(out, fps=25, width=160, height=90, audio_from=src) as writer:
        for frame in iter_frames(src, max_frames=25):  # 1 s of the 2 s source
            writer.write(frame)
    assert probe_video(out).has_audio
    codec, seconds = audio_seconds(out)
    assert codec == expected_codec
    assert seconds == pytest.approx(1.0, abs=0.1)  # trimmed to the video's duration
    assert count_frames(out) == 25


def test_audio_from_a_file_without_audio(tmp_path):
    src = write_clip(tmp_path / "silent.mp4", n=4)
    out = write_clip(tmp_path / "out.mp4", n=4, audio_from=src)
    assert not probe_video(out).has_audio


# -- rotation --------------------------------------------------------------------------------

def tag_rotation(src: Path, dst: Path, degrees: int) -> None:
    """Copy ``src`` with a display-matrix rotation, with whichever flag this ffmpeg has."""
    try:
        ffmpeg("-display_rotation", str(degrees), "-i", str(src), "-c", "copy", str(dst))
    except subprocess.CalledProcessError:  # ffmpeg < 6: the legacy rotate tag
        ffmpeg("-i", str(src), "-c", "copy", "-metadata:s:v", f"rotate={degrees}", str(dst))


def displaymatrix_rotation(path: Path) -> int:
    out = subprocess.run(["ffprobe", "-v", "error", "-select_streams", "v:0", "-show_streams",
                          "-of", "json", str(path)], check=True, capture_output=True, text=True)
    side = json.loads(out.stdout)["streams"][0].get("side_data_list", [])
    return next(int(s["rotation"]) for s in side if "rotation" in s) % 360


@pytest.mark.parametrize("degrees", [90, 270])
def test_rotation_metadata_is_applied_like_ffmpeg_autorotate(tmp_path, degrees):
    stored = np.zeros((90, 160, 3), np.uint8)
    stored[:20, :30] = (0, 0, 255)  # red marker in the stored top-left corner
    base = tmp_path / "base.mp4"
    with VideoWriter(base, fps=10, width=160, height=90) as writer:
        for _ in range(3):
            writer.write(stored)
    rotated = tmp_path / "rotated.mp4"
    tag_rotation(base, rotated, degrees)

    info = probe_video(rotated)
    assert info.rotation == displaymatrix_rotation(rotated)  # ffprobe's (counter-clockwise) angle
    assert info.rotation in (90, 270)
    assert (info.width, info.height) == (90, 160)
    frames = list(iter_frames(rotated))
    assert len(frames) == 3
    frame = frames[0]
    assert frame.shape == (160, 90, 3) and frame.flags["C_CONTIGUOUS"]
    # Undoing a counter-clockwise display angle: the marker moves to the bottom-left (90)
    # or the top-right (270) corner.
    corner = frame[-20:, :20] if info.rotation == 90 else frame[:20, -20:]
    assert corner[..., 2].mean() > 200 and corner[..., :2].mean() < 40
    # And it is exactly what ffmpeg itself shows (its autorotate is on by default).
    ffmpeg("-i", str(rotated), "-frames:v", "1", str(tmp_path / "ffmpeg.png"))
    reference = cv2.imread(str(tmp_path / "ffmpeg.png"))
    assert reference.shape == frame.shape
    assert np.abs(reference.astype(int) - frame).mean() < 2


# -- bad input -------------------------------------------------------------------------------

@pytest.fixture
def bad_inputs(tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("not a video\n" * 500)
    disguised = tmp_path / "notes.mp4"
    disguised.write_text("not a video either\n")
    audio_only = tmp_path / "tone.m4a"
    ffmpeg("-f", "lavfi", "-i", "sine=duration=0.5", "-c:a", "aac", str(audio_only))
    folder = tmp_path / "folder.mp4"
    folder.mkdir()
    return {"missing": tmp_path / "missing.mp4", "text": text, "disguised": disguised,
            "audio only": audio_only, "directory": folder}


@pytest.mark.parametrize("reader", [probe_video, iter_frames, count_frames])
def test_bad_inputs_raise_video_error(bad_inputs, reader):
    expected = {"missing": "not found", "text": "not a video file", "disguised": "not a readable video",
                "audio only": "has no video stream", "directory": "is a directory"}
    for kind, path in bad_inputs.items():
        with pytest.raises(VideoError, match=expected[kind]) as err:
            reader(path)  # iter_frames opens (and fails) before the first next()
        message = str(err.value)
        assert path.name in message and "\n" not in message, kind


@pytest.mark.parametrize("where", ["under a file", "missing dir", "a directory"])
def test_unwritable_output_raises_video_error(tmp_path, where):
    (tmp_path / "file").write_text("x")
    target = {"under a file": tmp_path / "file" / "out.mp4",
              "missing dir": tmp_path / "nope" / "out.mp4",
              "a directory": tmp_path}[where]
    with pytest.raises(VideoError, match="cannot write") as err:
        VideoWriter(target, fps=10, width=32, height=16)
    assert "\n" not in str(err.value)
    with pytest.raises(VideoError, match="not found"):
        VideoWriter(tmp_path / "out.mp4", fps=10, width=32, height=16, audio_from=tmp_path / "nope.mp4")
    assert sorted(os.listdir(tmp_path)) == ["file"]


# -- damaged files ---------------------------------------------------------------------------

def truncated(path: Path, fraction: float) -> Path:
    data = path.read_bytes()
    out = path.with_name(f"cut{fraction}{path.suffix}")
    out.write_bytes(data[: int(len(data) * fraction)])
    return out


def test_truncated_mkv_yields_the_frames_before_the_cut(tmp_path):
    full = write_clip(tmp_path / "full.mkv", n=40)
    cut = truncated(full, 0.5)
    frames = list(iter_frames(cut))  # must not raise
    assert 0 < len(frames) < 40
    assert count_frames(cut) == len(frames)
    assert psnr(frames[0], pattern(0)) > 30
    with pytest.raises(VideoError):  # a stub with no decodable frame
        list(iter_frames(truncated(full, 0.02)))


def test_truncated_mp4_without_moov_raises_video_error(tmp_path):
    cut = truncated(write_clip(tmp_path / "full.mp4", n=40), 0.5)
    for reader in (probe_video, iter_frames, count_frames):
        with pytest.raises(VideoError, match="cut0.5.mp4"):
            reader(cut)


# -- real clips ------------------------------------------------------------------------------

def real_clip(folder: Path, name: str) -> Path:
    """A clip of the real-clip folder (the ``real_videos`` fixture); the test skips without it."""
    path = folder / name
    if not path.is_file():
        pytest.skip(f"real clip {name} not in the real-clip folder {folder}")
    return path


def test_real_avi_whose_header_overstates_its_frames(real_videos):
    path = real_clip(real_videos, "05_seattle_waterfront_street_sample.avi")
    info = probe_video(path)
    assert info.frame_count == 449  # what the AVI header claims
    assert (info.width, info.height) == (640, 360) and info.fps_fraction == 30
    decoded = count_frames(path)
    assert decoded == sum(1 for _ in iter_frames(path)) == 447


def test_real_portrait_clip(real_videos):
    path = real_clip(real_videos, "13_rain_mist_mountain_road_walk_vertical.mp4")
    info = probe_video(path)
    assert (info.width, info.height) == (478, 850)
    assert info.has_audio
    frame = next(iter_frames(path, max_frames=1))
    assert frame.shape == (850, 478, 3) and frame.flags["C_CONTIGUOUS"]


def test_colours_are_tagged_so_ffmpeg_decodes_what_we_do(tmp_path):
    image = np.zeros((64, 96, 3), np.uint8)
    image[:, :32], image[:, 32:64], image[:, 64:] = (0, 0, 255), (255, 60, 0), (40, 200, 90)
    path = tmp_path / "colours.mp4"
    with VideoWriter(path, fps=10, width=96, height=64) as writer:
        for _ in range(3):
            writer.write(image)
    with av.open(str(path)) as container:
        context = container.streams.video[0].codec_context
        assert (context.colorspace, context.color_primaries, context.color_trc) == (1, 1, 1)  # bt709
    ours = next(iter_frames(path))
    assert np.abs(ours.astype(int) - image)[:, [8, 24, 40, 56, 72, 88]].max() < 10
    ffmpeg("-i", str(path), "-frames:v", "1", str(tmp_path / "ffmpeg.png"))
    theirs = cv2.imread(str(tmp_path / "ffmpeg.png"))
    assert np.abs(theirs.astype(int) - ours).mean() < 2


def test_the_frame_clock_median_is_numpys():
    from collections import deque

    from pipeline.core.video_io.reader import _median

    rng = np.random.default_rng(3)
    for n in range(1, 32):
        steps = deque(rng.normal(1 / 30, 1e-3, n).tolist(), maxlen=31)
        assert _median(steps) == float(np.median(steps))
