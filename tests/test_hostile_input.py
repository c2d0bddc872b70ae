"""Hostile input to ``synthstab stabilize`` / ``score`` and :mod:`pipeline.core.video_io`.

Every case ends in either a correct result or one line on stderr with a non-zero exit,
never a traceback, a hang or a partial output. Fixtures are tiny clips (64x48, a few
frames) made here with the ffmpeg CLI; cases already covered by ``test_video_io.py`` and
``test_cli.py`` (missing file, text file, one frame from our writer, audio copy,
rotation decode, truncated mp4/mkv) are not repeated.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline.cli import main
from pipeline.core import video_io
from pipeline.core.errors import VideoError
from pipeline.core.video_io import MAX_PIXELS, count_frames, iter_frames, iter_gray_frames, probe_video

pytestmark = pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="the ffmpeg CLI makes the fixtures")

W, H, N = 64, 48, 8
SRC = f"testsrc=size={W}x{H}:rate=10:duration={N / 10}"


def ffmpeg(*args: str) -> None:
    subprocess.run(["ffmpeg", "-hide_banner", "-loglevel", "error", "-nostdin", "-y", *map(str, args)], check=True)


def run_cli(*args, timeout: float = 120):
    proc = subprocess.run([sys.executable, "-m", "pipeline.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, check=False)
    return proc.returncode, proc.stdout, proc.stderr


def assert_one_line_error(code: int, err: str, *needles: str) -> None:
    assert code != 0
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err and lines[0].startswith("synthstab: "), err
    for needle in needles:
        assert needle in lines[0], err


# Pixel formats FFmpeg decodes that must come out as ordinary BGR frames (lossless where
# the codec allows it, so the comparison with the source pattern is tight).
FORMATS = {
    "yuv420p10le.mp4": ["-c:v", "libx264", "-qp", "0", "-pix_fmt", "yuv420p10le"],
    "yuv444p.mp4": ["-c:v", "libx264", "-qp", "0", "-pix_fmt", "yuv444p"],
    "rgb24.mp4": ["-c:v", "libx264rgb", "-qp", "0", "-pix_fmt", "rgb24"],
    "gray.mkv": ["-c:v", "ffv1", "-pix_fmt", "gray"],
    "gray16le.mkv": ["-c:v", "ffv1", "-pix_fmt", "gray16le"],
    "pal8.mkv": ["-c:v", "png", "-pix_fmt", "pal8"],
    "yuyv422.avi": ["-c:v", "rawvideo", "-pix_fmt", "yuyv422"],
    "mpeg4.avi": ["-c:v", "mpeg4", "-q:v", "2"],
}


@pytest.fixture(scope="module")
def clips(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("hostile")
    out: dict[str, Path] = {}
    for name, codec in FORMATS.items():
        out[name] = d / name
        ffmpeg("-f", "lavfi", "-i", SRC, *codec, out[name])
    ref = d / "reference.bgr"  # the source pattern itself, as raw BGR frames
    ffmpeg("-f", "lavfi", "-i", SRC, "-f", "rawvideo", "-pix_fmt", "bgr24", ref)
    out["reference"] = ref
    h264 = ["-c:v", "libx264", "-pix_fmt", "yuv420p"]
    out["base.mp4"] = d / "base.mp4"
    ffmpeg("-f", "lavfi", "-i", SRC, *h264, out["base.mp4"])
    # Variable frame rate: timestamps 0, 0.14, 0.28, 0.3, ... (every third frame late).
    out["vfr.mkv"] = d / "vfr.mkv"
    ffmpeg("-f", "lavfi", "-i", SRC, "-vf", r"setpts='(N+0.4*mod(N\,3))/10/TB'", "-fps_mode", "vfr", *h264,
           out["vfr.mkv"])
    out["rotated.mp4"] = d / "rotated.mp4"
    try:
        ffmpeg("-display_rotation", "90", "-i", out["base.mp4"], "-c", "copy", out["rotated.mp4"])
    except subprocess.CalledProcessError:  # ffmpeg < 6: the legacy tag
        ffmpeg("-i", out["base.mp4"], "-c", "copy", "-metadata:s:v", "rotate=90", out["rotated.mp4"])
    # A stream whose frame size changes half-way (two MPEG-TS segments back to back).
    a, b = d / "a.ts", d / "b.ts"
    ffmpeg("-f", "lavfi", "-i", SRC, *h264, "-f", "mpegts", a)
    ffmpeg("-f", "lavfi", "-i", f"testsrc=size=96x64:rate=10:duration={N / 10}", *h264, "-f", "mpegts", b)
    out["size_change.ts"] = d / "size_change.ts"
    out["size_change.ts"].write_bytes(a.read_bytes() + b.read_bytes())
    # Damaged packets after the first second of a faststart mp4 (index intact, data not).
    long = d / "long.mp4"
    ffmpeg("-f", "lavfi", "-i", f"testsrc=size={W}x{H}:rate=10:duration=3", *h264, "-g", "10",
           "-movflags", "+faststart", long)
    data = bytearray(long.read_bytes())
    rng = np.random.default_rng(0)
    tail = np.arange(len(data) * 2 // 3, len(data), 5)
    for i in tail:
        data[i] = int(rng.integers(256))
    out["damaged.mp4"] = d / "damaged.mp4"
    out["damaged.mp4"].write_bytes(bytes(data))
    out["long.mp4"] = long
    # Inputs that are not (usable) videos.
    out["image.png"] = d / "image.png"
    ffmpeg("-f", "lavfi", "-i", SRC, "-frames:v", "1", out["image.png"])
    out["empty.mp4"] = d / "empty.mp4"
    out["empty.mp4"].write_bytes(b"")
    out["random.mp4"] = d / "random.mp4"
    out["random.mp4"].write_bytes(np.random.default_rng(1).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    out["zero_frames.mp4"] = d / "zero_frames.mp4"
    ffmpeg("-f", "lavfi", "-i", SRC, *h264, "-frames:v", "0", out["zero_frames.mp4"])
    out["one_frame.mkv"] = d / "one_frame.mkv"
    ffmpeg("-f", "lavfi", "-i", SRC, *h264, "-frames:v", "1", out["one_frame.mkv"])
    out["audio_only.m4a"] = d / "audio_only.m4a"
    ffmpeg("-f", "lavfi", "-i", "sine=duration=0.5", "-c:a", "aac", out["audio_only.m4a"])
    # Just above the limit: 7696 x 4320 (one flat frame encodes in well under a second).
    out["huge.mp4"] = d / "huge.mp4"
    ffmpeg("-f", "lavfi", "-i", "color=c=gray:s=7696x4320:r=1", "-frames:v", "1", "-c:v", "libx264",
           "-preset", "ultrafast", out["huge.mp4"])
    out["fifo.mp4"] = d / "fifo.mp4"
    os.mkfifo(out["fifo.mp4"])
    return out


def reference_frames(clips) -> np.ndarray:
    return np.fromfile(clips["reference"], np.uint8).reshape(N, H, W, 3)


# -- unusual pixel formats: converted, and correct ------------------------------------------

@pytest.mark.parametrize("name", sorted(FORMATS))
def test_pixel_formats_decode_to_bgr(clips, name):
    path = clips[name]
    info = probe_video(path)
    assert (info.width, info.height) == (W, H)
    frames = list(iter_frames(path))
    assert len(frames) == N == count_frames(path)
    grays = list(iter_gray_frames(path, max_side=32))
    assert len(grays) == N and all(g.shape == (24, 32) and g.dtype == np.uint8 for g in grays)
    ref = reference_frames(clips)
    for frame, want in zip(frames, ref):
        assert frame.dtype == np.uint8 and frame.shape == (H, W, 3) and frame.flags["C_CONTIGUOUS"]
        if name.startswith("gray"):  # luma only: compare brightness, and B == G == R
            got_y, want_y = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY), cv2.cvtColor(want, cv2.COLOR_BGR2GRAY)
            assert np.abs(got_y.astype(int) - want_y).mean() < 4, name
            assert np.abs(frame[..., 0].astype(int) - frame[..., 2]).max() <= 1
        else:  # right colours away from edges; chroma subsampling blurs testsrc's sharp edges
            diff = np.abs(frame.astype(int) - want)
            assert np.median(diff) <= 3 and diff.mean() < 16, name


@pytest.mark.parametrize("name", ["yuv420p10le.mp4", "gray.mkv", "rgb24.mp4", "pal8.mkv", "vfr.mkv",
                                  "rotated.mp4", "size_change.ts"])
def test_stabilize_unusual_inputs(clips, name, tmp_path, capsys):
    src = clips[name]
    before = src.read_bytes()
    out = tmp_path / "stable.mp4"
    assert main(["stabilize", str(src), "-o", str(out), "-q", "--crop", "0.9"]) == 0, capsys.readouterr().err
    info = probe_video(out)
    expected = (H, W) if name == "rotated.mp4" else (W, H)  # the display size: rotation applied
    assert (info.width, info.height) == expected and info.pix_fmt == "yuv420p"
    assert count_frames(out) == count_frames(src)  # every frame kept, VFR included
    assert os.listdir(tmp_path) == ["stable.mp4"] and src.read_bytes() == before


def test_size_change_mid_stream_is_scaled_to_the_first_size(clips):
    path = clips["size_change.ts"]
    frames = list(iter_frames(path))
    assert len(frames) == 2 * N and {f.shape for f in frames} == {(H, W, 3)}
    assert {g.shape for g in iter_gray_frames(path, max_side=32)} == {(24, 32)}


def test_variable_frame_rate_keeps_every_frame(clips):
    info = probe_video(clips["vfr.mkv"])
    assert info.fps > 0 and count_frames(clips["vfr.mkv"]) == N


def test_damaged_packets_are_skipped_consistently(clips, caplog):
    path = clips["damaged.mp4"]
    total = count_frames(clips["long.mp4"])
    n = count_frames(path)  # must not raise
    assert 0 < n <= total
    # Every reader sees the same frames, whatever it converts them to (a file is read more than once: trims, scores).
    assert len(list(iter_frames(path))) == n == len(list(iter_gray_frames(path, max_side=32)))


# -- limits ---------------------------------------------------------------------------------

def test_max_pixels_is_documented_and_enforced(clips, monkeypatch):
    assert MAX_PIXELS == 7680 * 4320
    assert "MAX_PIXELS" in video_io.__doc__
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert "7680" in readme and "MAX_PIXELS" in readme
    for reader in (probe_video, iter_frames, count_frames):
        with pytest.raises(VideoError, match="7696x4320.*limit") as err:
            reader(clips["huge.mp4"])
        assert "\n" not in str(err.value)
    monkeypatch.setattr(video_io.common, "MAX_PIXELS", W * H - 1)  # the check reads the module constant
    with pytest.raises(VideoError, match="limit"):
        probe_video(clips["base.mp4"])


def test_fifo_is_refused_without_blocking(clips):
    with pytest.raises(VideoError, match="not a regular file"):
        probe_video(clips["fifo.mp4"])


# -- command line: bad inputs ---------------------------------------------------------------

BAD_INPUTS = {  # fixture name -> words the one-line error must contain
    "empty.mp4": "not a readable video",
    "random.mp4": "not a readable video",
    "image.png": "need at least 2",
    "zero_frames.mp4": "no video stream",
    "one_frame.mkv": "need at least 2",
    "audio_only.m4a": "no video stream",
    "huge.mp4": "limit",
    "fifo.mp4": "not a regular file",
}


@pytest.mark.parametrize("name", sorted(BAD_INPUTS))
def test_stabilize_bad_input_is_one_line_and_leaves_nothing(clips, name, tmp_path, capsys):
    out = tmp_path / "o.mp4"
    assert main(["stabilize", str(clips[name]), "-o", str(out), "-q", "--transforms", str(tmp_path / "t.csv")]) == 2
    err = capsys.readouterr().err
    assert_one_line_error(2, err, BAD_INPUTS[name], name)
    assert os.listdir(tmp_path) == []  # no output, no CSV, no temporary file


@pytest.mark.parametrize("name", ["empty.mp4", "image.png", "zero_frames.mp4", "huge.mp4", "fifo.mp4"])
def test_score_bad_input_is_one_line(clips, name, capsys):
    assert main(["score", str(clips["base.mp4"]), str(clips[name])]) == 2
    assert_one_line_error(2, capsys.readouterr().err, name)


def test_score_frame_count_mismatch_is_a_user_error(clips, capsys):
    # Was "internal error: ValueError ..." with exit 1.
    assert main(["score", str(clips["base.mp4"]), str(clips["one_frame.mkv"])]) == 2
    assert_one_line_error(2, capsys.readouterr().err, "fewer frames", "cannot score")


def test_subprocess_damaged_input_succeeds_with_at_most_a_warning(clips, tmp_path):
    out = tmp_path / "o.mp4"
    code, _, err = run_cli("stabilize", clips["damaged.mp4"], "-o", out, "-q")
    assert code == 0, err
    assert "Traceback" not in err and len(err.strip().splitlines()) <= 1  # one deduplicated warning
    assert count_frames(out) == count_frames(clips["damaged.mp4"])


@pytest.mark.parametrize("name", ["random.mp4", "huge.mp4", "fifo.mp4", "audio_only.m4a"])
def test_subprocess_bad_input_stderr_is_exactly_one_line(clips, name, tmp_path):
    code, _, err = run_cli("stabilize", clips[name], "-o", tmp_path / "o.mp4", timeout=60)
    assert code == 2
    assert_one_line_error(code, err, name)
    assert os.listdir(tmp_path) == []


# -- command line: bad output paths and options ---------------------------------------------

def test_output_in_a_missing_folder(clips, tmp_path, capsys):
    assert main(["stabilize", str(clips["base.mp4"]), "-o", str(tmp_path / "nope" / "o.mp4"), "-q"]) == 2
    assert_one_line_error(2, capsys.readouterr().err, "does not exist")
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("how", ["symlink", "hardlink", "dotted"])
def test_output_that_is_the_input_under_another_name(clips, tmp_path, capsys, how):
    src = tmp_path / "in.mp4"
    shutil.copy(clips["base.mp4"], src)
    before = src.read_bytes()
    alias = {"symlink": tmp_path / "alias.mp4", "hardlink": tmp_path / "alias.mp4",
             "dotted": tmp_path / "." / "in.mp4"}[how]
    if how == "symlink":
        alias.symlink_to(src)
    elif how == "hardlink":
        os.link(src, alias)
    assert main(["stabilize", str(src), "-o", str(alias), "-q"]) == 2
    assert_one_line_error(2, capsys.readouterr().err, "is the input")
    assert src.read_bytes() == before
    assert not [n for n in os.listdir(tmp_path) if "partial" in n]


@pytest.mark.parametrize("which", ["input", "output"])
def test_transforms_csv_may_not_overwrite_a_video(clips, tmp_path, capsys, which):
    # Was a bug: --transforms IN.mp4 replaced the input video by the CSV.
    src, out = tmp_path / "in.mp4", tmp_path / "out.mp4"
    shutil.copy(clips["base.mp4"], src)
    before = src.read_bytes()
    target = src if which == "input" else out
    assert main(["stabilize", str(src), "-o", str(out), "-q", "--transforms", str(target)]) == 2
    assert_one_line_error(2, capsys.readouterr().err, f"is the {which} video")
    assert src.read_bytes() == before and sorted(os.listdir(tmp_path)) == ["in.mp4"]


@pytest.mark.parametrize("option", [["--min-crop", "nan"], ["--min-crop", "0"], ["--min-crop", "1.5"],
                                    ["--crf", "99"], ["--crop", "nan"], ["--crop", "-0.5"]])
def test_out_of_range_options(clips, tmp_path, capsys, option):
    assert main(["stabilize", str(clips["base.mp4"]), "-o", str(tmp_path / "o.mp4"), "-q", *option]) == 2
    assert_one_line_error(2, capsys.readouterr().err, option[0])
    assert os.listdir(tmp_path) == []


def test_score_max_side_is_checked(clips, capsys):
    assert main(["score", str(clips["base.mp4"]), str(clips["base.mp4"]), "--max-side", "0"]) == 2
    assert_one_line_error(2, capsys.readouterr().err, "--max-side")


def test_multi_line_exception_messages_become_one_line(clips, tmp_path, capsys, monkeypatch):
    # OpenCV errors carry newlines ("error: (-215:Assertion failed) ...\n"): was two lines.
    from pipeline import stabilizer as stabilize

    def boom(*args, **kwargs):
        raise cv2.error("OpenCV(4): error: (-215:Assertion failed) size match in function 'calc'\n")

    monkeypatch.setattr(stabilize, "run_stabilization", boom)
    assert main(["stabilize", str(clips["base.mp4"]), "-o", str(tmp_path / "o.mp4"), "-q"]) == 1
    assert_one_line_error(1, capsys.readouterr().err, "internal error", "--debug")


# == issue 15: the cases that still broke ===================================================

def strict_json(text: str):
    """json.loads that refuses NaN / Infinity (what browsers, jq and most languages do)."""
    def refuse(name):
        raise ValueError(f"{name} is not JSON")
    return json.loads(text, parse_constant=refuse)


def peak_rss_mb(code: str, timeout: float = 120) -> float:
    """Peak RSS (MB) of a fresh interpreter running ``code``."""
    script = code + "\nimport resource; print('RSS', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)"
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=timeout,
                          check=True)
    return int(proc.stdout.split("RSS")[-1]) / 1024


@pytest.fixture(scope="module")
def more(tmp_path_factory, clips) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("issue15")
    out: dict[str, Path] = {}
    h264 = ["-c:v", "libx264", "-pix_fmt", "yuv420p"]
    out["black.mp4"] = d / "black.mp4"
    ffmpeg("-f", "lavfi", "-i", f"color=black:size={W}x{H}:rate=10", "-frames:v", str(N), *h264, out["black.mp4"])
    out["noise.mp4"] = d / "noise.mp4"
    ffmpeg("-f", "lavfi", "-i", f"nullsrc=size={W}x{H}:rate=10,geq=random(1)*255:128:128", "-frames:v", str(N),
           *h264, out["noise.mp4"])
    # A small H.264 stream, then one 7696x4320 frame: two Annex-B streams concatenated.
    small, big = d / "small.h264", d / "big.h264"
    ffmpeg("-f", "lavfi", "-i", SRC, *h264, "-f", "h264", small)
    ffmpeg("-i", clips["huge.mp4"], "-c", "copy", "-bsf:v", "h264_mp4toannexb", "-f", "h264", big)
    out["small.h264"] = small
    out["grows.h264"] = d / "grows.h264"
    out["grows.h264"].write_bytes(small.read_bytes() + big.read_bytes())
    # A faststart mp4 cut at 2/3: the moov atom (index) is intact, the frames it lists are not.
    data = clips["long.mp4"].read_bytes()
    out["truncated.mp4"] = d / "truncated.mp4"
    out["truncated.mp4"].write_bytes(data[: len(data) * 2 // 3])
    out["odd.mp4"] = d / "odd.mp4"
    ffmpeg("-f", "lavfi", "-i", "testsrc=size=321x181:rate=10:duration=0.8", "-c:v", "libx264",
           "-pix_fmt", "yuv444p", out["odd.mp4"])
    # Opus audio (Matroska), and two audio tracks (AAC + Opus) in one file.
    tone = ["-f", "lavfi", "-i", "sine=frequency=440:duration=0.8"]
    out["opus.mkv"] = d / "opus.mkv"
    out["two_audio.mkv"] = d / "two_audio.mkv"
    try:
        ffmpeg("-f", "lavfi", "-i", SRC, *tone, *h264, "-c:a", "libopus", out["opus.mkv"])
        ffmpeg("-f", "lavfi", "-i", SRC, *tone, "-f", "lavfi", "-i", "sine=frequency=880:duration=0.8",
               "-map", "0", "-map", "1", "-map", "2", *h264, "-c:a:0", "aac", "-c:a:1", "libopus",
               "-metadata:s:a:0", "language=eng", "-metadata:s:a:1", "language=ger", out["two_audio.mkv"])
    except subprocess.CalledProcessError:  # an ffmpeg without libopus
        del out["opus.mkv"], out["two_audio.mkv"]
    return out


def audio_streams(path: Path) -> list[tuple[str, str]]:
    import av

    with av.open(str(path)) as container:
        return [(s.codec_context.name, s.metadata.get("language", "")) for s in container.streams.audio]


# -- 1. score --json and the pipeline's JSON files are strict JSON -------------------------

@pytest.mark.parametrize("name", ["black.mp4", "noise.mp4"])
def test_score_json_is_strict_json_for_flat_videos(more, name):
    # Was: bare NaN in stdout (invalid JSON), exit 0.
    code, out, err = run_cli("score", more[name], more[name], "--json")
    assert code == 0, err
    scores = strict_json(out)
    assert scores["valid"] is False
    assert all(v is None or isinstance(v, (int, float)) for v in scores.values())
    if name == "black.mp4":  # nothing to match on a flat frame: no score, written as null
        assert scores["stability"] is None and scores["distortion"] is None


# -- 2. the pixel limit holds for every frame ----------------------------------------------

def test_pixel_limit_holds_for_a_stream_that_grows_mid_way(more):
    # Was: the 7696x4320 frame after 8 small ones was decoded and scaled down (1.93 GB at 16000x16000).
    for reader in (iter_frames, count_frames, lambda p: list(iter_gray_frames(p, max_side=32))):
        with pytest.raises(VideoError, match="changes to 7696x4320 frames mid-stream.*limit") as err:
            frames = reader(more["grows.h264"])
            list(frames) if not isinstance(frames, int) else None
        assert "\n" not in str(err.value)
    assert probe_video(more["grows.h264"]).width == W  # the first frame is fine


def test_grown_frames_are_never_allocated(more):
    # The decoder is opened with max_pixels (and slice threads): the big frame is refused
    # before its buffers exist. With a 4000x2000 limit, the 7696x4320 frame is far above it.
    decode = ("from pipeline.core import video_io as v\nv.common.MAX_PIXELS = 4000 * 2000\n"
              "try:\n    list(v.iter_frames({!r}))\nexcept v.VideoError:\n    pass")
    small = peak_rss_mb(decode.format(str(more["small.h264"])))
    grown = peak_rss_mb(decode.format(str(more["grows.h264"])))
    # The frame is 50 MB as yuv420p and 100 MB as BGR: unfixed, this measured +150 MB.
    assert grown - small < 40, (small, grown)


def test_stabilize_refuses_a_stream_that_grows(more, tmp_path):
    code, _, err = run_cli("stabilize", more["grows.h264"], "-o", tmp_path / "o.mp4", "-q")
    assert_one_line_error(code, err, "mid-stream", "grows.h264")
    assert code == 2 and os.listdir(tmp_path) == []


def test_pixel_limit_mid_stream_reads_the_module_constant(clips, monkeypatch):
    # size_change.ts: 64x48 then 96x64. With a limit between the two, the second half is refused.
    monkeypatch.setattr(video_io.common, "MAX_PIXELS", 96 * 64 - 1)
    with pytest.raises(VideoError, match="changes to 96x64 frames mid-stream"):
        count_frames(clips["size_change.ts"])


# -- 5. --transforms / --rrd that cannot be written: refused before any work -----------------

@pytest.mark.parametrize("option", ["--transforms", "--rrd"])
def test_side_output_that_is_a_folder_is_refused_up_front(clips, tmp_path, capsys, option):
    # Was: caught after the whole run, exit 2, the video left in place, the message naming a temp file.
    folder = tmp_path / ("t.csv" if option == "--transforms" else "r.rrd")
    folder.mkdir()
    out = tmp_path / "o.mp4"
    assert main(["stabilize", str(clips["base.mp4"]), "-o", str(out), "-q", option, str(folder)]) == 2
    err = capsys.readouterr().err
    assert_one_line_error(2, err, option, f"'{folder}'", "folder")
    assert ".partial-" not in err and sorted(os.listdir(tmp_path)) == [folder.name]  # no video was made


def test_side_output_in_a_missing_folder_is_refused_up_front(clips, tmp_path, capsys):
    out = tmp_path / "o.mp4"
    target = tmp_path / "nope" / "t.csv"
    assert main(["stabilize", str(clips["base.mp4"]), "-o", str(out), "-q", "--transforms", str(target)]) == 2
    assert_one_line_error(2, capsys.readouterr().err, "--transforms", str(target))
    assert os.listdir(tmp_path) == []


# -- 6 and 11. audio: Opus into .mov is transcoded; every audio stream is kept ---------------

def test_opus_into_mov_is_transcoded_to_aac(more, tmp_path):
    if "opus.mkv" not in more:
        pytest.skip("this ffmpeg has no libopus")
    out = tmp_path / "o.mov"
    # Was: "Invalid argument" after the motion pass.
    assert main(["stabilize", str(more["opus.mkv"]), "-o", str(out), "-q"]) == 0
    assert [codec for codec, _ in audio_streams(out)] == ["aac"] and count_frames(out) == N
    out_mkv = tmp_path / "o.mkv"  # Matroska holds Opus: remuxed as is
    assert main(["stabilize", str(more["opus.mkv"]), "-o", str(out_mkv), "-q"]) == 0
    assert [codec for codec, _ in audio_streams(out_mkv)] == ["opus"]


@pytest.mark.parametrize(("ext", "codecs"), [(".mkv", ["aac", "opus"]), (".mov", ["aac", "aac"]),
                                              (".mp4", ["aac", "opus"])])
def test_every_audio_stream_is_kept(more, tmp_path, ext, codecs):
    if "two_audio.mkv" not in more:
        pytest.skip("this ffmpeg has no libopus")
    out = tmp_path / f"o{ext}"
    # Was: only the first audio stream.
    assert main(["stabilize", str(more["two_audio.mkv"]), "-o", str(out), "-q"]) == 0
    streams = audio_streams(out)
    assert [codec for codec, _ in streams] == codecs
    assert streams[0][1] == "eng"  # language tags travel with their track


# -- 7. damage with an intact index: exactly one warning -------------------------------------

@pytest.mark.parametrize("name", ["truncated.mp4", "damaged.mp4"])
def test_damaged_input_with_a_moov_gives_exactly_one_warning(clips, more, name, tmp_path):
    src = more.get(name) or clips[name]
    out = tmp_path / "o.mp4"
    code, _, err = run_cli("stabilize", src, "-o", out, "-q")
    assert code == 0, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("synthstab: warning: ") and "is damaged" in lines[0], err
    if name == "truncated.mp4":  # was silent: the demuxer just stops where the data ends
        assert "ends early" in lines[0]
    assert count_frames(out) == count_frames(src) > 0


def test_a_failing_run_on_damaged_input_is_still_one_line(clips, tmp_path):
    # A truncation that leaves one frame: the warning is folded into the one error line.
    data = clips["long.mp4"].read_bytes()
    for keep in range(0, len(data), 16):
        cut = tmp_path / "cut.mp4"
        cut.write_bytes(data[:keep])
        try:
            if count_frames(cut) == 1:
                break
        except VideoError:
            continue
    else:
        pytest.skip("no truncation of this clip leaves exactly one frame")
    code, _, err = run_cli("stabilize", cut, "-o", tmp_path / "o.mp4", "-q")
    assert_one_line_error(code, err, "need at least 2", "is damaged")
    assert sorted(os.listdir(tmp_path)) == ["cut.mp4"]


# -- 8. odd sizes are kept ------------------------------------------------------------------

def test_odd_size_input_gives_the_same_size_output(more, tmp_path):
    out = tmp_path / "o.mp4"
    # Was 322x182.
    assert main(["stabilize", str(more["odd.mp4"]), "-o", str(out), "-q", "--crop", "0.9"]) == 0
    info = probe_video(out)
    assert (info.width, info.height) == (321, 181) and info.pix_fmt == "yuv444p"
    if shutil.which("ffprobe"):  # what players see
        probe = subprocess.run(["ffprobe", "-v", "error", "-select_streams", "v:0", "-show_entries",
                                "stream=width,height", "-of", "csv=p=0", str(out)], capture_output=True, text=True)
        assert probe.stdout.strip() == "321,181"
    assert main(["score", str(more["odd.mp4"]), str(out), "--json"]) == 0


# -- 9. usage errors are one line ------------------------------------------------------------

@pytest.mark.parametrize(("args", "needles"), [
    (["--motion", "magic"], ["--motion", "invalid choice", "'klt'"]),
    (["--smoothing", "wobbly"], ["--smoothing", "invalid choice", "'envelope_savgol'"]),
    (["--crf", "ten"], ["--crf", "invalid int"]),
    (["--bogus"], ["unrecognized arguments: --bogus"]),
])
def test_usage_errors_are_one_line(clips, tmp_path, args, needles):
    # Was argparse's 8-line usage block.
    code, _, err = run_cli("stabilize", clips["base.mp4"], "-o", tmp_path / "o.mp4", *args)
    assert code == 2
    assert_one_line_error(code, err, *needles)
    assert "usage:" not in err


def test_no_command_is_one_line_naming_the_commands():
    code, _, err = run_cli()
    assert_one_line_error(code, err, "command", "stabilize", "score")


def test_a_file_name_with_a_leading_dash_names_the_double_dash(clips, tmp_path):
    src = tmp_path / "-clip.mp4"
    shutil.copy(clips["base.mp4"], src)
    proc = subprocess.run([sys.executable, "-m", "pipeline.cli", "stabilize", "-clip.mp4", "-o", "o.mp4", "-q"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert_one_line_error(proc.returncode, proc.stderr, "'-clip.mp4'", "'--'", "./-clip.mp4")
    proc = subprocess.run([sys.executable, "-m", "pipeline.cli", "stabilize", "-o", "o.mp4", "-q", "--", "-clip.mp4"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "o.mp4").is_file()


# -- 11. the smaller ones -------------------------------------------------------------------

def test_score_refuses_videos_of_different_sizes(clips, more, capsys):
    # Was: scored without a word.
    assert main(["score", str(more["odd.mp4"]), str(clips["base.mp4"])]) == 2
    assert_one_line_error(2, capsys.readouterr().err, "sizes differ", "64x48", "321x181")


@pytest.mark.parametrize("option", [["--crop", "1e-300"], ["--crop", "0.05"], ["--min-crop", "0.01"],
                                    ["--min-crop", "1e-300"]])
def test_tiny_crop_ratios_are_refused(clips, tmp_path, capsys, option):
    # Was: --crop 1e-300 gave a flat grey video.
    assert main(["stabilize", str(clips["base.mp4"]), "-o", str(tmp_path / "o.mp4"), "-q", *option]) == 2
    assert_one_line_error(2, capsys.readouterr().err, option[0], "[0.1, 1]")
    assert os.listdir(tmp_path) == []


def test_output_name_at_the_file_system_limit(clips, tmp_path, capsys):
    # Was: the hidden temp name adds 18 characters and failed with "File name too long".
    name_max = os.pathconf(tmp_path, "PC_NAME_MAX")
    out = tmp_path / ("x" * (name_max - 4) + ".mp4")
    transforms = tmp_path / ("t" * (name_max - 4) + ".csv")
    assert main(["stabilize", str(clips["base.mp4"]), "-o", str(out), "-q", "--transforms", str(transforms)]) == 0
    assert sorted(os.listdir(tmp_path)) == sorted([out.name, transforms.name])
    assert count_frames(out) == N


# -- found by the fuzzer's sweeps ------------------------------------------------------------

def test_invalid_utf8_in_a_tag_is_not_a_crash(clips, tmp_path, capsys):
    # Was: UnicodeDecodeError from av.open ("internal error", exit 1).
    data = bytearray(clips["base.mp4"].read_bytes())
    at = data.find(b"ftyp")
    data[at + 4:at + 8] = b"\xff\xfe\xff\xfe"  # the major brand, read as a metadata tag
    bad = tmp_path / "tag.mp4"
    bad.write_bytes(bytes(data))
    assert probe_video(bad).width == W and count_frames(bad) == N
    assert main(["score", str(bad), str(bad), "--json"]) == 0


def test_a_torn_track_header_is_one_line(clips, tmp_path):
    # A faststart mp4 cut inside its track header: the stream exists but has no codec.
    # Was: AttributeError ('NoneType' object has no attribute 'name').
    data = clips["long.mp4"].read_bytes()
    torn = tmp_path / "torn.mp4"
    torn.write_bytes(data[: data.find(b"minf") + 4])  # up to the media header: no sample description
    with pytest.raises(VideoError, match="no decoder"):
        probe_video(torn)
    code, _, err = run_cli("stabilize", torn, "-o", tmp_path / "o.mp4", "-q")
    assert_one_line_error(code, err, "torn.mp4")
    assert code == 2 and sorted(os.listdir(tmp_path)) == ["torn.mp4"]
