"""Options checked up front, one line each (issue 23): sample, crop-curve, benchmark, score,
memory-benchmark, fuzz; results printed only where someone can read them."""

from __future__ import annotations

import io
import math
import os
import shutil
import subprocess
import sys

import pytest

from pipeline.cli import main
from pipeline.core.console import check_stdout, print_result
from pipeline.core.errors import SynthstabError
from pipeline.evaluation.sample import check_sample_options, make_shaky_frames, write_shaky_clip


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("synthstab: error: "), err
    return lines[0]


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    path = tmp_path_factory.mktemp("checks") / "clip.mp4"
    write_shaky_clip(path, width=96, height=64, n_frames=14, seed=2)
    return path


# -- sample ----------------------------------------------------------------------------------

@pytest.mark.parametrize(("args", "option"), [
    (["--shake-px", "nan"], "--shake-px"), (["--shake-px", "inf"], "--shake-px"), (["--shake-px", "-1"], "--shake-px"),
    (["--haze", "1"], "--haze"), (["--haze", "nan"], "--haze"), (["--haze", "-0.1"], "--haze"),
    (["--width", "0"], "--width"), (["--width", "-16"], "--width"), (["--height", "1"], "--height"),
    (["--frames", "0"], "--frames"), (["--frames", "-5"], "--frames"), (["--frames", "1"], "--frames"),
    (["--seed", "-1"], "--seed"), (["--width", "20000", "--height", "20000"], "--width"),
    (["--frames", "100000000"], "--frames"),
])
def test_sample_refuses_each_bad_option_naming_it(tmp_path, capsys, args, option):
    # Was: a flat grey clip and exit 0 (nan, haze 1), or "internal error: ValueError".
    out = tmp_path / "s.mp4"
    assert main(["sample", str(out), *args]) == 2
    assert option in one_error_line(capsys)
    assert os.listdir(tmp_path) == []


def test_sample_library_names_its_keywords():
    with pytest.raises(SynthstabError, match="shake_px"):
        make_shaky_frames(width=32, height=24, n_frames=3, shake_px=math.nan)
    with pytest.raises(SynthstabError, match=r"haze must be in \[0, 1\)"):
        make_shaky_frames(width=32, height=24, n_frames=3, haze=1.0)
    with pytest.raises(SynthstabError, match="n_frames must be an integer"):
        check_sample_options(width=32, height=24, n_frames=2.5, seed=0, shake_px=1.0, haze=0.0)
    with pytest.raises(SynthstabError, match="pan_px"):
        make_shaky_frames(width=32, height=24, n_frames=3, pan_px=math.inf)


def test_sample_at_the_smallest_sizes_still_works(tmp_path, capsys):
    from pipeline.core.video_io import count_frames, probe_video

    out = tmp_path / "tiny.mp4"
    assert main(["sample", str(out), "--width", "3", "--height", "2", "--frames", "2"]) == 0
    info = probe_video(out)
    assert (info.width, info.height) == (3, 2) and count_frames(out) == 2
    assert main(["sample", str(tmp_path / "fog.mp4"), "--width", "32", "--height", "24", "--frames", "2",
                 "--haze", "0.99", "--shake-px", "0"]) == 0


# -- crop-curve, benchmark, memory-benchmark, fuzz: checked before any work -----------------------

@pytest.mark.parametrize("frames", ["-1", "1", "2"])
def test_crop_curve_max_frames_is_checked_up_front(clip, capsys, frames):
    assert main(["crop-curve", str(clip), "--max-frames", frames, "--no-vidstab"]) == 2
    assert "--max-frames" in one_error_line(capsys)


@pytest.mark.parametrize(("args", "needle"), [
    (["--max-frames", "-1"], "--max-frames"), (["--max-frames", "2"], "--max-frames"),
    (["--methods", "nosuch"], "nosuch"), (["--methods", "klt", "nosuch"], "one of"),
    (["--repeats", "0"], "--repeats"), (["--sizes", "big"], "--sizes"), (["--sizes", "8x8"], "--sizes"),
    (["--no-timing", "--no-quality"], "nothing to measure"),
    (["--synthetic-sizes", "64x64", "--max-frames", "5"], "--synthetic-sizes"),
])
def test_benchmark_options_are_checked_before_any_clip(tmp_path, capsys, args, needle):
    # Was: "internal error: ValueError" after the first clip had run (--max-frames -1), or
    # a failure per clip (--methods nosuch). The folder is empty: nothing is even listed.
    assert main(["benchmark", "--videos", str(tmp_path), *args]) == 2
    assert needle in one_error_line(capsys)


@pytest.mark.parametrize(("args", "needle"), [
    (["--seconds", "nan"], "--seconds"), (["--seconds", "0"], "--seconds"), (["--fps", "-1"], "--fps"),
    (["--motion", "nosuch"], "--motion"), (["--size", "big"], "--size"),
])
def test_memory_benchmark_options_are_checked_up_front(capsys, args, needle):
    assert main(["memory-benchmark", *args]) == 2
    assert needle in one_error_line(capsys)


def test_fuzz_families_are_checked(capsys):
    assert main(["fuzz", "--families", "bytes", "nosuch"]) == 2
    assert "nosuch" in one_error_line(capsys)


# -- score: too short to mean anything ---------------------------------------------------------

def test_score_refuses_a_clip_too_short_to_score(tmp_path, capsys):
    # Was: a perfect, valid score for 2 frames (stability 1.0 and 0 px shake by construction).
    two = tmp_path / "two.mp4"
    write_shaky_clip(two, width=96, height=64, n_frames=2, seed=1)
    assert main(["score", str(two), str(two), "--json"]) == 2
    assert "need at least 3" in one_error_line(capsys)


def test_score_warns_when_stability_cannot_mean_anything(tmp_path, capsys):
    import json

    eight = tmp_path / "eight.mp4"
    write_shaky_clip(eight, width=96, height=64, n_frames=8, seed=1)
    assert main(["score", str(eight), str(eight), "--json"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["n_frames"] == 8
    (warning,) = [line for line in captured.err.splitlines() if line.strip()]
    assert warning.startswith("synthstab: warning: ") and "below 12 frames" in warning


# -- results that nobody can read ---------------------------------------------------------------

def run_shell(command: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [os.getcwd(), os.environ.get("PYTHONPATH")]))}
    return subprocess.run(command, shell=True, capture_output=True, text=True, timeout=300, env=env)


def test_score_with_stdout_closed_fails_in_one_line(clip):
    # Was: exit 0, the scores printed nowhere.
    proc = run_shell(f"'{sys.executable}' -m pipeline.cli score '{clip}' '{clip}' >&-")
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "standard output is closed" in lines[0]


def test_score_into_a_closed_pipe_fails_in_one_line(clip):
    proc = subprocess.Popen([sys.executable, "-m", "pipeline.cli", "score", str(clip), str(clip)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": os.getcwd()})
    proc.stdout.close()  # the reader goes away before the scores are printed
    err = proc.stderr.read()
    assert proc.wait(timeout=300) == 2
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "broken pipe" in lines[0], err


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
def test_score_into_a_full_disk_fails_in_one_line(clip):
    proc = run_shell(f"'{sys.executable}' -m pipeline.cli score '{clip}' '{clip}' > /dev/full")
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2 and len(lines) == 1 and "standard output" in lines[0], proc.stderr


def test_print_result_and_check_stdout(monkeypatch):
    buffer = io.StringIO()
    monkeypatch.setattr(sys, "stdout", buffer)
    print_result("a table")
    assert buffer.getvalue() == "a table\n"
    monkeypatch.setattr(sys, "stdout", None)
    with pytest.raises(SynthstabError, match="closed"):
        check_stdout()
    with pytest.raises(SynthstabError, match="closed"):
        print_result("x")
    closed = io.StringIO()
    closed.close()
    monkeypatch.setattr(sys, "stdout", closed)
    with pytest.raises(SynthstabError, match="cannot print"):
        print_result("x")


# -- benchmark: one bad clip does not stop the others --------------------------------------------

@pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="the benchmark runs ffmpeg (vid.stab, the floor)")
def test_benchmark_lists_a_corrupt_clip_with_its_error_and_runs_the_others(tmp_path, capsys):
    # Was: the first (corrupt) clip stopped the run, with no table.
    folder = tmp_path / "clips"
    folder.mkdir()
    (folder / "01_broken.mp4").write_bytes(b"\x00\x00\x00\x18ftypisom" + bytes(200))
    write_shaky_clip(folder / "02_good.mp4", width=96, height=64, n_frames=14, seed=3)
    code = main(["benchmark", "--videos", str(folder), "--methods", "klt", "--repeats", "1", "--max-frames", "12",
                 "--out", str(tmp_path / "out")])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    timing, quality = captured.out.split("\n\n")
    assert "02_good" in timing and "01_broken" in timing and "error" in timing.splitlines()[0]
    broken = [line for line in quality.splitlines() if line.startswith("01_broken")]
    assert len(broken) == 1 and "01_broken.mp4" in broken[0]  # the row names the file and its error
    assert [line.split()[2] for line in quality.splitlines() if line.startswith("02_good")][:3] == \
        ["input", "re-encoded", "klt"]


@pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="the benchmark runs ffmpeg")
def test_benchmark_with_nothing_benchmarkable_prints_the_table_and_fails(tmp_path, capsys):
    folder = tmp_path / "clips"
    folder.mkdir()
    (folder / "a.mp4").write_text("not a video")
    (folder / "b.mkv").write_bytes(bytes(100))
    assert main(["benchmark", "--videos", str(folder), "--methods", "klt", "--repeats", "1",
                 "--no-vidstab"]) == 2
    captured = capsys.readouterr()
    assert "a.mp4" in captured.out and "b.mkv" in captured.out
    assert "nothing could be benchmarked" in captured.err.splitlines()[-1]


@pytest.mark.parametrize(("args", "needle"), [
    (["--readouts", "50"], "--readouts"), (["--readouts", "-1"], "--readouts"),
    (["--conditions", "hail"], "hail"), (["--bed", "silver", "--conditions", "dusk"], "dusk"),
])
def test_rolling_shutter_options_are_checked_before_any_rendering(capsys, args, needle):
    assert main(["rolling-shutter", *args]) == 2
    assert needle in one_error_line(capsys)


def test_the_silver_fill_benchmark_checks_its_options_first(capsys):
    assert main(["fill-benchmark", "--silver", "--conditions", "hail"]) == 2
    assert "hail" in one_error_line(capsys)
