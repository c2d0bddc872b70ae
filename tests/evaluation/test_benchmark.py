"""The throughput benchmark on generated clips: runs, medians, ratios (never asserts on speed)."""

import pytest

from pipeline.core.errors import SynthstabError
from pipeline.evaluation import baselines
from pipeline.evaluation.benchmark import format_throughput_table, run_synthetic_benchmark


def test_synthetic_benchmark_reports_every_method_and_the_ratio(tmp_path, capsys):
    vidstab = baselines.has_vidstab()
    rows = run_synthetic_benchmark(sizes=["96x64"], n_frames=12, repeats=2, out_dir=tmp_path,
                                   include_vidstab=vidstab, markdown=True)
    methods = [r["method"] for r in rows]
    assert methods == (["klt", "vidstab"] if vidstab else ["klt"])
    klt = rows[0]
    assert klt["frames"] == 12 and len(klt["runs_s"]) == 2 and klt["fps"] > 0 and klt["cpu_ms_per_frame"] > 0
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
