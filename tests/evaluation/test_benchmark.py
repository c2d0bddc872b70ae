"""The benchmark: whole-process runs, medians, ratios (never asserts on speed), its tables, and
inputs that are the same on every call."""

import hashlib
import os
import subprocess
import sys

import pytest

from pipeline.core.errors import SynthstabError
from pipeline.evaluation import baselines
from pipeline.evaluation.benchmark import format_throughput_table, run_synthetic_benchmark


def test_synthetic_benchmark_reports_every_method_and_the_ratio(tmp_path, capsys):
    vidstab = baselines.has_vidstab()
    rows = run_synthetic_benchmark(sizes=["96x64"], n_frames=12, repeats=2, out_dir=tmp_path,
                                   include_vidstab=vidstab, markdown=True)
    methods = [r["method"] for r in rows]
    assert methods == (["klt", "vidstab", "floor"] if vidstab else ["klt", "floor"])
    klt = rows[0]
    assert klt["frames"] == 12 and len(klt["runs_s"]) == 2 and klt["fps"] > 0 and klt["cpu_ms_per_frame"] > 0
    # whole processes: start-up included, and the CPU time of the child itself. Starting
    # Python and importing numpy, OpenCV and PyAV alone takes over 0.1 s; 12 frames of 96x64
    # in-process take ~0.01 s. (The bound was 0.2 s, until a host ran the whole run in 0.18 s.)
    assert klt["wall_s"] > 0.05 and klt["cpu_s"] > 0.05 and rows[-1]["wall_s"] > 0 and rows[-1]["error"] is None
    if vidstab:
        assert klt["ratio"] > 0 and klt["cpu_ratio"] > 0
    assert "| 96x64 | 12 | klt |" in capsys.readouterr().out
    assert "fps ratio" in format_throughput_table(rows)


def test_bad_sizes_are_one_line_errors():
    with pytest.raises(SynthstabError, match="640x360"):
        run_synthetic_benchmark(sizes=["big"], include_vidstab=False)


def test_table_checks_every_method_against_the_input_and_the_distortion_floor():
    from pipeline.evaluation.benchmark import INPUT, format_table

    def row(clip, method, shake, distortion):
        return {"clip": clip, "condition": "normal", "method": method, "fps": 30.0, "stability": 0.9,
                "shake_px": shake, "distortion": distortion, "cropping": 0.9, "valid": True}

    rows = [row("a", INPUT, 3.0, 1.0), row("a", "learned", 1.0, 0.99), row("a", "klt", 4.0, 0.90),
            row("b", INPUT, 2.0, 1.0), row("b", "learned", 1.5, 0.97), row("b", "klt", float("nan"), float("nan"))]
    text = format_table(rows)
    checks = {line.split()[2]: line for line in text.splitlines() if line.startswith("CHECK")}
    assert "0 shakier than input" in checks["learned"] and "0 below 0.95" in checks["learned"]
    # klt: shakier on a, failed on b (a failure counts against it)
    assert "2 shakier than input" in checks["klt"] and "2 below 0.95" in checks["klt"]


def test_table_counts_clips_behind_vidstab():
    from pipeline.evaluation.benchmark import format_table

    def row(clip, method, shake, cropping):
        return {"clip": clip, "condition": "normal", "method": method, "fps": 30.0, "stability": 0.9,
                "shake_px": shake, "distortion": 1.0, "cropping": cropping, "valid": True}

    rows = [row("a", "learned", 1.0, 0.90), row("a", "vidstab", 1.2, 0.91),   # steadier, crop within 0.02
            row("b", "learned", 1.0, 0.80), row("b", "vidstab", 1.2, 0.90),   # steadier but crops more
            row("c", "learned", 2.0, 0.95), row("c", "vidstab", 1.5, 0.90)]   # shakier
    line = [l for l in format_table(rows).splitlines() if "vs vidstab" in l and "CHECK" in l][0]
    assert "2 behind vid.stab" in line


def test_table_separates_shakier_clips_within_the_metrics_re_encode_noise():
    from pipeline.evaluation.benchmark import INPUT, REENCODED, format_table

    def row(clip, method, shake):
        return {"clip": clip, "condition": "fog", "method": method, "fps": 30.0, "stability": 0.9,
                "shake_px": shake, "distortion": 1.0, "cropping": 0.95, "valid": True}

    # 19: the metric moves 8 px on a plain re-encode, our 3 px more is within it; 22: beyond it
    rows = [row("19_fog", INPUT, 24.0), row("19_fog", REENCODED, 32.0), row("19_fog", "learned", 27.0),
            row("22_rain", INPUT, 12.0), row("22_rain", REENCODED, 12.2), row("22_rain", "learned", 13.0)]
    text = format_table(rows)
    line = [ln for ln in text.splitlines() if ln.startswith("CHECK") and "learned" in ln][0]
    assert "2 shakier than input (19, 22), 1 beyond re-encode noise (22)" in line
    assert not any(ln.startswith("CHECK") and REENCODED in ln.split()[2] for ln in text.splitlines())


def test_runs_alternate_in_pairs_and_flip_every_repeat():
    from pipeline.evaluation.benchmark import run_order

    assert run_order(["learned", "klt"], 2, include_vidstab=True, include_floor=True) == [
        "learned", "vidstab", "klt", "vidstab", "floor", "vidstab", "learned", "vidstab", "klt", "floor"]
    assert run_order(["klt"], 2, include_vidstab=False, include_floor=False) == ["klt", "klt"]
    # scoring only: each once, vid.stab once (not once per method)
    assert run_order(["learned", "learned+full"], 1, include_vidstab=True, include_floor=False,
                     paired=False) == ["learned", "learned+full", "vidstab"]


def test_a_process_is_timed_whole_with_its_own_cpu_time():
    from pipeline.evaluation.benchmark import run_process

    busy = run_process([sys.executable, "-c", "import time\nt = time.process_time()\n"
                                              "while time.process_time() - t < 0.3: pass"])
    assert busy.error is None and busy.cpu_s >= 0.25 and busy.wall_s >= busy.cpu_s * 0.9
    failed = run_process([sys.executable, "-c", "import sys; print('first'); sys.exit('the reason')"])
    assert failed.error == "exit 1: the reason" and failed.wall_s != failed.wall_s  # NaN


def _trim_in_a_fresh_process(src, dst, perturb: int, **kwargs) -> str:
    code = ("import sys; from pipeline.core.video_io import trim_video; "
            f"trim_video(sys.argv[1], sys.argv[2], **{kwargs!r})")
    env = {**os.environ, "MALLOC_PERTURB_": str(perturb),
           "PYTHONPATH": os.pathsep.join(filter(None, [os.getcwd(), os.environ.get("PYTHONPATH")]))}
    subprocess.run([sys.executable, "-c", code, str(src), str(dst)], check=True, env=env, timeout=300)
    return hashlib.sha256(dst.read_bytes()).hexdigest()


def test_trims_are_bit_identical_whatever_the_heap_holds(tmp_path):
    # Was: x264's macroblock tree read memory it never wrote, so a trim followed the heap's
    # leftovers: two trims in one busy process differed in 135 of 150 frames, and this clip
    # gave three different files for three MALLOC_PERTURB_ values.
    from pipeline.evaluation.sample import write_shaky_clip

    src = tmp_path / "src.mp4"
    write_shaky_clip(src, width=160, height=96, n_frames=30, seed=5)
    digests = {_trim_in_a_fresh_process(src, tmp_path / f"t{p}.mp4", p, max_frames=24) for p in (0, 85, 170)}
    assert len(digests) == 1


def test_a_trim_scales_to_a_size_keeping_the_orientation(tmp_path):
    from pipeline.core.video_io import count_frames, iter_frames, probe_video, trim_video
    from pipeline.evaluation.sample import write_shaky_clip

    wide, tall = tmp_path / "wide.mp4", tmp_path / "tall.mp4"
    write_shaky_clip(wide, width=160, height=96, n_frames=6, seed=1)
    write_shaky_clip(tall, width=90, height=160, n_frames=6, seed=1)
    trim_video(wide, tmp_path / "a.mp4", max_frames=None, size=(64, 36))
    trim_video(tall, tmp_path / "b.mp4", max_frames=4, size=(64, 36))
    a, b = probe_video(tmp_path / "a.mp4"), probe_video(tmp_path / "b.mp4")
    assert (a.width, a.height, count_frames(tmp_path / "a.mp4")) == (64, 36, 6)
    assert (b.width, b.height, count_frames(tmp_path / "b.mp4")) == (36, 64, 4)  # portrait stays portrait
    assert next(iter_frames(tmp_path / "a.mp4")).std() > 10  # a picture, not a blank


@pytest.mark.skipif(not baselines.has_vidstab(), reason="needs ffmpeg with vid.stab")
def test_the_same_benchmark_twice_gives_the_same_numbers(tmp_path, capsys):
    # Issue 24: per-clip readings moved 10-30 % between runs because the trim did not repeat.
    import math

    from pipeline.evaluation.benchmark import run_benchmark
    from pipeline.evaluation.sample import write_shaky_clip

    folder = tmp_path / "clips"
    folder.mkdir()
    # 320x180: on smaller frames vid.stab's detection fields reach past the picture and its
    # transforms change from run to run (not the benchmark's doing)
    write_shaky_clip(folder / "a.mp4", width=320, height=180, n_frames=24, seed=4)
    runs = [run_benchmark(videos=folder, methods=["klt"], max_frames=20, timing=False, out_dir=tmp_path / f"o{i}")
            for i in range(2)]
    assert (tmp_path / "o0" / "a.input.mp4").read_bytes() == (tmp_path / "o1" / "a.input.mp4").read_bytes()
    first, second = ([{k: v for k, v in r.items() if k != "fps"} for r in run.quality] for run in runs)
    assert [r["method"] for r in first] == ["input", "re-encoded", "klt", "vidstab"]
    assert all(math.isfinite(r["shake_px"]) for r in first[:3])
    assert first == second
    assert not runs[0].timing and "fps ratio" not in capsys.readouterr().out


def test_each_size_of_a_clip_is_checked_against_its_own_input_and_vidstab():
    from pipeline.evaluation.benchmark import INPUT, format_table

    def row(size, method, shake):
        return {"clip": "05_street", "size": size, "condition": "normal", "method": method, "fps": 30.0,
                "stability": 0.9, "shake_px": shake, "distortion": 1.0, "cropping": 0.9, "valid": True}

    rows = [row("640x360", INPUT, 2.0), row("640x360", "klt", 1.0), row("640x360", "vidstab", 1.5),
            row("1920x1080", INPUT, 6.0), row("1920x1080", "klt", 7.0), row("1920x1080", "vidstab", 1.0)]
    text = format_table(rows)
    assert text.splitlines()[0].split()[:2] == ["clip", "size"]
    checks = [line for line in text.splitlines() if line.startswith("CHECK") and " klt " in line]
    assert "1 shakier than input (05@1920x1080)" in checks[0] and "1 behind vid.stab (05@1920x1080)" in checks[1]


def test_the_timing_table_lists_failed_clips_and_the_median_ratio():
    from pipeline.evaluation.benchmark import format_throughput_table

    def row(clip, method, wall, ratio=float("nan"), error=None):
        return {"clip": clip, "size": "640x360", "frames": 10, "method": method, "wall_s": wall, "cpu_s": wall,
                "runs_s": [wall], "ratio": ratio, "error": error}

    rows = [row("a", "klt", 2.0, 1.5), row("a", "vidstab", 3.0), row("a", "floor", 1.0),
            row("b", "klt", 4.0, 0.5), row("b", "vidstab", 2.0), row("b", "floor", 1.0, error="exit 1: no x264"),
            {"clip": "c", "condition": "normal", "size": "", "method": "-", "error": "cannot open 'c.mp4'"}]
    lines = format_throughput_table(rows).splitlines()
    assert lines[0].split()[-1] == "error"
    assert lines[1].split()[:8] == ["a", "640x360", "10", "klt", "2.000", "3.000", "1.000", "1.500"]
    assert lines[2].endswith("floor: exit 1: no x264") and "cannot open 'c.mp4'" in lines[3]
    assert lines[4].split() == ["ALL", "klt", "1.000"]  # the median of 1.5 and 0.5


def test_method_suffixes_name_the_stabilize_options():
    from pipeline.evaluation.benchmark import split_method

    assert split_method("learned") == ("learned", [])
    assert split_method("learned+full") == ("learned", ["--fill", "neighbours"])
    assert split_method("klt+fullfast") == ("klt", ["--fill", "neighbours-fast"])
    assert split_method("learned+rs") == ("learned", ["--rolling-shutter", "auto"])
