"""Hostile input, part two: time, sound, names and shape survive the round trip.

Each case is a tiny clip made with ``ffmpeg -f lavfi``, run through ``synthstab stabilize``
as a user would (a subprocess), and checked with ffprobe for what a user would notice:
the named file and no other read, the duration, the sound's length and sync, the pixel
aspect ratio, colour tags, the streams beside the video, and the levels of flat areas.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline.core import video_io
from pipeline.core.errors import VideoError

pytestmark = pytest.mark.skipif(shutil.which("ffmpeg") is None or shutil.which("ffprobe") is None,
                                reason="the ffmpeg CLI makes the fixtures")

W, H = 64, 48


def ffmpeg(*args) -> None:
    subprocess.run(["ffmpeg", "-hide_banner", "-loglevel", "error", "-nostdin", "-y", *map(str, args)], check=True)


def probe(path, *entries: str) -> dict:
    out = subprocess.run(["ffprobe", "-v", "error", "-of", "json", "-show_streams", "-show_format",
                          "-show_chapters", str(path)], capture_output=True, text=True, check=True).stdout
    return json.loads(out)


def frame_times(path) -> list[float]:
    out = subprocess.run(["ffprobe", "-v", "error", "-select_streams", "v:0", "-show_entries",
                          "frame=best_effort_timestamp_time", "-of", "csv=p=0", str(path)],
                         capture_output=True, text=True, check=True).stdout
    values = [x.strip().strip(",") for x in out.split()]
    return [float(x) for x in values if x and x != "N/A"]


def stream(info: dict, kind: str, k: int = 0) -> dict:
    return [s for s in info["streams"] if s["codec_type"] == kind][k]


def run_cli(*args, stdin=None, timeout: float = 180):
    proc = subprocess.run([sys.executable, "-m", "pipeline.cli", *map(str, args)], capture_output=True,
                          timeout=timeout, check=False, stdin=stdin)
    return proc.returncode, proc.stdout, proc.stderr.decode(errors="replace")


def stabilize(src, out, *extra):
    code, _, err = run_cli("stabilize", src, "-o", out, "-q", "--motion", "klt", *extra)
    assert code == 0, err
    return err


def one_line_error(code: int, err: str, *needles: str) -> None:
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert code != 0 and len(lines) == 1 and lines[0].startswith("synthstab: error: "), err
    for needle in needles:
        assert needle in lines[0], err


SRC = f"testsrc2=size={W}x{H}:rate=25"


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("av") / "base.mp4"
    ffmpeg("-f", "lavfi", "-i", f"{SRC}:duration=1.2", "-c:v", "libx264", "-pix_fmt", "yuv420p", path)
    return path


# -- 1. protocol-like names are local files --------------------------------------------------

@pytest.mark.parametrize("name", ["cache:b.mp4", "concat:a.mp4|b.mp4", "pipe:0.mp4", "file:x.mp4"])
def test_a_protocol_like_name_is_the_file_of_that_name(base, tmp_path, name):
    os.chdir(tmp_path)
    # decoys: what FFmpeg would open if it read the name as a URL (a different clip)
    for decoy in ("b.mp4", "a.mp4", "x.mp4"):
        ffmpeg("-f", "lavfi", "-i", f"{SRC}:duration=0.4", "-c:v", "libx264", "-pix_fmt", "yuv420p", decoy)
    shutil.copy(base, name)
    stabilize(name, "out.mp4")
    assert video_io.count_frames("out.mp4") == video_io.count_frames(base) == 30


# -- 2-4. time: variable rate, a jump, frames lost to damage -----------------------------------

def test_variable_frame_rate_in_matroska_keeps_its_timing_and_sound(tmp_path):
    src = tmp_path / "vfr.mkv"
    # 30 frames over ~2.56 s (irregular gaps), 2.6 s of sound
    ffmpeg("-f", "lavfi", "-i", f"{SRC}:duration=1.2", "-f", "lavfi", "-i", "sine=frequency=440:duration=2.6",
           "-vf", "settb=1/1000,setpts='(N*0.0853+0.04*mod(N\\,3))/TB'", "-fps_mode", "passthrough",
           "-enc_time_base", "1:1000", "-c:v", "libx264", "-pix_fmt", "yuv420p", "-c:a", "aac", src)
    out = tmp_path / "out.mkv"
    stabilize(src, out)
    t_in, t_out = frame_times(src), frame_times(out)
    assert len(t_in) == len(t_out) == 30
    np.testing.assert_allclose(np.array(t_out) - t_out[0], np.array(t_in) - t_in[0], atol=0.002)
    info = probe(out)
    duration = float(info["format"]["duration"])
    assert duration > 2.5, duration  # was 1.2 s: the nominal 25 fps
    audio = probe(out)["streams"]
    assert any(s["codec_type"] == "audio" for s in audio)


def test_a_one_hour_timestamp_jump_is_closed_with_a_warning(tmp_path):
    src = tmp_path / "jump.mp4"
    ffmpeg("-f", "lavfi", "-i", f"{SRC}:duration=1.2", "-vf", "settb=1/1000,setpts='PTS+gte(N\\,15)*3600/TB'",
           "-fps_mode", "passthrough", "-enc_time_base", "1:1000", "-c:v", "libx264", "-pix_fmt", "yuv420p", src)
    out = tmp_path / "out.mp4"
    err = stabilize(src, out)
    assert "timestamp jump of 3600.0 s" in err and err.count("\n") == 1, err
    assert float(probe(out)["format"]["duration"]) < 1.5
    times = frame_times(out)
    assert len(times) == 30 and max(np.diff(times)) < 0.05


def test_frames_lost_to_damage_keep_their_time(tmp_path):
    # Frames 10-19 missing from the stream (as if their packets did not decode): the frames
    # after the gap keep their times, so sound stays in sync.
    src = tmp_path / "gap.mp4"
    ffmpeg("-f", "lavfi", "-i", f"{SRC}:duration=1.6", "-vf", "select='not(between(n\\,10\\,19))'",
           "-fps_mode", "passthrough", "-c:v", "libx264", "-pix_fmt", "yuv420p", src)
    out = tmp_path / "out.mp4"
    stabilize(src, out)
    t_in, t_out = frame_times(src), frame_times(out)
    assert len(t_out) == len(t_in) == 30
    np.testing.assert_allclose(np.array(t_out) - t_out[0], np.array(t_in) - t_in[0], atol=0.002)


# -- 5. shape: the pixel aspect ratio ------------------------------------------------------------

def test_pixel_aspect_ratio_is_kept(tmp_path):
    src = tmp_path / "sar.mp4"
    ffmpeg("-f", "lavfi", "-i", f"{SRC}:duration=0.8", "-vf", "setsar=2/1", "-c:v", "libx264", "-pix_fmt",
           "yuv420p", src)
    out = tmp_path / "out.mp4"
    stabilize(src, out)
    v = stream(probe(out), "video")
    assert v["sample_aspect_ratio"] == "2:1" and v["display_aspect_ratio"] == "8:3", v


# -- 6. the input written over while it is read --------------------------------------------------

def test_an_input_written_over_while_read_is_refused(base, tmp_path):
    src = tmp_path / "in.mp4"
    shutil.copy(base, src)
    reader = video_io.VideoReader(src)
    frames = reader.frames()
    next(frames)
    with open(src, "ab") as f:  # in place: same inode, new size
        f.write(b"\0" * 4096)
    with pytest.raises(VideoError, match="changed while it was being read"):
        for _ in frames:
            pass


def test_an_input_replaced_by_another_file_is_read_as_it_was(base, tmp_path):
    src = tmp_path / "in.mp4"
    shutil.copy(base, src)
    reader = video_io.VideoReader(src)
    frames = reader.frames()
    next(frames)
    other = tmp_path / "other.mp4"
    ffmpeg("-f", "lavfi", "-i", f"{SRC}:duration=0.4", "-c:v", "libx264", "-pix_fmt", "yuv420p", other)
    os.replace(other, src)  # a new file under the old name: the open one is still the old
    assert 1 + sum(1 for _ in frames) == 30


# -- 7. a 1x1 video, every estimator family ------------------------------------------------------

@pytest.mark.parametrize("motion", ["learned", "learned-paper", "klt"])
def test_a_one_pixel_video_is_stabilized(tmp_path, motion):
    src = tmp_path / "one.mkv"
    ffmpeg("-f", "lavfi", "-i", "color=c=gray:size=16x16:rate=10:duration=0.5", "-vf", "scale=1:1", "-c:v", "ffv1",
           src)
    code, _, err = run_cli("stabilize", src, "-o", tmp_path / "out.mkv", "-q", "--motion", motion)
    assert code == 0 and "internal error" not in err, err
    assert video_io.count_frames(tmp_path / "out.mkv") == 5


# -- damage warnings: none for valid AVIs, one for a truncated Matroska -------------------------------

@pytest.mark.parametrize("codecs", [["-c:v", "libx264", "-c:a", "pcm_mulaw"], ["-c:v", "mpeg4", "-c:a", "libmp3lame"]])
def test_valid_avis_are_not_called_damaged(tmp_path, codecs):
    if "libmp3lame" in codecs:
        probe_enc = subprocess.run(["ffmpeg", "-hide_banner", "-encoders"], capture_output=True, text=True).stdout
        if "libmp3lame" not in probe_enc:
            pytest.skip("no MP3 encoder")
    src = tmp_path / "ok.avi"
    ffmpeg("-f", "lavfi", "-i", f"{SRC}:duration=1", "-f", "lavfi", "-i", "sine=duration=1", *codecs,
           "-pix_fmt", "yuv420p", src)
    err = stabilize(src, tmp_path / "out.mp4")
    assert "damaged" not in err, err


def test_a_truncated_matroska_file_is_called_damaged(tmp_path):
    src = tmp_path / "long.mkv"
    ffmpeg("-f", "lavfi", "-i", f"{SRC}:duration=4", "-c:v", "libx264", "-pix_fmt", "yuv420p", src)
    cut = tmp_path / "cut.mkv"
    data = src.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    err = stabilize(cut, tmp_path / "out.mp4")
    assert "is damaged" in err and "ends early" in err, err


# -- levels: flat areas keep their code values -------------------------------------------------------

def test_flat_areas_keep_their_level(tmp_path):
    src = tmp_path / "flat.mp4"
    # left half luma 71, right half 181 (TV-range greys), no motion
    ffmpeg("-f", "lavfi", "-i", "color=c=0x474747:size=64x48:rate=25:duration=1", "-f", "lavfi", "-i",
           "color=c=0xB5B5B5:size=64x48:rate=25:duration=1", "-filter_complex",
           "[0][1]hstack,format=yuv420p", "-c:v", "libx264", "-qp", "0", src)
    first = next(video_io.iter_planes(src))
    left, right = int(np.median(first[:48, 8:56])), int(np.median(first[:48, 72:120]))
    out = tmp_path / "out.mp4"
    stabilize(src, out, "--crf", "0")
    y = next(video_io.iter_planes(out))[:48]
    assert int(np.median(y[:, 8:56])) == left and int(np.median(y[:, 72:120])) == right, (left, right)


# -- streams beside the video ----------------------------------------------------------------------

def test_sixteen_channel_audio_into_mp4_is_downmixed_with_a_warning(tmp_path):
    src = tmp_path / "many.mkv"
    ffmpeg("-f", "lavfi", "-i", f"{SRC}:duration=1", "-f", "lavfi", "-i",
           "aevalsrc=" + "|".join(["sin(440*2*PI*t)"] * 16) + ":s=48000:d=1", "-c:v", "libx264",
           "-pix_fmt", "yuv420p", "-c:a", "pcm_s16le", src)
    out = tmp_path / "out.mp4"
    err = stabilize(src, out)
    assert "downmixed to stereo" in err, err
    a = stream(probe(out), "audio")
    assert a["codec_name"] == "aac" and a["channels"] == 2
    assert abs(float(a["duration"]) - 1.0) < 0.1


def test_damaged_audio_is_copied_and_said_so(tmp_path):
    clean = tmp_path / "clean.mkv"
    ffmpeg("-f", "lavfi", "-i", f"{SRC}:duration=2", "-f", "lavfi", "-i", "sine=duration=2", "-c:v", "libx264",
           "-pix_fmt", "yuv420p", "-c:a", "aac", clean)
    assert "audio" not in stabilize(clean, tmp_path / "clean_out.mkv")
    src = tmp_path / "bad_audio.mkv"
    ffmpeg("-i", clean, "-c", "copy", "-bsf:a", "noise=amount=20", src)
    err = stabilize(src, tmp_path / "out.mkv")
    assert "audio stream 1:" in err and "do not decode" in err, err
    assert video_io.count_frames(tmp_path / "out.mkv") == 50


def test_subtitles_title_and_chapters_are_kept_in_matroska(tmp_path):
    srt = tmp_path / "s.srt"
    srt.write_text("1\n00:00:00,000 --> 00:00:00,800\nhello\n")
    meta = tmp_path / "meta.txt"
    meta.write_text(";FFMETADATA1\ntitle=A walk\n[CHAPTER]\nTIMEBASE=1/1000\nSTART=0\nEND=500\ntitle=One\n"
                    "[CHAPTER]\nTIMEBASE=1/1000\nSTART=500\nEND=1000\ntitle=Two\n")
    src = tmp_path / "rich.mkv"
    ffmpeg("-f", "lavfi", "-i", f"{SRC}:duration=1", "-i", srt, "-i", meta, "-map", "0", "-map", "1",
           "-map_metadata", "2", "-map_chapters", "2", "-c:v", "libx264", "-pix_fmt", "yuv420p", "-c:s", "srt", src)
    out = tmp_path / "out.mkv"
    stabilize(src, out)
    info = probe(out)
    assert info["format"]["tags"].get("title") == "A walk"
    assert [c["tags"]["title"] for c in info["chapters"]] == ["One", "Two"]
    assert stream(info, "subtitle")["codec_name"] == "subrip"


def test_a_subtitle_mp4_cannot_hold_is_named_in_a_warning(tmp_path):
    srt = tmp_path / "s.srt"
    srt.write_text("1\n00:00:00,000 --> 00:00:00,800\nhello\n")
    src = tmp_path / "sub.mkv"
    ffmpeg("-f", "lavfi", "-i", f"{SRC}:duration=1", "-i", srt, "-map", "0", "-map", "1", "-c:v", "libx264",
           "-pix_fmt", "yuv420p", "-c:s", "srt", src)
    err = stabilize(src, tmp_path / "out.mp4")
    assert "subtitle stream" in err and "not kept" in err, err


def test_the_best_video_stream_is_read(tmp_path):
    src = tmp_path / "two.mkv"
    ffmpeg("-f", "lavfi", "-i", "testsrc2=size=32x24:rate=25:duration=1", "-f", "lavfi", "-i",
           f"{SRC}:duration=1", "-map", "0", "-map", "1", "-c:v", "libx264", "-pix_fmt", "yuv420p", src)
    out = tmp_path / "out.mp4"
    stabilize(src, out)
    v = stream(probe(out), "video")
    assert (v["width"], v["height"]) == (W, H)  # ffmpeg's choice: the larger picture


def test_hdr_pq_keeps_ten_bits_and_its_tags(tmp_path):
    src = tmp_path / "hdr.mp4"
    ffmpeg("-f", "lavfi", "-i", f"{SRC}:duration=1", "-c:v", "libx264", "-pix_fmt", "yuv420p10le",
           "-color_primaries", "bt2020", "-color_trc", "smpte2084", "-colorspace", "bt2020nc", src)
    out = tmp_path / "out.mp4"
    stabilize(src, out)
    v = stream(probe(out), "video")
    assert v["pix_fmt"] == "yuv420p10le"
    assert (v["color_transfer"], v["color_primaries"], v["color_space"]) == ("smpte2084", "bt2020", "bt2020nc")


def test_interlaced_input_is_deinterlaced_and_said_so(tmp_path):
    src = tmp_path / "il.mp4"
    ffmpeg("-f", "lavfi", "-i", f"{SRC}:duration=1", "-vf", "tinterlace=interleave_top,fieldorder=tff",
           "-c:v", "libx264", "-flags", "+ildct+ilme", "-pix_fmt", "yuv420p", src)
    out = tmp_path / "out.mp4"
    err = stabilize(src, out)
    assert "deinterlaced" in err, err
    assert stream(probe(out), "video")["field_order"] == "progressive"
    assert video_io.count_frames(out) == video_io.count_frames(src) == 12


def test_pure_noise_has_no_motion_to_follow(tmp_path):
    src = tmp_path / "noise.mp4"
    ffmpeg("-f", "lavfi", "-i", "color=c=gray:size=160x120:rate=25:duration=2", "-vf", "noise=alls=100:allf=t",
           "-c:v", "libx264", "-pix_fmt", "yuv420p", "-crf", "10", src)
    code, _, err = run_cli("stabilize", src, "-o", tmp_path / "out.mp4")  # the default estimator
    assert code == 0, err
    summary = err.strip().splitlines()[-1]
    assert "crop 1.000" in summary and "49 failed pair(s)" in summary, summary


# -- outputs that are not files, inputs that are not named --------------------------------------------

def test_a_fifo_at_the_output_path_is_refused_and_left_alone(base, tmp_path):
    fifo = tmp_path / "out.mp4"
    os.mkfifo(fifo)
    code, _, err = run_cli("stabilize", base, "-o", fifo, "-q", "--motion", "klt")
    one_line_error(code, err, "not a regular file")
    assert fifo.exists() and not fifo.is_file()


def test_a_fifo_named_as_the_input_is_refused(tmp_path):
    fifo = tmp_path / "in.mkv"
    os.mkfifo(fifo)
    code, _, err = run_cli("stabilize", fifo, "-o", tmp_path / "o.mp4", "-q", timeout=30)
    one_line_error(code, err, "not a regular file", "'-'")


@pytest.mark.parametrize("kind", ["missing", "file"])
def test_weights_that_are_not_a_folder(base, tmp_path, kind):
    weights = tmp_path / "w"
    if kind == "file":
        weights.write_bytes(b"x")
    code, _, err = run_cli("stabilize", base, "-o", tmp_path / "o.mp4", "-q", "--weights", weights)
    one_line_error(code, err, "--weights", "does not exist" if kind == "missing" else "is a file")


# -- live: '-' in, '-' out ---------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def live_clip(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("live") / "in.nut"
    ffmpeg("-f", "lavfi", "-i", "testsrc2=size=160x120:rate=25:duration=2", "-f", "lavfi", "-i",
           "sine=frequency=440:duration=2", "-c:v", "libx264", "-pix_fmt", "yuv420p", "-c:a", "aac", path)
    return path


def test_a_stream_in_and_out_keeps_frames_and_sound(live_clip, tmp_path):
    with open(live_clip, "rb") as f:
        code, out, err = run_cli("stabilize", "-", "-o", "-", "-q", stdin=f)
    assert code == 0, err
    assert out[:4] == b"\x1a\x45\xdf\xa3"  # Matroska (EBML) on standard output, nothing else
    path = tmp_path / "out.mkv"
    path.write_bytes(out)
    assert video_io.count_frames(path) == 50
    a = stream(probe(path), "audio")
    assert a["codec_name"] == "aac"
    times = frame_times(path)  # a stream has no duration header: its frames' times
    assert abs(times[-1] - times[0] - 1.96) < 0.002


def test_a_reader_that_goes_away_ends_the_run_cleanly(tmp_path):
    src = tmp_path / "long.mkv"
    ffmpeg("-f", "lavfi", "-i", "testsrc2=size=320x240:rate=25:duration=8", "-c:v", "libx264", "-pix_fmt",
           "yuv420p", src)
    proc = subprocess.Popen(f"{sys.executable} -m pipeline.cli stabilize {src} -o - -q | head -c 20000 > /dev/null",
                            shell=True, stderr=subprocess.PIPE)
    _, err = proc.communicate(timeout=120)
    text = err.decode()
    assert proc.returncode == 0 and "Traceback" not in text, text
    assert "output stream closed after" in text


def test_standard_output_that_is_a_terminal_is_refused(base, tmp_path):
    # the check reads isatty(); a pty stands in for a terminal
    import pty

    master, slave = pty.openpty()
    try:
        proc = subprocess.run([sys.executable, "-m", "pipeline.cli", "stabilize", str(base), "-o", "-", "-q"],
                              stdout=slave, stderr=subprocess.PIPE, timeout=60)
    finally:
        os.close(slave)
        os.close(master)
    one_line_error(proc.returncode, proc.stderr.decode(), "terminal")
